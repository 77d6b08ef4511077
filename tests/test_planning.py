"""Tests of the THICK PlaNet planners: CEM (Eq. 23), Eq. 24 similarity, Eq. 22 and MCTS."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from thick_agents.planning import (Expansion, abstract_return, cem_plan, index_state, logit_cosine_similarity,
                                   mcts_search, mcts_search_many, shift_plan, subgoal_return)


# ------------------------------------------------------------------------------ CEM

def _quadratic(target):
    """returns = -||a - a*||² summed over the horizon; ``a (N, H, A)`` or ``(B, N, H, A)``."""
    def evaluate(a):
        t = target if a.dim() == 3 else target[:, None]
        return -((a - t) ** 2).sum((-2, -1))
    return evaluate


def test_cem_finds_quadratic_optimum():
    g = torch.Generator().manual_seed(0)
    target = torch.rand(12, 2, generator=g) * 1.6 - 0.8                   # a* inside [-1, 1]
    plan, info = cem_plan(_quadratic(target), action_dim=2, generator=torch.Generator().manual_seed(1))
    assert plan.shape == (12, 2)
    assert (plan - target).abs().max() < 0.05
    assert info["best_return"] > -0.05
    assert info["returns_per_iter"].shape == (10,)
    assert info["returns_per_iter"][-1] > info["returns_per_iter"][0]


def test_cem_clips_to_bounds():
    target = torch.full((5, 1), 2.0)                                      # optimum outside [low, high]
    seen = []

    def evaluate(a):
        seen.append(a)
        return _quadratic(target)(a)

    plan, _ = cem_plan(evaluate, 1, horizon=5, candidates=200, top_k=20, iterations=5, low=-0.5, high=0.5,
                       generator=torch.Generator().manual_seed(0))
    allc = torch.cat(seen)
    assert allc.min() >= -0.5 and allc.max() <= 0.5
    assert torch.allclose(plan, torch.full((5, 1), 0.5), atol=0.02)       # mean of clipped elites


def test_cem_discrete_finds_best_sequence():
    D, H = 4, 6
    best = torch.tensor([2, 0, 3, 1, 1, 2])
    onehot = torch.nn.functional.one_hot(best, D).float()
    bonus = torch.tensor([0.0, 0.1, 0.2, 0.3])                           # distractor: favours action 3

    def evaluate(a):                                                       # a (N, H, D) one-hot
        assert a.shape[1:] == (H, D) and torch.all(a.sum(-1) == 1)
        return (a * onehot).sum((1, 2)) + (a * bonus).sum((1, 2)) * 0.5

    plan, info = cem_plan(evaluate, D, horizon=H, candidates=300, top_k=30, iterations=6, discrete=D,
                          generator=torch.Generator().manual_seed(0))
    assert plan.shape == (H, D)
    assert torch.equal(plan.argmax(-1), best)
    assert torch.allclose(info["mean"].sum(-1), torch.ones(H))
    assert info["mean"].min() >= 0.01 / D - 1e-6                          # floor keeps every action alive
    plan_b, _ = cem_plan(evaluate, D, horizon=H, candidates=300, top_k=30, iterations=6, discrete=D,
                         select="best", generator=torch.Generator().manual_seed(0))
    assert torch.equal(plan_b.argmax(-1), best)


def test_cem_one_batched_call_per_iteration():
    calls = []

    def evaluate(a):
        calls.append(tuple(a.shape))
        return -a.pow(2).sum((1, 2))

    cem_plan(evaluate, 3, horizon=7, candidates=50, top_k=5, iterations=4)
    assert calls == [(50, 7, 3)] * 4
    calls.clear()
    cem_plan(evaluate, 5, horizon=7, candidates=40, top_k=4, iterations=3, discrete=5)
    assert calls == [(40, 7, 5)] * 3


def test_cem_warm_start_and_shift():
    plan = torch.arange(6.0).reshape(3, 2)
    shifted = shift_plan(plan, fill=0.0)
    assert torch.equal(shifted, torch.tensor([[2.0, 3.0], [4.0, 5.0], [0.0, 0.0]]))
    target = torch.full((3, 2), 0.7)
    out, _ = cem_plan(_quadratic(target), 2, horizon=3, candidates=20, top_k=5, iterations=1,
                      init_mean=target, init_std=1e-4, generator=torch.Generator().manual_seed(0))
    assert torch.allclose(out, target, atol=1e-3)                         # one iteration stays at the warm start


def test_cem_batch_of_problems_and_seed():
    g = torch.Generator().manual_seed(3)
    targets = torch.rand(3, 4, 2, generator=g) - 0.5                      # (B, H, A)
    plans, info = cem_plan(_quadratic(targets), 2, horizon=4, candidates=400, top_k=40, iterations=8, batch=3,
                           generator=torch.Generator().manual_seed(0))
    assert plans.shape == (3, 4, 2) and info["best_return"].shape == (3,)
    assert (plans - targets).abs().max() < 0.05
    again, _ = cem_plan(_quadratic(targets), 2, horizon=4, candidates=400, top_k=40, iterations=8, batch=3,
                        generator=torch.Generator().manual_seed(0))
    assert torch.equal(plans, again)


def test_cem_rejects_bad_arguments():
    with pytest.raises(ValueError):
        cem_plan(lambda a: a.sum((1, 2)), 2, candidates=10, top_k=20)
    with pytest.raises(ValueError):
        cem_plan(lambda a: a.sum((1, 2)), 2, discrete=3)


# ------------------------------------------------------------------------------ Eqs. 23-24

def test_similarity_identical_and_same_distribution_is_one():
    g = torch.Generator().manual_seed(0)
    logits = torch.randn(5, 4, 6, generator=g) * 3
    assert torch.allclose(logit_cosine_similarity(logits, logits), torch.ones(5), atol=1e-6)
    shifted = logits + torch.randn(5, 4, 1, generator=g) * 10             # same distributions, other offsets
    assert torch.allclose(logit_cosine_similarity(shifted, logits), torch.ones(5), atol=1e-5)


def test_similarity_hand_worked():
    # one categorical, two classes: p = (0.5, 0.5) vs goal p = (0.8, 0.2)
    # l = (-ln 2, -ln 2), l^goal = (ln .8, ln .2); cos = (ln 1.25 + ln 5) / (√2 · √(ln².8 + ln².2))
    l = torch.tensor([[0.0, 0.0]])
    g = torch.log(torch.tensor([[0.8, 0.2]])) + 1.7                       # raw logits, arbitrary offset
    expected = math.log(6.25) / (math.sqrt(2) * math.sqrt(math.log(0.8) ** 2 + math.log(0.2) ** 2))
    assert expected == pytest.approx(0.797516, abs=1e-6)
    assert logit_cosine_similarity(l, g).item() == pytest.approx(expected, abs=1e-6)


def test_similarity_range_and_broadcast():
    g = torch.Generator().manual_seed(1)
    a = torch.randn(256, 8, 5, generator=g) * 4
    b = torch.randn(256, 8, 5, generator=g) * 4
    s = logit_cosine_similarity(a, b)
    assert s.shape == (256,) and s.min() >= 0 and s.max() <= 1
    raw = torch.nn.functional.cosine_similarity(a.flatten(1), b.flatten(1), dim=-1)
    assert raw.min() < 0                                                   # raw logits would leave [0, 1]
    goal = b[0]                                                            # one goal (n_cat, n_cls) for all
    assert torch.allclose(logit_cosine_similarity(a, goal), logit_cosine_similarity(a, b[:1].expand_as(b)))


def test_release_similarity_hand_worked_and_uncertainty_scores_low():
    """The release's Eq. 24: per categorical cos(softmax l, softmax l^goal), mean over categoricals."""
    from thick_agents.planning.objectives import goal_similarity, prob_cosine_similarity

    # categorical 1: p = (0.5, 0.5) vs goal (0.8, 0.2): cos = (0.4 + 0.1) / (√0.5 · √0.68)
    # categorical 2: identical (0.9, 0.1): cos = 1
    l = torch.log(torch.tensor([[[0.5, 0.5], [0.9, 0.1]]])) + 3.0
    g = torch.log(torch.tensor([[[0.8, 0.2], [0.9, 0.1]]]))
    c1 = 0.5 / (math.sqrt(0.5) * math.sqrt(0.68))
    assert prob_cosine_similarity(l, g).item() == pytest.approx((c1 + 1.0) / 2, abs=1e-6)
    # a flat imagined state against a confident goal: 1/sqrt(n) per categorical, below a near match
    n = 8
    goal = torch.full((1, 4, n), -20.0)
    goal[..., 0] = 0.0
    flat = torch.zeros(1, 4, n)
    near = goal.clone()
    near[..., 1] = -2.0
    assert prob_cosine_similarity(flat, goal).item() == pytest.approx(1 / math.sqrt(n), abs=1e-4)
    assert prob_cosine_similarity(near, goal) > prob_cosine_similarity(flat, goal)
    assert goal_similarity("log_probs") is logit_cosine_similarity
    with pytest.raises(ValueError, match="subgoal_similarity"):
        goal_similarity("l2")


