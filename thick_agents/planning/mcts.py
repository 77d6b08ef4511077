"""High-level planning of THICK PlaNet: MuZero-style MCTS over high-level actions Â (Eq. 22).

A node holds an abstract state (c, ẑ^c) of a temporal abstract roll-out (Alg. 1). Expanding a
node makes ONE call ``expand(state)`` that predicts, for all ``n_actions`` high-level actions
at once, the outcome of the next segment (see ``Expansion``). The edge (node, Â) then carries

    u  = r̂^γ_{t:τ} + γ^{Δτ̂} · r̂^c_τ        (edge reward)
    d  = γ^{Δτ̂} · γ̂^c_τ                     (edge discount)

so that the backed-up return of a path Â_{1:K} is R = u_1 + d_1 (u_2 + d_2 (… + d_{K-1} u_K)),
which is exactly the recursion of Eq. 22 (``abstract_return``). Eq. 22 has no value term at
the end (R_K = r̂^γ + γ^{Δτ̂} r̂^c), so leaves are worth 0 unless ``expand`` supplies an
optional node value (an extension, e.g. a long-horizon critic v_χ; off by default).

The tree is plain Python/numpy on CPU; ``expand`` may run torch on any device.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numpy as np

__all__ = ["Expansion", "abstract_return", "edge_reward_discount", "mcts_search", "mcts_search_many",
           "index_state"]


@dataclass
class Expansion:
    """What ``expand(state)`` returns for one node, for all A = ``n_actions`` actions.

    Fields (arrays/tensors of shape ``(A,)`` unless noted; torch tensors on any device are
    accepted and moved to numpy):
        next_states: the children's abstract states (c_τ, ẑ^c_τ); a tensor/array with leading
            dim A, a tuple/namedtuple/dict of such, or a ``list`` of A per-action states
            (see ``index_state``).
        prior: P(Â | c, z) of THIS node (Eq. 15), ``(A,)``, non-negative, sums to 1.
        reward_gamma: r̂^γ_{t:τ}, discounted reward accumulated inside the segment.
        dt: Δτ̂, predicted elapsed time of the segment.
        coarse_reward: r̂^c_τ at the context change (zeros if None).
        coarse_discount: γ̂^c_τ, continuation probability (ones if None, i.e. no terminations).
        value: optional scalar value of THIS node (not in Eq. 22; default None → 0).
        aux: anything else to keep (e.g. the subgoals ẑ_{τ-1} per action); returned for the root.
    """
    next_states: Any
    prior: Any
    reward_gamma: Any
    dt: Any
    coarse_reward: Any = None
    coarse_discount: Any = None
    value: Any = None
    aux: Any = None

    @classmethod
    def from_abstract_step(cls, out: dict, row: int = 0) -> "Expansion":
        """Build from a dict of ``(N, A, ...)`` tensors as produced by
        ``thick_agents.world_model.abstract_step_all`` (keys ``c``, ``z``, ``prior``,
        ``reward_gamma``, ``delta``, optional ``reward``, ``discount``), for its state ``row``;
        the next states are the tuple ``(c_τ (A, C), ẑ^c_τ (A, n_cat, n_cls))`` -- so a child's
        state is ``(c (C,), z (n_cat, n_cls))`` -- and ``aux`` the row's dict of ``(1, A, ...)``
        tensors (e.g. ``z_before`` = the subgoals ẑ_{τ-1} per action). Typical use::

            def expand(state):
                c, z = state
                return Expansion.from_abstract_step(abstract_step_all(wm, c[None], z[None]))
        """
        aux = out if len(out["c"]) == 1 else {k: v[row:row + 1] for k, v in out.items() if v is not None}
        sq = lambda k: aux[k][0] if k in aux and aux[k] is not None else None  # noqa: E731
        return cls(next_states=(aux["c"][0], aux["z"][0]), prior=sq("prior"), reward_gamma=sq("reward_gamma"),
                   dt=sq("delta"), coarse_reward=sq("reward"), coarse_discount=sq("discount"), aux=aux)


def _np(x: Any, n: int | None = None, fill: float | None = None) -> np.ndarray:
    if x is None:
        return np.full(n, fill, dtype=np.float64)
    if hasattr(x, "detach"):
        x = x.detach().float().cpu().numpy()
    a = np.asarray(x, dtype=np.float64).reshape(-1)
    if n is not None and a.shape != (n,):
        raise ValueError(f"expected {n} values (one per high-level action), got shape {a.shape}")
    return a


def index_state(states: Any, a: int) -> Any:
    """Child ``a`` of ``Expansion.next_states``: tensors/arrays are indexed on dim 0, dicts and
    tuples (incl. namedtuples) element-wise, and a ``list`` is taken as A per-action states."""
    if isinstance(states, list):
        return states[a]
    if isinstance(states, dict):
        return {k: index_state(v, a) for k, v in states.items()}
    if isinstance(states, tuple):
        vals = [index_state(v, a) for v in states]
        return type(states)(*vals) if hasattr(states, "_fields") else tuple(vals)
    return states[a]


def edge_reward_discount(reward_gamma, dt, coarse_reward=None, coarse_discount=None, gamma: float = 0.997):
    """Per-segment terms of Eq. 22, elementwise over ``(...)`` arrays:
    ``u = r̂^γ + γ^{Δτ̂} r̂^c`` and ``d = γ^{Δτ̂} γ̂^c``. Returns ``(u, d)`` as numpy arrays."""
    rg = np.asarray(reward_gamma, dtype=np.float64)
    dt = np.asarray(dt, dtype=np.float64)
    rc = np.zeros_like(rg) if coarse_reward is None else np.asarray(coarse_reward, dtype=np.float64)
    gc = np.ones_like(rg) if coarse_discount is None else np.asarray(coarse_discount, dtype=np.float64)
    g_dt = np.power(gamma, dt)                                    # γ^{Δτ̂}
    return rg + g_dt * rc, g_dt * gc                              # Eq. 22 (segment reward, discount)


def abstract_return(rewards_gamma: Sequence[float], dt: Sequence[float], coarse_rewards: Sequence[float] | None = None,
                    coarse_discounts: Sequence[float] | None = None, gamma: float = 0.997,
                    leaf_value: float | None = None) -> float:
    """Eq. 22: return R(Â_{1:K}) of one high-level action sequence from its abstract roll-out.

    Args (each ``(K,)``, segment k = 1..K of the roll-out):
        rewards_gamma: r̂^γ_{t:τ(t)}; dt: Δτ̂; coarse_rewards: r̂^c_{τ(t)} (zeros if None);
        coarse_discounts: γ̂^c_{τ(t)} (ones if None); gamma: MCTS discount (Table 1: 0.997).
        leaf_value: NOT part of Eq. 22 (None = exact Eq. 22); if given, the last segment adds
            ``γ^{Δτ̂_K} γ̂^c_K · leaf_value``.
    Returns:
        R_1 with  R_k = r̂^γ_k + γ^{Δτ̂_k} (r̂^c_k + γ̂^c_k R_{k+1})  for k < K,
                  R_K = r̂^γ_K + γ^{Δτ̂_K} r̂^c_K.
    """
    rg = np.asarray(rewards_gamma, dtype=np.float64).reshape(-1)
    K = rg.shape[0]
    rc = np.zeros(K) if coarse_rewards is None else np.asarray(coarse_rewards, dtype=np.float64).reshape(-1)
    gc = np.ones(K) if coarse_discounts is None else np.asarray(coarse_discounts, dtype=np.float64).reshape(-1)
    g_dt = np.power(gamma, np.asarray(dt, dtype=np.float64).reshape(-1))
    R = 0.0 if leaf_value is None else float(leaf_value)
    for k in reversed(range(K)):                                   # recursion runs back from the leaf
        if k == K - 1 and leaf_value is None:
            R = rg[k] + g_dt[k] * rc[k]                            # Eq. 22, t = K
        else:
            R = rg[k] + g_dt[k] * (rc[k] + gc[k] * R)              # Eq. 22, t < K
    return float(R)


class _MinMax:
    """MuZero's running min/max of Q-values, used to normalise them into [0, 1]."""

    def __init__(self):
        self.lo, self.hi = math.inf, -math.inf

    def update(self, v: float):
        self.lo, self.hi = min(self.lo, v), max(self.hi, v)

    def normalize(self, v: float) -> float:
        return (v - self.lo) / (self.hi - self.lo) if self.hi > self.lo else v


