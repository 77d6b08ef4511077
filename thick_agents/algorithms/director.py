"""Director (Hafner, Lee, Fischer, Abbeel 2022): hierarchical policies on a flat world model,
the paper's second hierarchical baseline (Sec. 3.2, Suppl. D).

Same SB3 glue as ``DreamerV2`` (constructor, ``learn``, replay, ``predict``, ``save``/``load``,
``load_replay_buffer``); the world model is the flat RSSM, the behaviour is Director's manager,
worker and goal autoencoder (``behavior/director.py``) and the policy carries each env's goal
(``sb3/director_policy.py``). Defaults are the release's (``danijar/director`` configs.yaml:
K = 8, 8 x 8 skill codes, imagination horizon 16, manager rewards extr 1.0 / expl 0.1) except the
one change the THICK paper states (Suppl. D, "MBRL hyperparameters"): an update every 5 policy
steps instead of Director's 16 (``train_every: 5`` in every preset).
"""
from __future__ import annotations

from typing import ClassVar

from thick_agents.algorithms.base import WorldModelAgent
from thick_agents.sb3.director_policy import DirectorPolicy


class Director(WorldModelAgent):
    """Director on a flat RSSM: the manager picks a goal every K = ``skill_duration`` steps, the
    goal-conditioned worker acts towards it (see the module docstring)."""

    THICK = False
    policy_aliases: ClassVar[dict] = {"DirectorPolicy": DirectorPolicy}

    def __init__(self, env, preset: str = "cpu-small", *, policy=DirectorPolicy, **kwargs):
        super().__init__(env, preset, policy=policy, **kwargs)

    @property
    def hierarchy(self):
        """Manager, worker and goal autoencoder (``behavior.director.Hierarchy``)."""
        return self.policy.hierarchy

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        h = "policy.actor_critic"
        return ["policy", "policy.world_model.opt_low", f"{h}.worker.actor_opt", f"{h}.worker.critic_opt",
                f"{h}.manager.actor_opt", f"{h}.manager.critic_opt", f"{h}.goal_vae.opt"], []


__all__ = ["Director"]
