"""The agents' recurrent states, by name (SB3's ``predict(obs, state, episode_start)`` contract).

Both are ``NamedTuple``s, so a state is still the tuple of numpy arrays that SB3's
recurrent convention passes around (``state[0]`` is ``h``), and fields are read by name
everywhere in the toolkit. Arrays are batched over envs (first axis).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from thick_agents.planning.mpc import SubgoalState


class AgentState(NamedTuple):
    """Filter state of a world-model agent after acting."""

    h: np.ndarray        # (n, H) deterministic GRU state h_t
    c: np.ndarray        # (n, C) context c_t (C = 0 for the flat RSSM)
    z: np.ndarray        # (n, n_cat, n_cls) stochastic state z_t (one-hot samples or modes)
    action: np.ndarray   # (n, A) the model action a_t just taken (the next filter step's input)

    @classmethod
    def of(cls, state) -> "AgentState":
        """Accept any state this toolkit returned (or a plain tuple in its order)."""
        return state if isinstance(state, AgentState) else cls(*tuple(state)[:4])


class PlannerState(NamedTuple):
    """The planners' state: the filter state, the per-env subgoal memory (``SubgoalState``; THICK
    PlaNet, empty arrays for PlaNet) and the no-op memory (``frame``, ``tabu``)."""

    h: np.ndarray
    c: np.ndarray
    z: np.ndarray
    action: np.ndarray
    goal_logits: np.ndarray  # (n, n_cat, n_cls) l^goal of the current subgoal
    goal_age: np.ndarray     # (n,) steps since the subgoal was set
    has_goal: np.ndarray     # (n,) bool
    goal_action: np.ndarray  # (n, A) â_{τ-1}, the action predicted to complete the subgoal
    goal_passed: np.ndarray  # (n,) bool: â_{τ-1} was taken at the last step (a new subgoal is due)
    frame: np.ndarray        # (n, S, S, 3) uint8: the frame the last action was chosen on
    tabu: np.ndarray         # (n, A) bool: actions tried from that frame that left it unchanged

    @classmethod
    def build(cls, latent: AgentState, subgoal: SubgoalState, frame: np.ndarray | None = None,
              tabu: np.ndarray | None = None) -> "PlannerState":
        latent = AgentState.of(latent)
        n, A = latent.action.shape
        frame = np.zeros((n, 0, 0, 3), np.uint8) if frame is None else frame
        tabu = np.zeros((n, A), bool) if tabu is None else tabu
        return cls(*latent, subgoal.goal_logits, subgoal.age, subgoal.has_goal, subgoal.goal_action, subgoal.passed,
                   frame, tabu)

    @property
    def latent(self) -> AgentState:
        return AgentState(self.h, self.c, self.z, self.action)

    @property
    def subgoal(self) -> SubgoalState:
        return SubgoalState(np.asarray(self.goal_logits, np.float32), np.asarray(self.goal_age, np.int64),
                            np.asarray(self.has_goal, bool), np.asarray(self.goal_action, np.float32),
                            np.asarray(self.goal_passed, bool))

    @classmethod
    def of(cls, state) -> "PlannerState | None":
        """A ``PlannerState`` from what ``predict`` returned earlier; None if it holds no subgoal."""
        if isinstance(state, PlannerState):
            return state
        return cls(*state) if state is not None and len(state) == len(cls._fields) else None


class DirectorState(NamedTuple):
    """Director's state: the filter state plus each env's current manager goal and its age."""

    h: np.ndarray
    c: np.ndarray
    z: np.ndarray
    action: np.ndarray
    skill: np.ndarray     # (n, G*C) the manager's one-hot skill code
    goal: np.ndarray      # (n, H) the goal state it decodes to (h-space)
    goal_age: np.ndarray  # (n,) int: worker steps taken towards the goal; K (skill_duration) = time for a new one

    @classmethod
    def of(cls, state) -> "DirectorState | None":
        """A ``DirectorState`` from what ``predict`` returned earlier; None if it holds no goal."""
        if isinstance(state, DirectorState):
            return state
        return cls(*state) if state is not None and len(state) == len(cls._fields) else None