def test_subgoal_return_eq23():
    r = torch.tensor([[1.0, 0.0, 2.0], [0.0, 0.0, 0.0]])
    s = torch.tensor([[0.5, 1.0, 0.0], [1.0, 1.0, 1.0]])
    out = subgoal_return(r, s)                                             # κ = 0.025, sim at every step
    assert torch.allclose(out, torch.tensor([3.0 + 0.025 * 1.5, 0.025 * 3.0]))
    assert torch.allclose(subgoal_return(r, s, kappa=1.0), torch.tensor([4.5, 3.0]))
    with pytest.raises(ValueError):
        subgoal_return(r, s[:, :2])


# ------------------------------------------------------------------------------ Eq. 22

def test_abstract_return_hand_computed():
    # γ = 0.9;  R3 = 2 + .9³·0 = 2;  R2 = 0 + .9·(1 + .9·2) = 2.52;  R1 = 1 + .9²·(.5 + 1·2.52) = 3.4462
    R = abstract_return([1.0, 0.0, 2.0], [2, 1, 3], [0.5, 1.0, 0.0], [1.0, 0.9, 1.0], gamma=0.9)
    assert R == pytest.approx(3.4462, abs=1e-9)
    assert abstract_return([0.5], [2], [1.0], gamma=0.997) == pytest.approx(0.5 + 0.997 ** 2)   # t = K case
    assert abstract_return([1.0, 4.0], [1, 1], gamma=0.5) == pytest.approx(1 + 0.5 * 4)         # r̂^c = 0, γ̂^c = 1
    assert abstract_return([1.0, 4.0], [1, 1], [0, 0], [0.0, 1.0], gamma=0.5) == pytest.approx(1.0)  # terminated
    # leaf value is an opt-in extension: R2 = 2 + .9³(0 + 1·10)
    assert abstract_return([2.0], [3], [0.0], [1.0], gamma=0.9, leaf_value=10.0) == pytest.approx(2 + 7.29)


