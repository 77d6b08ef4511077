"""``DirectorPolicy``: the SB3 policy of ``Director``.

The flat world-model filter of ``ThickPolicy``; the action comes from Director's worker, conditioned
on the goal the manager set (``behavior/director.py``). ``predict`` follows SB3's recurrent
convention; the ``state`` tuple (``DirectorState``) carries each env's goal as well::

    (h, c, z, prev_action, skill, goal, goal_age)

A new goal is chosen at an episode start (``episode_start``, or no state) and when an env has
followed its goal for K = ``skill_duration`` steps (``goal_age`` = K; ``env_skill_duration``), so
batched envs keep their own goals. ``set_goal`` replaces the manager's goal (e.g. by the state of a target image).
"""
from __future__ import annotations

import numpy as np
import torch

from thick_agents.behavior.director import Hierarchy
from thick_agents.sb3.policy import ThickPolicy
from thick_agents.sb3.states import AgentState, DirectorState


class DirectorPolicy(ThickPolicy):
    """World-model filter + Director's manager and worker (see the module docstring)."""

    def build_behaviour(self) -> None:
        """``actor_critic`` is the ``Hierarchy`` (manager, worker, goal autoencoder): what the
        agent's ``train`` updates, with the same ``train_step(wm, posts, is_terminal)``."""
        self.actor_critic = Hierarchy(self.world_model, self.cfg).to(self.world_model.device)

    @property
    def hierarchy(self) -> Hierarchy:
        return self.actor_critic

    def initial_state(self, n_envs: int) -> DirectorState:
        base = super().initial_state(n_envs)
        return DirectorState(*base, skill=np.zeros((n_envs, self.hierarchy.skill_dim), np.float32),
                             goal=np.zeros((n_envs, self.world_model.rssm.H), np.float32),
                             goal_age=np.full(n_envs, self.cfg.director.skill_duration, np.int64))

    def pack_state(self, post, model_action, previous=None) -> DirectorState:
        base = super().pack_state(post, model_action)
        kept = DirectorState.of(previous) or self.initial_state(len(base.h))
        return DirectorState(*base, kept.skill, kept.goal, kept.goal_age)

    @torch.no_grad()
    def act(self, post: dict[str, torch.Tensor], deterministic: bool = False) -> torch.Tensor:
        """One worker action per env towards a fresh manager goal."""
        return self.act_and_pack(post, None, None, deterministic)[0]

    @torch.no_grad()
    def act_and_pack(self, post, state, episode_start, deterministic: bool = False):
        n, dev = post["h"].shape[0], post["h"].device
        memory = DirectorState.of(state) or self.initial_state(n)
        age = np.asarray(memory.goal_age, np.int64).reshape(n)
        starts = np.zeros(n, bool) if episode_start is None else np.asarray(episode_start, bool).reshape(n)
        new = starts | (age >= self.cfg.director.skill_duration)                                # env_skill_duration
        feat = self.world_model.rssm.features(post)
        skill = torch.as_tensor(memory.skill, device=dev, dtype=torch.float32)
        goal = torch.as_tensor(memory.goal, device=dev, dtype=torch.float32)
        if new.any():
            fresh_skill, fresh_goal = self.hierarchy.propose(feat, deterministic)
            mask = torch.as_tensor(new, device=dev)[:, None]
            skill, goal = torch.where(mask, fresh_skill, skill), torch.where(mask, fresh_goal, goal)
        action = self.hierarchy.act(feat, goal, deterministic)
        as_np = lambda t: t.cpu().numpy().astype(np.float32)  # noqa: E731
        base = super().pack_state(post, action)
        return action, DirectorState(*base, as_np(skill), as_np(goal), np.where(new, 1, age + 1))

    def set_goal(self, state, goal: np.ndarray) -> DirectorState:
        """``state`` with the goal of every env replaced by ``goal`` ``(n, H)`` (an h-space state,
        e.g. the filtered h of a target image) for the next K steps, as if the manager had just set it
        (an ``episode_start`` in the next ``predict`` still asks the manager for a new one)."""
        memory = DirectorState.of(state)
        if memory is None:
            raise ValueError("set_goal needs a state returned by predict (a DirectorState)")
        goal = np.asarray(goal, np.float32).reshape(len(memory.h), -1)
        if goal.shape[1] != self.world_model.rssm.H:
            raise ValueError(f"a goal lives in h-space, width {self.world_model.rssm.H}; got width {goal.shape[1]}")
        return memory._replace(goal=goal, goal_age=np.zeros(len(goal), np.int64))


__all__ = ["AgentState", "DirectorPolicy", "DirectorState"]
