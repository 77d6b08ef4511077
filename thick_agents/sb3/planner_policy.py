"""``PlannerPolicy``: the SB3 policy of the MPC agents (PlaNet, THICK PlaNet).

The same world-model filter as ``ThickPolicy``; the action comes from a planner instead of an
actor: CEM in the flat model (PlaNet) or MCTS subgoals + subgoal-guided CEM (THICK PlaNet,
``thick_agents.planning.mpc``). ``predict`` follows SB3's recurrent convention; for THICK
PlaNet the ``state`` tuple carries the subgoal memory as well, and for both planners the no-op
memory (``thick_agents.sb3.states.PlannerState``)::

    (h, c, z, prev_action, goal_logits, goal_age, has_goal, goal_action, goal_passed, frame, tabu)

so batched envs keep their own subgoals, and ``episode_start`` forces a new subgoal. PlaNet's
subgoal fields are empty arrays.

No-op memory (``noop_tabu``, discrete actions): when the frame is the one the last action was
chosen on, that action is added to ``tabu`` and the planner may not choose it; a changed frame
(or an episode start) clears it (``thick_agents.planning.mpc``).

``plan_flat = True`` (set by ``PlanningAgent.plan_flat()``): THICK PlaNet's policy plans with PlaNet's
CEM (``FlatMPC``) on its own C-RSSM's low level, no MCTS subgoals: the zero-shot benchmark's
"PlaNet on THICK PlaNet's model" row, which keeps the model and changes only the planner.

With ``record_subgoals = True``, ``subgoal_log`` records every high-level plan (env index, high-level action, the subgoal's
mode ẑ_{τ-1} and context c_t) for the subgoal pictures of ``thick eval``; clear it with
``subgoal_log.clear()``.
"""
from __future__ import annotations

import numpy as np
import torch

from thick_agents.planning.mpc import FlatMPC, SubgoalMPC, SubgoalState
from thick_agents.sb3.states import PlannerState
from thick_agents.sb3.policy import ThickPolicy


class PlannerPolicy(ThickPolicy):
    """World-model filter + model-predictive planner (see the module docstring)."""

    plan_flat = False

    @property
    def subgoals(self) -> bool:
        """Whether the planner sets subgoals (THICK PlaNet, unless ``plan_flat``)."""
        return self.thick and not self.plan_flat

    def build_behaviour(self) -> None:
        pc = self.cfg.planner
        if self.subgoals:
            self.planner = SubgoalMPC.from_config(self.world_model, pc, rng=np.random.default_rng(0))
        else:
            self.planner = FlatMPC.from_config(self.world_model, pc)
        self.record_subgoals = False
        self.subgoal_log: list[dict] = []

    def initial_state(self, n_envs: int) -> PlannerState:
        base = super().initial_state(n_envs)
        wmc, A = self.cfg.world_model, self.world_model.action_dim
        shape = (wmc.stoch_categoricals, wmc.stoch_classes) if self.thick else (0, 0)
        return PlannerState.build(base, SubgoalState.empty(n_envs, *shape, A if self.thick else 0))

    def pack_state(self, post, model_action, previous=None) -> PlannerState:
        base = super().pack_state(post, model_action)
        kept = PlannerState.of(previous) or self.initial_state(len(base.h))
        return PlannerState.build(base, kept.subgoal, kept.frame, kept.tabu)

    def filter(self, obs, state, episode_start, deterministic: bool = False):
        post = super().filter(obs, state, episode_start, deterministic)
        post["frame"] = self.preprocess(obs)                  # for the no-op memory (not a model tensor)
        return post

    def _tabu(self, frame: np.ndarray, previous: PlannerState | None, starts: np.ndarray) -> np.ndarray:
        """``(n, A)`` bool: the actions already tried from ``frame`` without changing it."""
        n, A = len(frame), self.world_model.action_dim
        if not (self.discrete and self.cfg.planner.noop_tabu) or previous is None \
                or previous.frame.shape != frame.shape:
            return np.zeros((n, A), bool)
        same = (previous.frame == frame).reshape(n, -1).all(-1) & ~np.asarray(starts, bool).reshape(n)
        last = np.eye(A, dtype=bool)[np.asarray(previous.action).argmax(-1)]
        tabu = np.where(same[:, None], np.asarray(previous.tabu, bool) | last, False)
        tabu[tabu.all(-1)] = False                            # every action tried: all may be tried again
        return tabu

    @torch.no_grad()
    def act(self, post: dict[str, torch.Tensor], deterministic: bool = False) -> torch.Tensor:
        """One planner action per env, replanning from scratch (for THICK PlaNet: a fresh subgoal)."""
        return self.act_and_pack(post, None, None, deterministic)[0]

    @torch.no_grad()
    def act_and_pack(self, post, state, episode_start, deterministic: bool = False):
        self.world_model.eval()
        post = dict(post)
        n = post["h"].shape[0]
        frame = post.pop("frame", None)
        previous = PlannerState.of(state)
        if state is None:
            starts = np.ones(n, bool)
        else:
            starts = np.zeros(n, bool) if episode_start is None else np.asarray(episode_start, bool).reshape(n)
        tabu = np.zeros((n, self.world_model.action_dim), bool) if frame is None else self._tabu(frame, previous, starts)
        allowed = ~tabu if tabu.any() else None
        memory = (previous or self.initial_state(n)).subgoal
        if not self.subgoals:
            action = self.planner.act(post, deterministic, allowed)
        else:
            action, memory, events = self.planner.act(post, memory, starts, deterministic, allowed)
            if self.record_subgoals:
                self.subgoal_log.extend(events)
        return action, PlannerState.build(super().pack_state(post, action), memory, frame, tabu)