# ------------------------------------------------------------------------------ MCTS

def _tree_expand(table, n_actions, calls=None):
    """Known tree: ``table[path] = (reward_gamma, dt, coarse_reward, coarse_discount)`` per action."""
    def expand(path):
        if calls is not None:
            calls.append(path)
        rg, dt, rc, gc = table.get(path, ([0.0] * n_actions, [1.0] * n_actions, None, None))
        return Expansion(next_states=[path + (a,) for a in range(n_actions)], prior=np.full(n_actions, 1 / n_actions),
                         reward_gamma=rg, dt=dt, coarse_reward=rc, coarse_discount=gc)
    return expand


TRAP = {(): ([1.0, 0.0, 0.2], [1, 1, 1], None, None),        # greedy on depth 1 picks action 0 ...
        (0,): ([-2.0, -2.0, -2.0], [1, 1, 1], None, None),     # ... which is a trap one level deeper
        (1,): ([0.0, 0.0, 0.0], [1, 1, 1], [0.5, 1.0, 0.5], None),   # best: 1 → 1, via a coarse reward r̂^c
        (2,): ([0.1, 0.1, 0.1], [1, 1, 1], None, None)}


def _eq22_of(table, seq, gamma=0.997):
    """Eq. 22 of a path in ``TRAP``-style tables, read off the table by hand."""
    rg, dt, rc, gc = [], [], [], []
    for k, a in enumerate(seq):
        r, d, c, g = table.get(tuple(seq[:k]), ([0.0] * 3, [1.0] * 3, None, None))
        rg.append(r[a])
        dt.append(d[a])
        rc.append(0.0 if c is None else c[a])
        gc.append(1.0 if g is None else g[a])
    return abstract_return(rg, dt, rc, gc, gamma=gamma)