class _Node:
    __slots__ = ("state", "prior", "reward", "discount", "depth", "visits", "value_sum", "children", "expansion")

    def __init__(self, state, prior: float, reward: float, discount: float, depth: int):
        self.state, self.prior, self.reward, self.discount, self.depth = state, prior, reward, discount, depth
        self.visits, self.value_sum = 0, 0.0
        self.children: list[_Node] = []
        self.expansion: Expansion | None = None

    def value(self) -> float:
        return self.value_sum / self.visits if self.visits else 0.0

    def q(self) -> float:                      # value of the edge into this node, seen from its parent
        return self.reward + self.discount * self.value()


def _as_expansion(exp: Any) -> Expansion:
    if isinstance(exp, Expansion):
        return exp
    return Expansion(*exp) if isinstance(exp, tuple) else Expansion(**exp)


def _attach(node: _Node, exp: Expansion, n_actions: int, gamma: float) -> float:
    """Hang ``exp``'s children under ``node``; returns the node's value (0 unless ``exp.value``)."""
    prior = _np(exp.prior, n_actions)
    u, d = edge_reward_discount(_np(exp.reward_gamma, n_actions), _np(exp.dt, n_actions),
                                _np(exp.coarse_reward, n_actions, 0.0), _np(exp.coarse_discount, n_actions, 1.0), gamma)
    node.expansion = exp
    node.children = [_Node(index_state(exp.next_states, a), float(prior[a]), float(u[a]), float(d[a]), node.depth + 1)
                     for a in range(n_actions)]
    return 0.0 if exp.value is None else float(_np(exp.value)[0])


