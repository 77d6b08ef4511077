"""Model-predictive control in a learned world model: PlaNet's CEM and THICK PlaNet (Sec. 2.3.2).

Data flows one way: posterior state s_t of the filter -> (THICK only) MCTS over high-level
actions on temporal abstract roll-outs (Alg. 1, Eq. 22) -> subgoal logits l^goal ->
CEM over low-level action sequences, every candidate imagined in ONE batched prior roll-out
(Eq. 23 objective with the Eq. 24 similarity) -> the first action.

``FlatMPC``   : PlaNet. CEM maximising Σ_{t'} r̂_{t'} over H = 12 steps, replanning every step.
``SubgoalMPC``: THICK PlaNet. As ``FlatMPC`` plus κ · sim(z_{t'}, ẑ^goal) inside the sum; the
                subgoal comes from MCTS and is replanned only when the context changes
                (c_t ≠ c_{t-1}), at most once every I = 3 steps (Alg. 3 lines 6-8, Suppl. D.5).

Passing a subgoal (``completion="gate"``, beyond the paper). The subgoal ẑ_{τ-1} is the state
*before* the context change, and Eq. 23 rewards only being close to it: on a grid an agent that
stands on the key is as close as it gets, and the action that causes the change (the PICKUP) earns
nothing more. The high level also predicts that action, â_{τ-1} (Alg. 1 line 5). With ``"gate"``
the planner takes â_{τ-1} whenever the world model predicts that it changes the context from
the current state, i.e. the noise-free gate of c_{t+1} = g(â_{τ-1}, c_t, z_t) opens (Eq. 2: the
very step the deterministic filter takes next), and the change is the action's doing: some
other action would leave the gate shut (right after a reset every action opens it while the
context settles, and taking â_{τ-1} there only corrupts the context); and it plans a new subgoal at the next step,
whatever the subgoal's age (a completed subgoal is never kept). ``"none"`` is the paper's rule
(Eq. 23 alone). The authors' release plans only with continuous actions (its discrete planner
raises NotImplementedError), so the discrete design is this toolkit's; the rule applies to
discrete actions only (for continuous ones ``"gate"`` acts as ``"none"``).

Repeated no-ops (``noop_tabu`` of the planner section, discrete actions, beyond the paper; the
policy keeps the memory): the filter is deterministic, so an action that leaves the frame as it
was poses the same planning problem again, and the planner would choose the same useless action
for ever (a move into a wall, a PICKUP with nothing underfoot). The policy passes ``allowed``:
every action already tried from the current frame without changing it is ruled out until the
frame changes (all again once none is left).

Both plan for a batch of B envs at once (CEM's ``batch``); the MCTS runs per env that
needs a new subgoal. Neither holds per-episode state: ``SubgoalMPC.act`` takes and returns
the subgoal state explicitly (``SubgoalState``), so the SB3 policy can carry it in its
recurrent ``state`` tuple.
"""
from __future__ import annotations

from dataclasses import KW_ONLY, dataclass
from typing import ClassVar

import numpy as np
import torch

from thick_agents.config import PlannerConfig
from thick_agents.planning.cem import cem_plan
from thick_agents.planning.mcts import Expansion, mcts_search_many
from thick_agents.planning.objectives import goal_similarity, subgoal_return
from thick_agents.world_model.abstract import abstract_step_all
from thick_agents.world_model.gatel0rd import context_changed

__all__ = ["COMPLETIONS", "FlatMPC", "SubgoalMPC", "SubgoalState", "imagined_returns"]

COMPLETIONS = ("gate", "none")  # how THICK PlaNet passes a reached subgoal (see the module docstring)


