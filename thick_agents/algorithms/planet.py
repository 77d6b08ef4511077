"""PlaNet (CEM in a flat RSSM) and THICK PlaNet (MCTS subgoals + CEM in a THICK world model).

Sec. 2.3.2, Alg. 3 (red parts), Suppl. D.5. Both are SB3 ``BaseAlgorithm``s like the Dreamer
agents (same constructor, ``predict``, ``save``/``load``, callbacks, logger); the behaviour is a
planner (``PlannerPolicy``) instead of an actor-critic, so an update trains the world model
only (both levels for THICK PlaNet).

Two ways to train:

- ``learn(total_timesteps)``: online, as PlaNet: random prefill, then every env step is planned
  (with exploration noise ``expl_noise``) and every ``train_every`` steps the model is updated.
- ``learn_offline(dataset, n_updates)``: the paper's zero-shot set-up (Sec. 3.3): the world model
  is trained only on a dataset of episodes on disk (``thick collect``); no env interaction. The
  planner is then evaluated zero-shot (``thick eval`` / ``evaluate_policy``).
"""
from __future__ import annotations

import time
from dataclasses import fields
from pathlib import Path
from typing import ClassVar

import torch

from thick_agents.algorithms.base import WorldModelAgent
from thick_agents.atomic import uninterrupted
from thick_agents.config import PlannerConfig
from thick_agents.data.datasets import open_dataset
from thick_agents.data.replay import SequenceReplay
from thick_agents.sb3.planner_policy import PlannerPolicy


