"""Plan2Explore (Sekar et al., 2020) on the flat world model, as an SB3 algorithm.

DreamerV2's loop (``base.py``) with one more module: every update trains the world model,
then an ensemble of one-step predictors on the batch's posteriors (``behavior/disagreement.py``),
then the actor-critic in imagination on the ensemble's disagreement instead of the reward
head's prediction (``ActorCritic.train_step(..., reward_fn=...)``). Defaults are DreamerV2's
``plan2explore`` settings (the THICK release's ``expl.py`` / ``configs.yaml``): 10 predictors
of the stochastic state z_{t+1} from [s_t, a_t], intrinsic scale 1, extrinsic scale 0; the
``disag_*`` and ``expl_*_scale`` fields of every preset change them.

The actor acts on the exploration objective only (extrinsic scale 0), so ``predict`` and
``evaluate_policy`` show the explorer; ``expl_extr_scale=1`` mixes the task's reward in.

``Plan2ExploreExplorer`` is the explorer that ``collect_dataset`` takes for the paper's offline
datasets (``thick collect --explorer plan2explore``): a Plan2Explore agent learning while it
collects, resumable (``data/learned_explorer.py``).
"""
from __future__ import annotations

import torch

from pathlib import Path

from thick_envs.common import repeat_count

from thick_agents.algorithms.base import WorldModelAgent
from thick_agents.behavior.disagreement import Disagreement
from thick_agents.data.learned_explorer import LearningExplorer
from thick_agents.nn.metrics import to_floats


class Plan2Explore(WorldModelAgent):
    """Plan2Explore: a DreamerV2 agent whose actor-critic maximises the disagreement of an
    ensemble of one-step latent predictors (module docstring). Same ``learn`` / ``predict`` /
    ``save`` / ``load`` / callbacks as ``DreamerV2``; the ensemble and its optimiser are saved
    in the zip with the policy."""

    THICK = False

    def _setup_model(self) -> None:
        if self.cfg.behavior.critic_replay_scale > 0:
            raise ValueError("critic_replay_scale regresses the critic on the task's rewards; Plan2Explore's critic "
                             "values the intrinsic reward: leave it at 0")
        super()._setup_model()
        wm = self.world_model
        self.disagreement = Disagreement(wm.rssm, wm.action_dim, self.cfg).to(self.device)

    def train(self) -> dict[str, float]:
        """One update: world model, ensemble (on the detached posteriors), actor-critic on the
        intrinsic reward."""
        self.policy.set_training_mode(True)
        batch = self.replay.sample()
        metrics, posts = self.world_model.train_step(batch, return_posts=True)
        dev = self.device
        actions = torch.as_tensor(batch["action"], dtype=torch.float32, device=dev)
        is_first = torch.as_tensor(batch["is_first"], device=dev)
        metrics.update(to_floats(self.disagreement.train_step(self.world_model.rssm, posts, actions, is_first)))
        is_terminal = torch.as_tensor(batch["is_terminal"], device=dev)
        metrics.update(self.actor_critic.train_step(self.world_model, posts, is_terminal,
                                                    reward_fn=self.disagreement.reward))
        self._n_updates += 1
        for key, value in metrics.items():
            self._train_metrics.setdefault(key, []).append(float(value))
        return metrics

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        names, other = super()._get_torch_save_params()
        return names + ["disagreement", "disagreement.opt"], other


class Plan2ExploreExplorer(LearningExplorer):
    """The paper's dataset explorer: a ``Plan2Explore`` agent (``preset``, fields by
    ``overrides``, on ``device``) that learns while ``collect_dataset`` collects, saved every
    ``checkpoint_every`` env steps and continued by the next collection into the same folder;
    acting every ``action_repeat`` env steps, its dataset still one transition per env step.
    The model's image size is the dataset's, whatever ``overrides`` say::

        collect_dataset("thick/Door-v0", 5000, "data/door", Plan2ExploreExplorer(device="cpu"), image_size=32)
    """

    name = "plan2explore"

    def __init__(self, preset: str = "cpu-small", overrides: dict | None = None, device: str = "auto",
                 checkpoint_every: int = 5000, action_repeat: int = 1):
        action_repeat = repeat_count(action_repeat)
        self.preset, self.overrides, self.device = preset, dict(overrides or {}), device
        self.checkpoint_every, self.action_repeat = checkpoint_every, action_repeat

    def new_agent(self, env, env_id: str, seed: int, image_size: int) -> Plan2Explore:
        agent = Plan2Explore(env, preset=self.preset, seed=seed, device=self.device,
                             **{**self.overrides, "image_size": image_size})
        agent.env_id = env_id
        return agent

    def load_agent(self, path: Path, env) -> Plan2Explore:
        return Plan2Explore.load(path, env=env, device=self.device)