@torch.no_grad()
def imagined_returns(wm, start: dict, actions: torch.Tensor, goal_logits: torch.Tensor | None = None,
                     kappa: float = 0.0, sample: bool = True, continuation: bool = False,
                     similarity: str = "probs") -> torch.Tensor:
    """Score B x N candidate action sequences in one batched prior roll-out.

    ``start``: posterior state ``{c, h, z}`` of ``(B, ...)``; ``actions (B, N, H, A)`` model
    actions; ``goal_logits (B, n_cat, n_cls)`` or None. Returns ``(B, N)``:
    Σ_{t'} r̂_{t'} (PlaNet) or Σ_{t'} r̂_{t'} + κ·sim(z_{t'}, ẑ^goal) (Eq. 23). ``sample``: draw
    z_{t'} from the prior (PlaNet) or take its mode (deterministic, for tests). ``continuation``
    (models with a discount head; not in the paper, whose Sawyer tasks never end): step t' counts
    with weight Π_{k<t'} P(continue | s_k), so nothing imagined after a predicted termination
    (a death, a reached exit) adds to the score. ``similarity``: Eq. 24's sim, ``"probs"``
    (the release) or ``"log_probs"`` (see ``planning.objectives``)."""
    sim = goal_similarity(similarity)
    B, N, H, A = actions.shape
    state = {k: start[k].unsqueeze(1).expand(B, N, *start[k].shape[1:]).reshape(B * N, *start[k].shape[1:])
             for k in ("c", "h", "z")}
    flat = actions.reshape(B * N, H, A)
    goal = None if goal_logits is None else goal_logits.repeat_interleave(N, 0)  # (B*N, n_cat, n_cls)
    weigh = continuation and wm.heads.discount is not None
    alive = torch.ones(B * N, device=flat.device)
    rewards, sims = [], []
    for t in range(H):                      # only what the objective needs is kept per step
        state = wm.rssm.img_step(state, flat[:, t], sample, coarse=False)
        feat = wm.rssm.features(state)
        rewards.append(wm.heads.reward(feat).squeeze(-1) * alive)                  # r̂_{t'}, Eq. 7
        if goal is not None:
            sims.append(sim(state["logits"], goal) * alive)                          # Eq. 24
        if weigh:
            alive = alive * torch.sigmoid(wm.heads.discount(feat).squeeze(-1))     # P(continue | s_{t'})
    rewards = torch.stack(rewards, -1)                                             # (B*N, H)
    if goal is None:
        return rewards.sum(-1).reshape(B, N)                                       # PlaNet's objective
    return subgoal_return(rewards, torch.stack(sims, -1), kappa).reshape(B, N)     # Eq. 23


@dataclass
class FlatMPC:
    """PlaNet's planner (Table 1 / PlaNet: H = 12, 1000 candidates, top 100, 10 iterations: the
    ``planner`` section's defaults). Its settings are ``planner`` fields (``CONFIG_FIELDS``);
    ``from_config`` builds one from that section."""

    CONFIG_FIELDS: ClassVar[dict[str, str]] = {
        "horizon": "cem_horizon", "candidates": "cem_candidates", "top_k": "cem_top_k",
        "iterations": "cem_iterations", "continuation": "cem_continuation", "similarity": "subgoal_similarity"}

    wm: object
    _: KW_ONLY
    horizon: int
    candidates: int
    top_k: int
    iterations: int
    continuation: bool
    similarity: str
    generator: torch.Generator | None = None

    @classmethod
    def from_config(cls, wm, cfg: PlannerConfig, **kwargs):
        """The planner of the ``planner`` section ``cfg`` on ``wm``; ``kwargs``: the rest (generators)."""
        return cls(wm, **{name: getattr(cfg, field) for name, field in cls.CONFIG_FIELDS.items()}, **kwargs)

    def _cem(self, post: dict, goal_logits: torch.Tensor | None, kappa: float, deterministic: bool,
             allowed: np.ndarray | None = None):
        wm = self.wm
        B = post["h"].shape[0]
        discrete = wm.action_dim if wm.discrete else None

        def evaluate(actions):                                               # (B, N, H, A) -> (B, N)
            return imagined_returns(wm, post, actions, goal_logits, kappa, continuation=self.continuation,
                                    similarity=self.similarity)

        plan, info = cem_plan(evaluate, wm.action_dim, self.horizon, self.candidates, self.top_k, self.iterations,
                              discrete=discrete, generator=self.generator, device=post["h"].device, batch=B,
                              allowed=torch.as_tensor(allowed) if discrete and allowed is not None else None)
        return plan[:, 0], info                                              # execute the first action

    def act(self, post: dict, deterministic: bool = True, allowed: np.ndarray | None = None) -> torch.Tensor:
        """Model actions ``(B, A)`` for posterior states ``post`` (``(B, ...)``); ``allowed (B, A)``
        bool: the actions the first step may take (discrete; None: all)."""
        return self._cem(post, None, 0.0, deterministic, allowed)[0]