def test_mcts_two_level_lookahead():
    # hand values (γ = .997, Δτ̂ = 1): R(0,·) = 1 + γ(0 + 1·(−2)) = −0.994,
    # R(1,1) = 0 + γ(0 + 1·R_2) with R_2 = 0 + γ·1 (t = K), i.e. γ² = 0.994009,
    # R(2,·) = 0.2 + γ(0 + 0.1) = 0.2997
    assert _eq22_of(TRAP, [0, 0]) == pytest.approx(1 - 2 * 0.997)
    assert _eq22_of(TRAP, [1, 1]) == pytest.approx(0.997 * 0.997)
    assert _eq22_of(TRAP, [2, 0]) == pytest.approx(0.2 + 0.997 * 0.1)
    returns = {(a, b): _eq22_of(TRAP, [a, b]) for a in range(3) for b in range(3)}
    assert max(returns, key=returns.get) == (1, 1)
    for seed in range(5):
        calls = []
        best, info = mcts_search((), _tree_expand(TRAP, 3, calls), 3, simulations=100, max_depth=2, generator=seed)
        v = info["visit_counts"]
        assert best == 1, (seed, v)
        assert v.sum() == 100 and v[1] > v[0] + v[2]
        assert info["principal_sequence"] == [1, 1]
        assert info["q_values"][0] < 0 < info["q_values"][1] <= returns[(1, 1)] + 1e-9
        assert len(calls) == info["expand_calls"] <= 101
        assert all(len(p) < 2 for p in calls)                             # depth-K nodes are never expanded


def test_mcts_depth_one_q_is_eq22_segment_return():
    # u = r̂^γ + γ^{Δτ̂} r̂^c: a0 = .5 + .997²·1 = 1.494009, a1 = 1, a2 = 0 + .997·2 = 1.994
    table = {(): ([0.5, 1.0, 0.0], [2, 3, 1], [1.0, 0.0, 2.0], None)}
    best, info = mcts_search((), _tree_expand(table, 3), 3, simulations=30, max_depth=1, exploration_fraction=0.0)
    assert best == 2
    np.testing.assert_allclose(info["q_values"], [1.494009, 1.0, 1.994], atol=1e-9)
    assert info["visit_counts"].argmax() == 2
    assert info["expand_calls"] == 1


def test_mcts_coarse_discount_cuts_off_terminated_branch():
    # branch 0 terminates (γ̂^c = 0) before a huge reward; branch 1 is modest but alive
    table = {(): ([0.0, 0.5], [1, 1], [0.0, 0.0], [0.0, 1.0]),
             (0,): ([2.0, 2.0], [1, 1], None, None),
             (1,): ([0.3, 0.1], [1, 1], None, None)}
    assert _eq22_of(table, [0, 0]) == 0.0 and _eq22_of(table, [1, 0]) == pytest.approx(0.5 + 0.997 * 0.3)
    for seed in range(3):
        best, info = mcts_search((), _tree_expand(table, 2), 2, simulations=100, max_depth=2, generator=seed)
        assert best == 1
        assert info["q_values"][0] == pytest.approx(0.0)                   # γ̂^c = 0 cuts the 2.0 off