def _expand_all(nodes: list[_Node], expand_many: Callable[[list], Sequence], n_actions: int, gamma: float) -> list[float]:
    """One ``expand_many`` call for every node in ``nodes``; returns their values."""
    exps = list(expand_many([n.state for n in nodes]))
    if len(exps) != len(nodes):
        raise ValueError(f"expand_many returned {len(exps)} expansions for {len(nodes)} states")
    return [_attach(n, _as_expansion(e), n_actions, gamma) for n, e in zip(nodes, exps)]


def _ucb(parent: _Node, child: _Node, mm: _MinMax, c_base: float, c_init: float) -> float:
    pb_c = math.log((parent.visits + c_base + 1) / c_base) + c_init             # MuZero pUCT
    pb_c *= math.sqrt(parent.visits) / (child.visits + 1)
    value_score = mm.normalize(child.q()) if child.visits > 0 else 0.0
    return pb_c * child.prior + value_score


def _select(root: _Node, mm: _MinMax, c_base: float, c_init: float) -> list[_Node]:
    """The path from ``root`` down the pUCT-best children to a leaf."""
    node, path = root, [root]
    while node.children:
        scores = [_ucb(node, ch, mm, c_base, c_init) for ch in node.children]
        node = node.children[int(np.argmax(scores))]
        path.append(node)
    return path


def _backup(path: list[_Node], value: float, mm: _MinMax) -> None:
    for n in reversed(path):                                      # Eq. 22 recursion, leaf to root
        n.value_sum += value
        n.visits += 1
        mm.update(n.q())
        value = n.reward + n.discount * value                     # Eq. 22: u + γ^{Δτ̂} γ̂^c R


def _result(root: _Node, calls: int) -> tuple[int, dict]:
    visits = np.array([ch.visits for ch in root.children], dtype=np.int64)
    q = np.array([ch.q() if ch.visits else np.nan for ch in root.children])
    order = np.lexsort((np.nan_to_num(q, nan=-np.inf), visits))      # primary: visits, secondary: Q
    best = int(order[-1])
    seq, node = [best], root.children[best]
    while node.children and any(ch.visits for ch in node.children):
        a = int(np.argmax([ch.visits for ch in node.children]))
        seq.append(a)
        node = node.children[a]
    info = {"visit_counts": visits, "q_values": q, "root_value": root.value(),
            "prior": np.array([ch.prior for ch in root.children]), "principal_sequence": seq,
            "expand_calls": calls, "root_expansion": root.expansion}
    return best, info


