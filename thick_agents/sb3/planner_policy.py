"""``PlannerPolicy``: the SB3 policy of the MPC agents (PlaNet, THICK PlaNet).

The same world-model filter as ``ThickPolicy``; the action comes from a planner instead of an
actor: CEM in the flat model (PlaNet) or MCTS subgoals + subgoal-guided CEM (THICK PlaNet,
``thick_agents.planning.mpc``). ``predict`` follows SB3's recurrent convention; for THICK
PlaNet the ``state`` tuple carries the subgoal memory as well::

    (h, c, z, prev_action, goal_logits, goal_age, has_goal)

so batched envs keep their own subgoals, and ``episode_start`` forces a new subgoal.

With ``record_subgoals = True``, ``subgoal_log`` records every high-level plan (env index, high-level action, the subgoal's
mode ẑ_{τ-1} and context c_t) for the subgoal pictures of ``thick eval``; clear it with
``subgoal_log.clear()``.
"""
from __future__ import annotations

import numpy as np
import torch

from thick_agents.planning.mpc import FlatMPC, SubgoalMPC, SubgoalState
from thick_agents.sb3.states import AgentState, PlannerState
from thick_agents.sb3.policy import ThickPolicy


class PlannerPolicy(ThickPolicy):
    """World-model filter + model-predictive planner (see the module docstring)."""

    def build_behaviour(self) -> None:
        cfg = self.cfg
        pc = cfg.planner
        common = dict(horizon=pc.cem_horizon, candidates=pc.cem_candidates, top_k=pc.cem_top_k,
                      iterations=pc.cem_iterations, continuation=pc.cem_continuation)
        if self.thick:
            self.planner = SubgoalMPC(self.world_model, kappa=pc.long_horizon_scale, similarity=pc.subgoal_similarity,
                                      simulations=pc.mcts_simulations, discount=pc.mcts_discount,
                                      inhibit=pc.replan_inhibit, rng=np.random.default_rng(0), **common)
        else:
            self.planner = FlatMPC(self.world_model, **common)
        self.record_subgoals = False
        self.subgoal_log: list[dict] = []

    def initial_state(self, n_envs: int) -> AgentState | PlannerState:
        base = super().initial_state(n_envs)
        if not self.thick:
            return base
        wmc = self.cfg.world_model
        return PlannerState.build(base, SubgoalState.empty(n_envs, wmc.stoch_categoricals, wmc.stoch_classes))

    def pack_state(self, post, model_action, previous=None) -> AgentState | PlannerState:
        base = super().pack_state(post, model_action)
        if not self.thick:
            return base
        kept = PlannerState.of(previous) or self.initial_state(len(base.h))
        return PlannerState.build(base, kept.subgoal)

    @torch.no_grad()
    def act(self, post: dict[str, torch.Tensor], deterministic: bool = False) -> torch.Tensor:
        """One planner action per env, replanning from scratch (for THICK PlaNet: a fresh subgoal)."""
        return self.act_and_pack(post, None, None, deterministic)[0]

    @torch.no_grad()
    def act_and_pack(self, post, state, episode_start, deterministic: bool = False):
        self.world_model.eval()
        if not self.thick:
            action = self.planner.act(post, deterministic)
            return action, self.pack_state(post, action)
        n = post["h"].shape[0]
        memory = (PlannerState.of(state) or self.initial_state(n)).subgoal
        starts = np.ones(n, bool) if state is None else episode_start
        action, memory, events = self.planner.act(post, memory, starts, deterministic)
        if self.record_subgoals:
            self.subgoal_log.extend(events)
        return action, PlannerState.build(super().pack_state(post, action), memory)