def test_mcts_noise_seed_and_tensor_states():
    table = {(): ([0.2, 0.1, 0.0], [1, 1, 1], None, None)}
    a1, i1 = mcts_search((), _tree_expand(table, 3), 3, simulations=20, max_depth=3, generator=5)
    a2, i2 = mcts_search((), _tree_expand(table, 3), 3, simulations=20, max_depth=3, generator=5)
    assert a1 == a2 and np.array_equal(i1["visit_counts"], i2["visit_counts"])
    assert i1["prior"].sum() == pytest.approx(1.0) and not np.allclose(i1["prior"], 1 / 3)

    # torch states batched over all actions: a tuple (c (A, C), z (A, n_cat, n_cls)) from one call
    seen = []

    def expand(state):
        c, z = state
        seen.append(c.shape)
        A = 3
        out = {"c": (c + torch.arange(A)[:, None].float())[None], "z": z.expand(A, *z.shape)[None],
               "prior": torch.full((1, A), 1 / A), "reward_gamma": torch.tensor([[0.0, 1.0, 0.0]]) * (c.sum() == 0),
               "delta": torch.ones(1, A), "reward": torch.zeros(1, A), "discount": torch.ones(1, A)}
        return Expansion.from_abstract_step(out)

    best, info = mcts_search((torch.zeros(2), torch.zeros(2, 4)), expand, 3, simulations=25, max_depth=2)
    assert best == 1 and all(s == (2,) for s in seen)
    assert index_state((torch.arange(3), {"x": torch.arange(3) * 2}), 2)[1]["x"].item() == 4


def test_mcts_drives_the_thick_world_model():
    """Smoke test of the adapter: MCTS over a (tiny, untrained) THICK world model's Alg. 1."""
    import thick_agents.world_model as wm_mod   # the toolkit's own module: an import error fails, not skips
    from thick_agents.config import load_preset
    torch.manual_seed(0)
    cfg = load_preset("cpu-small", context_dim=4, deter_dim=32, stoch_categoricals=4, stoch_classes=4, hidden_dim=32,
                      cnn_depth=4, head_layers=1, head_units=32, hl_ap_layers=1, hl_ap_units=32, hl_f_layers=1,
                      hl_f_units=32)
    wm = wm_mod.ThickWorldModel(cfg, action_dim=3, discrete=True)
    n_a = wm.high_level.n_actions
    calls = []

    def expand(state):
        c, z = state
        calls.append(c.shape)
        return Expansion.from_abstract_step(wm_mod.abstract_step_all(wm, c[None], z[None]))

    c0 = torch.zeros(cfg.context_dim)
    z0 = torch.nn.functional.one_hot(torch.zeros(cfg.stoch_categoricals, dtype=torch.long), cfg.stoch_classes).float()
    best, info = mcts_search((c0, z0), expand, n_a, simulations=20, max_depth=3, generator=0)
    assert 0 <= best < n_a and info["visit_counts"].sum() == 20
    assert len(calls) == info["expand_calls"] and all(s == (cfg.context_dim,) for s in calls)
    subgoals = info["root_expansion"].aux["z_before"][0]                   # ẑ_{τ-1} per action (A, n_cat, n_cls)
    assert subgoals.shape == (n_a, cfg.stoch_categoricals, cfg.stoch_classes)


def _keyed_expand(tables, n_actions, batches=None):
    """``_tree_expand`` over several tables at once: a state is ``(table index, path)``."""
    singles = [_tree_expand(t, n_actions) for t in tables]

    def expand_many(states):
        if batches is not None:
            batches.append(len(states))
        out = []
        for k, path in states:
            e = singles[k](path)
            out.append(Expansion(next_states=[(k, p) for p in e.next_states], prior=e.prior, reward_gamma=e.reward_gamma,
                                 dt=e.dt, coarse_reward=e.coarse_reward, coarse_discount=e.coarse_discount))
        return out
    return expand_many