@dataclass
class SubgoalState:
    """Per-env subgoal memory of THICK PlaNet (numpy, batched over B envs)."""

    goal_logits: np.ndarray     # (B, n_cat, n_cls) l^goal of the current subgoal
    age: np.ndarray             # (B,) steps since the subgoal was set (t - t^plan)
    has_goal: np.ndarray        # (B,) bool
    goal_action: np.ndarray     # (B, A) â_{τ-1}, the action predicted to complete the subgoal
    passed: np.ndarray          # (B,) bool: â_{τ-1} was taken at the last step

    @classmethod
    def empty(cls, B: int, n_cat: int, n_cls: int, action_dim: int = 0) -> "SubgoalState":
        return cls(np.zeros((B, n_cat, n_cls), np.float32), np.zeros(B, np.int64), np.zeros(B, bool),
                   np.zeros((B, action_dim), np.float32), np.zeros(B, bool))


@dataclass
class SubgoalMPC(FlatMPC):
    """THICK PlaNet's planner: MCTS subgoals (Eq. 22) + subgoal-guided CEM (Eqs. 23-24)."""

    CONFIG_FIELDS: ClassVar[dict[str, str]] = {
        **FlatMPC.CONFIG_FIELDS, "kappa": "long_horizon_scale", "simulations": "mcts_simulations",
        "discount": "mcts_discount", "inhibit": "replan_inhibit", "completion": "subgoal_completion"}

    _: KW_ONLY
    kappa: float
    simulations: int
    discount: float
    inhibit: int
    completion: str
    max_depth: int | None = None
    rng: np.random.Generator | None = None
    gate_noise: bool | None = None   # the abstract roll-outs' gate noise (None: the preset's; False: none)

    def __post_init__(self):
        if self.completion not in COMPLETIONS:
            raise ValueError(f"completion must be one of {COMPLETIONS}, got {self.completion!r}")

    def plan_subgoal(self, c: torch.Tensor, z: torch.Tensor, noise: bool = True) -> tuple[int, torch.Tensor, dict]:
        """MCTS from one abstract state ``c (C,)``, ``z (n_cat, n_cls)``. Returns the best first
        high-level action Â*, its subgoal logits l^goal of ẑ_{τ-1} ``(n_cat, n_cls)`` (F_θ, Eq. 14)
        and the search info (plus ``subgoal_z`` = the subgoal's mode, for decoding)."""
        return self.plan_subgoals(c[None], z[None], noise)[0]

    def plan_subgoals(self, c: torch.Tensor, z: torch.Tensor, noise: bool = True) -> list[tuple[int, torch.Tensor, dict]]:
        """:meth:`plan_subgoal` from K abstract states ``c (K, C)``, ``z (K, n_cat, n_cls)`` at once:
        one MCTS tree each, every round of simulations expanded in one batched Alg. 1 call
        (``mcts_search_many``). Returns one ``(Â*, l^goal, info)`` per state, in order."""
        wm = self.wm

        def expand_many(states):
            out = abstract_step_all(wm, torch.stack([sc for sc, _ in states]), torch.stack([sz for _, sz in states]),
                                    sample=False, noise=self.gate_noise)
            return [Expansion.from_abstract_step(out, row=i) for i in range(len(states))]

        results = mcts_search_many(list(zip(c, z)), expand_many, wm.high_level.n_actions, self.simulations,
                                   self.discount, exploration_fraction=0.25 if noise else 0.0,
                                   max_depth=self.max_depth, generator=self.rng)
        plans = []
        for best, info in results:
            aux = info["root_expansion"].aux
            info["subgoal_z"] = aux["z_before"][0, best]
            info["subgoal_action"] = aux["a_before"][0, best]                 # â_{τ-1}
            info["subgoal_dt"] = aux["delta"][0, best]                        # Δτ̂
            plans.append((best, aux["z_before_logits"][0, best], info))
        return plans

    def completes(self, post: dict, goal_action: torch.Tensor) -> torch.Tensor:
        """``(B,)`` bool: the world model predicts that ``goal_action (B, A)`` taken now changes the
        context *because of* that action: the noise-free gate of Eq. 2 from c_t, z_t opens for it and
        stays shut for at least one other action (where every action opens it, e.g. while the context
        settles after a reset, the change is not the action's doing). Discrete actions."""
        B, A = goal_action.shape
        every = torch.eye(A, device=goal_action.device).expand(B, A, A)               # (B, A actions, A)
        c = post["c"].unsqueeze(1).expand(B, A, post["c"].shape[-1])
        z = post["z"].unsqueeze(1).expand(B, A, *post["z"].shape[1:])
        _, gate = self.wm.rssm.context_step(every, c, z, noise=False)
        opens = context_changed(gate)                                                   # (B, A)
        chosen = (opens & (goal_action > 0.5)).any(-1)
        return chosen & ~opens.all(-1)

    def update_subgoals(self, post: dict, state: SubgoalState, starts: np.ndarray | None = None,
                        deterministic: bool = True) -> tuple[SubgoalState, np.ndarray, list[dict]]:
        """THICK PlaNet's subgoal rule for B envs (Alg. 3 lines 6-8), without acting: a new subgoal
        at an episode start (``starts (B,)``), when there is none, when the context changed
        (c_t ≠ c_{t-1}, from ``post["gate"]``) and the subgoal is at least I = ``inhibit`` steps old,
        and when ``state.passed`` says the last one was passed or reached. ``state.age`` counts
        the steps since each subgoal was set. Returns the subgoal state (age 0 and ``passed``
        False where a new subgoal was planned), the ``(B,)`` bool mask of the envs that replanned
        and one event per replan (as ``act``'s; ``subgoal_dt`` is its Δτ̂)."""
        B = post["h"].shape[0]
        starts = np.zeros(B, bool) if starts is None else np.asarray(starts, bool).reshape(B)
        changed = context_changed(post["gate"]).cpu().numpy() if "gate" in post else np.zeros(B, bool)
        age = np.where(starts, 0, state.age)
        has_goal = state.has_goal & ~starts
        goal_action = state.goal_action.copy()
        passed = state.passed & ~starts
        replan = ~has_goal | (changed & (age >= self.inhibit)) | passed        # Alg. 3 line 6 (+ a passed subgoal)
        goal_logits = state.goal_logits.copy()
        events = []
        rows = np.flatnonzero(replan)
        idx = torch.as_tensor(rows, device=post["c"].device)
        plans = self.plan_subgoals(post["c"][idx], post["z"][idx], noise=not deterministic) if len(rows) else []
        for i, (a_hl, logits, info) in zip(rows, plans):                        # Alg. 3 line 7, all envs at once
            goal_logits[i] = logits.cpu().numpy()
            goal_action[i] = info["subgoal_action"].float().cpu().numpy()
            age[i] = 0                                                          # Alg. 3 line 8
            events.append({"env": int(i), "step_age": int(state.age[i]), "action": a_hl,
                           "subgoal_z": info["subgoal_z"], "subgoal_action": info["subgoal_action"],
                           "subgoal_dt": float(info["subgoal_dt"]),
                           "c": post["c"][i], "visit_counts": info["visit_counts"], "q_values": info["q_values"],
                           "prior": info["prior"]})
        return SubgoalState(goal_logits, age, has_goal | replan, goal_action, passed & ~replan), replan, events

    def act(self, post: dict, state: SubgoalState, starts: np.ndarray | None = None,
            deterministic: bool = True, allowed: np.ndarray | None = None) -> tuple[torch.Tensor, SubgoalState, list[dict]]:
        """One MPC step for B envs. ``starts (B,)``: episode starts (a new episode always plans a
        subgoal, as t^plan = -I in Alg. 3); ``allowed (B, A)`` bool: the actions this step may take
        (discrete; None: all). Returns model actions ``(B, A)``, the new subgoal
        state and, per env that replanned, ``{"env", "action", "subgoal_z", "c", ...}`` events."""
        B = post["h"].shape[0]
        dev = post["h"].device
        memory, _, events = self.update_subgoals(post, state, starts, deterministic)
        goal_logits, age, has_goal, goal_action = memory.goal_logits, memory.age, memory.has_goal, memory.goal_action
        goal = torch.as_tensor(goal_logits, device=dev)
        take = np.zeros(B, bool)
        if self.completion == "gate" and self.wm.discrete:                      # pass the subgoal: take â_{τ-1}
            take = self.completes(post, torch.as_tensor(goal_action, device=dev)).cpu().numpy() & has_goal
            if allowed is not None:                                             # â_{τ-1} itself may be ruled out
                take &= (np.asarray(allowed, bool) & (goal_action > 0.5)).any(-1)
        if take.all():
            action = torch.as_tensor(goal_action, device=dev)
        else:
            action, _ = self._cem(post, goal, self.kappa, deterministic, allowed)  # Alg. 3 line 9, Eq. 23
            if take.any():
                action = torch.where(torch.as_tensor(take, device=dev)[:, None],
                                     torch.as_tensor(goal_action, device=dev), action)
        return action, SubgoalState(goal_logits, age + 1, has_goal, goal_action, take), events