def mcts_search_many(root_states: Sequence[Any], expand_many: Callable[[list], Sequence[Expansion]], n_actions: int,
                     simulations: int = 100, discount: float = 0.997, dirichlet_alpha: float = 0.3,
                     exploration_fraction: float = 0.25, pb_c_base: float = 19652, pb_c_init: float = 1.25,
                     max_depth: int | None = None,
                     generator: np.random.Generator | int | None = None) -> list[tuple[int, dict]]:
    """:func:`mcts_search` from several roots at once, one tree each, in lockstep: each round of
    simulations expands every tree's new leaf in ONE ``expand_many(states) -> [Expansion, ...]``
    call, so a batched model pays its per-call overhead once per round instead of once per tree.

    Each tree's result is the one :func:`mcts_search` gives from that root alone with the same
    ``expand``: the trees share nothing, and their root noise is drawn in the roots' order from
    one ``generator``, as consecutive single searches draw it. Returns ``[(best_action, info),
    ...]`` in the roots' order (``info`` as :func:`mcts_search`'s)."""
    if simulations < 1:
        raise ValueError("mcts_search needs simulations >= 1")
    rng = generator if isinstance(generator, np.random.Generator) else np.random.default_rng(generator)
    roots = [_Node(s, 1.0, 0.0, 1.0, 0) for s in root_states]
    if not roots:
        return []
    mms = [_MinMax() for _ in roots]
    _expand_all(roots, expand_many, n_actions, discount)
    calls = [1] * len(roots)
    if exploration_fraction > 0:
        for root in roots:
            noise = rng.dirichlet([dirichlet_alpha] * n_actions)
            for ch, n in zip(root.children, noise):
                ch.prior = ch.prior * (1 - exploration_fraction) + n * exploration_fraction

    for _ in range(simulations):
        paths = [_select(root, mm, pb_c_base, pb_c_init) for root, mm in zip(roots, mms)]     # selection
        grow = [i for i, p in enumerate(paths) if max_depth is None or p[-1].depth < max_depth]
        values = [0.0] * len(roots)                                   # Eq. 22 ends without a value
        if grow:                                                      # expansion, one call for all trees
            for i, v in zip(grow, _expand_all([paths[i][-1] for i in grow], expand_many, n_actions, discount)):
                values[i] = v
                calls[i] += 1
        for path, value, mm in zip(paths, values, mms):              # backup
            _backup(path, value, mm)
    return [_result(root, n) for root, n in zip(roots, calls)]


def mcts_search(root_state: Any, expand: Callable[[Any], Expansion], n_actions: int, simulations: int = 100,
                discount: float = 0.997, dirichlet_alpha: float = 0.3, exploration_fraction: float = 0.25,
                pb_c_base: float = 19652, pb_c_init: float = 1.25, max_depth: int | None = None,
                generator: np.random.Generator | int | None = None) -> tuple[int, dict]:
    """MuZero-style MCTS maximising Eq. 22 over sequences of high-level actions.

    Args:
        root_state: abstract state of the root (e.g. ``(c_t (1, C), z_t (1, n_cat, n_cls))``).
        expand: ``state -> Expansion`` (or a tuple/dict with its fields) for all n_actions
            at once; called once for the root and at most once per simulation.
        n_actions: number of high-level actions (Table 1: 3 or 5).
        simulations: number of simulations (Table 1 / D.5: 100).
        discount: γ in γ^{Δτ̂} (Table 1, MCTS discount: 0.997).
        dirichlet_alpha: α of the root noise P ← (1−f) P + f·Dir(α).
        exploration_fraction: f of the root noise; f = 0 disables it.
        pb_c_base: MuZero's pUCT base constant.
        pb_c_init: MuZero's pUCT initial constant.
        max_depth: K, the longest high-level sequence; nodes at depth K are not expanded
            (they end Eq. 22 with R_K = r̂^γ + γ^{Δτ̂} r̂^c). None = unbounded.
        generator: numpy Generator or seed, for the Dirichlet noise.
    Returns:
        ``best_action`` (most visited root action; ties → higher Q) and ``info``:
        ``visit_counts (n_actions,)`` int, ``q_values (n_actions,)`` (mean backed-up Eq. 22
        return per root action, nan if unvisited), ``root_value`` (mean return of all
        simulations), ``prior (n_actions,)`` (root prior after noise),
        ``principal_sequence`` (list of actions following the most visited children),
        ``expand_calls`` and ``root_expansion`` (the root's ``Expansion``, e.g. for subgoals).
    Several roots at once: :func:`mcts_search_many`, of which this is the one-root case.
    """
    return mcts_search_many([root_state], lambda states: [expand(s) for s in states], n_actions, simulations,
                            discount, dirichlet_alpha, exploration_fraction, pb_c_base, pb_c_init, max_depth,
                            generator)[0]