class PlanningAgent(WorldModelAgent):
    """Shared base of ``PlaNet`` and ``ThickPlaNet`` (see the module docstring)."""

    policy_aliases: ClassVar[dict] = {"PlannerPolicy": PlannerPolicy}

    def __init__(self, env, preset: str = "cpu-small", *, policy=PlannerPolicy, **kwargs):
        super().__init__(env, preset, policy=policy, **kwargs)

    # ---- acting --------------------------------------------------------------------------
    def _explore(self, model_actions: torch.Tensor) -> torch.Tensor:
        """PlaNet's exploration while collecting online: Gaussian noise of std ``expl_noise`` on
        continuous actions; a uniformly random action with probability ``expl_noise`` (discrete)."""
        eps = self.cfg.planner.expl_noise
        if eps <= 0:
            return model_actions
        if self.policy.discrete:
            n, A = model_actions.shape
            swap = torch.rand(n, device=model_actions.device) < eps
            rand = torch.nn.functional.one_hot(torch.randint(A, (n,), device=model_actions.device), A).float()
            return torch.where(swap[:, None], rand, model_actions)
        return (model_actions + eps * torch.randn_like(model_actions)).clamp(-1, 1)

    # ---- training ------------------------------------------------------------------------
    def train(self) -> dict[str, float]:
        """One world-model update (Eq. 9, and Eq. 18 for THICK PlaNet) on a replay batch."""
        self.policy.set_training_mode(True)
        metrics = self.world_model.train_step(self.replay.sample())
        self._n_updates += 1
        for key, value in metrics.items():
            self._train_metrics.setdefault(key, []).append(float(value))
        return metrics

    def learn_offline(self, dataset: str | Path | SequenceReplay, n_updates: int, callback=None,
                      log_interval: int = 100, tb_log_name: str | None = None, progress_bar: bool = False):
        """Train the world model for ``n_updates`` on a dataset only (zero-shot set-up, Sec. 3.3).

        ``dataset``: a ``thick collect`` dataset folder, npz or Minari (``data/datasets.py``:
        ``read_dataset_into``), or a ``SequenceReplay``.
        ``callback``: SB3 callback(s); each update counts as one callback step, so a
        ``CheckpointCallback(save_freq=k)`` saves every k updates. Logs (stdout / csv /
        tensorboard) every ``log_interval`` updates. ``num_timesteps`` stays 0: no env step is taken.
        """
        from stable_baselines3.common.utils import configure_logger
        from tqdm import tqdm

        if isinstance(dataset, SequenceReplay):
            replay = dataset
        else:
            path = Path(dataset)
            if not path.is_dir():
                raise FileNotFoundError(f"no dataset folder at {path} (make one with `thick collect`)")
            cfg = self.cfg
            replay = open_dataset(path, **cfg.data.replay_kwargs(), seed=self.seed)
        if len(replay) == 0:
            raise ValueError(f"dataset {dataset} holds no episodes")
        self._check_dataset(replay)
        self.replay = replay
        if not self._custom_logger:
            self.set_logger(configure_logger(self.verbose, self.tensorboard_log, tb_log_name or type(self).__name__ + "_offline"))
            self._custom_logger = False
        callback = self._init_callback(callback, progress_bar=False)
        callback.on_training_start(locals(), globals())
        self.start_time, self._num_timesteps_at_start = time.time_ns(), self.num_timesteps
        for update in tqdm(range(1, n_updates + 1), desc=f"{type(self).__name__} offline", disable=not progress_bar):
            with uninterrupted("update"):
                self.train()
            callback.update_locals(locals())
            if not callback.on_step():
                break
            if log_interval and update % log_interval == 0:
                self.dump_logs()
        callback.on_training_end()
        return self

    def _check_dataset(self, replay: SequenceReplay) -> None:
        episode = replay.all_episodes()[0]  # a dataset may hold only an unfinished episode
        S, A = self.cfg.data.image_size, self.world_model.action_dim
        if episode["image"].shape[1:] != (S, S, 3):
            raise ValueError(f"dataset images are {episode['image'].shape[1:3]} but the model expects ({S}, {S}); "
                             f"collect with image_size={S} or train with overrides={{'image_size': ...}}")
        if episode["action"].shape[1:] != (A,):
            raise ValueError(f"dataset actions have width {episode['action'].shape[1]} but this env's action space "
                             f"needs {A}: was the dataset collected on another task?")

    PLANNER_KEYS: ClassVar[tuple[str, ...]] = tuple(f.name for f in fields(PlannerConfig))  # the planner section

    def set_planner(self, **settings) -> None:
        """Change planner settings of a (loaded) agent, e.g. ``set_planner(cem_candidates=200)``;
        the world model is untouched."""
        bad = sorted(set(settings) - set(self.PLANNER_KEYS))
        if bad:
            raise ValueError(f"not planner settings: {bad}; choose from {', '.join(self.PLANNER_KEYS)}")
        self.policy.cfg = self.policy.cfg.replace(**settings)   # the one config object; save() copies it
        self.policy.build_behaviour()

    def plan_flat(self) -> None:
        """Plan with PlaNet's CEM on this agent's world model from now on: for THICK PlaNet, its
        C-RSSM's low level planned flat (Σ r̂ over the horizon, no MCTS subgoals), the planner
        apart from the model (``thick bench zero-shot``'s ``planet-on-thick`` row). The
        world model is untouched; PlaNet already plans so."""
        self.policy.plan_flat = True
        self.policy.build_behaviour()

    # ---- save / load ---------------------------------------------------------------------
    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        names = ["policy", "policy.world_model.opt_low"]
        if self.THICK:
            names.append("policy.world_model.opt_high")
        return names, []


class PlaNet(PlanningAgent):
    """PlaNet (Hafner et al., 2019): CEM over action sequences in a flat RSSM (H = 12, 1000
    candidates, top 100, 10 iterations), first action executed, replanned every step."""

    THICK = False


class ThickPlaNet(PlanningAgent):
    """THICK PlaNet (Sec. 2.3.2): MCTS over high-level actions on temporal abstract roll-outs
    (Eq. 22) sets a subgoal ẑ_{τ-1}; CEM maximises Σ r̂ + κ·sim(z, ẑ^goal) (Eqs. 23-24); the
    subgoal is replanned when the context changes, at most every I = 3 steps."""

    THICK = True


__all__ = ["PlaNet", "PlanningAgent", "ThickPlaNet"]