def test_mcts_search_many_is_each_single_search_in_one_call_per_round():
    """K trees in lockstep give what K consecutive single searches from one generator give (root
    noise included), with one expand call per round of simulations instead of one per tree."""
    mirrored = {path: (rg[::-1], dt, None if rc is None else rc[::-1], gc) for path, (rg, dt, rc, gc) in TRAP.items()}
    mirrored = {tuple(2 - a for a in path): v for path, v in mirrored.items()}       # the TRAP with actions 0 ↔ 2
    tables = [TRAP, mirrored, {}]
    rng = np.random.default_rng(3)
    singles = [mcts_search((k, ()), lambda s: _keyed_expand(tables, 3)([s])[0], 3, simulations=40, max_depth=2,
                           generator=rng) for k in range(3)]
    batches = []
    many = mcts_search_many([(k, ()) for k in range(3)], _keyed_expand(tables, 3, batches), 3, simulations=40,
                            max_depth=2, generator=np.random.default_rng(3))
    for (b1, i1), (b2, i2) in zip(singles, many, strict=True):
        assert b1 == b2 and (i1["visit_counts"] == i2["visit_counts"]).all()
        np.testing.assert_allclose(i1["q_values"], i2["q_values"])
        np.testing.assert_allclose(i1["prior"], i2["prior"])
        assert i1["principal_sequence"] == i2["principal_sequence"] and i1["expand_calls"] == i2["expand_calls"]
    assert [b for b, _ in many][:2] == [1, 1]                                  # both traps avoided: 1 → 1
    assert many[0][1]["principal_sequence"] == [1, 1] == many[1][1]["principal_sequence"]
    assert len(batches) <= 41 and batches[0] == 3 and max(batches) == 3       # one call per round, all trees in it
    assert sum(batches) == sum(i["expand_calls"] for _, i in many)
    assert mcts_search_many([], _keyed_expand(tables, 3), 3) == []


def test_subgoal_planner_plans_several_envs_in_one_batched_search():
    """``SubgoalMPC.plan_subgoals`` from K states = ``plan_subgoal`` from each (same Â*, subgoal
    logits and visit counts), with one Alg. 1 call per round for all K."""
    import thick_agents.world_model as wm_mod
    from thick_agents.config import load_preset
    from thick_agents.planning.mpc import SubgoalMPC
    torch.manual_seed(0)
    cfg = load_preset("cpu-small", context_dim=4, deter_dim=32, stoch_categoricals=4, stoch_classes=4, hidden_dim=32,
                      cnn_depth=4, head_layers=1, head_units=32, hl_ap_layers=1, hl_ap_units=32, hl_f_layers=1,
                      hl_f_units=32, mcts_simulations=15)
    wm = wm_mod.ThickWorldModel(cfg, action_dim=3, discrete=True).eval()
    planner = SubgoalMPC.from_config(wm, cfg.planner, rng=np.random.default_rng(0), gate_noise=False)
    K = 4
    c = torch.randn(K, cfg.context_dim).tanh()
    z = torch.nn.functional.one_hot(torch.randint(cfg.stoch_classes, (K, cfg.stoch_categoricals)),
                                    cfg.stoch_classes).float()
    calls = []
    real = wm_mod.abstract_step_all

    def counted(*args, **kwargs):
        calls.append(args[1].shape[0])
        return real(*args, **kwargs)

    import thick_agents.planning.mpc as mpc_mod
    mpc_mod.abstract_step_all = counted
    try:
        batch = planner.plan_subgoals(c, z, noise=False)
        assert calls and set(calls) == {K} and len(calls) <= cfg.mcts_simulations + 1
        single = [planner.plan_subgoal(c[i], z[i], noise=False) for i in range(K)]
    finally:
        mpc_mod.abstract_step_all = real
    assert len(batch) == K
    for (a1, l1, i1), (a2, l2, i2) in zip(batch, single, strict=True):
        assert a1 == a2 and (i1["visit_counts"] == i2["visit_counts"]).all()
        assert l1.shape == (cfg.stoch_categoricals, cfg.stoch_classes)
        torch.testing.assert_close(l1, l2, atol=1e-5, rtol=1e-5)
        torch.testing.assert_close(i1["subgoal_dt"], i2["subgoal_dt"], atol=1e-5, rtol=1e-5)
