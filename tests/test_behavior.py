"""Tests of behaviour learning: λ-returns (Eq. 33), V^long and mixing (Eqs. 19-20), the
actor-critic update in imagination (Eq. 21), slow critics and the THICK long-horizon critic."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from thick_agents.behavior import ActorCritic, BehaviorConfig, lambda_return, long_horizon_value, mix_values
from thick_agents.behavior.actor_critic import TruncNormalDist
from thick_agents.config import load_preset
from thick_agents.world_model import ThickWorldModel

TINY = dict(context_dim=4, deter_dim=32, stoch_categoricals=4, stoch_classes=4, hidden_dim=32, cnn_depth=4,
            head_layers=1, head_units=32, hl_ap_layers=1, hl_ap_units=32, hl_f_layers=1, hl_f_units=32)
TINY_AC = dict(imag_horizon=3, actor_layers=1, actor_units=16, critic_layers=1, critic_units=16,
               lh_critic_layers=1, lh_critic_units=16, actor_lr=1e-3, critic_lr=1e-3, lh_critic_lr=1e-3)


# --------------------------------------------------------------------------- pure returns
def test_lambda_return_hand_computed():
    r = torch.tensor([[1.0, 2.0, 3.0]])
    v = torch.tensor([[0.5, 1.0, 2.0, 4.0]])           # v(s_0) .. v(s_3), v(s_3) bootstraps
    d = torch.tensor([[0.9, 0.8, 0.5]])
    # V_2 = 3 + 0.5*4 = 5; V_1 = 2 + 0.8*(0.5*2 + 0.5*5) = 4.8; V_0 = 1 + 0.9*(0.5*1 + 0.5*4.8) = 3.61
    out = lambda_return(r, v, d, lam=0.5)
    assert out.shape == (1, 3)
    torch.testing.assert_close(out, torch.tensor([[3.61, 4.8, 5.0]]))
    # terminal at s_1 (γ̂_1 = 0) cuts the bootstrap: V_1 = 2, V_0 = 1 + 0.9*(0.5*1 + 0.5*2) = 2.35
    d0 = torch.tensor([[0.9, 0.0, 0.5]])
    torch.testing.assert_close(lambda_return(r, v, d0, 0.5), torch.tensor([[2.35, 2.0, 5.0]]))
    # λ = 1: discounted return with bootstrap; λ = 0: one-step TD targets
    torch.testing.assert_close(lambda_return(r, v, d, 1.0),
                               torch.tensor([[1 + 0.9 * (2 + 0.8 * 5), 2 + 0.8 * 5, 5.0]]))
    torch.testing.assert_close(lambda_return(r, v, d, 0.0), torch.tensor([[1 + 0.9 * 1.0, 2 + 0.8 * 2.0, 5.0]]))
    # batch rows are independent
    out2 = lambda_return(torch.cat([r, r]), torch.cat([v, v]), torch.cat([d, d0]), 0.5)
    torch.testing.assert_close(out2, torch.tensor([[3.61, 4.8, 5.0], [2.35, 2.0, 5.0]]))
    with pytest.raises(ValueError, match="H\\+1"):
        lambda_return(r, v[:, :3], d, 0.5)


def test_long_horizon_value_and_mixing_hand_computed():
    # V^long = 0.5 + 0.9^3 * (1 + 0.9 * 2) = 0.5 + 0.729 * 2.8 = 2.5412; a terminal coarse
    # outcome (γ̂^c = 0) keeps only r̂^γ + γ^Δτ r̂^c; fractional Δτ̂ works too
    out = long_horizon_value(torch.tensor([0.5, 0.2, 0.0]), torch.tensor([3.0, 2.0, 1.5]),
                             torch.tensor([1.0, 1.0, 2.0]), torch.tensor([0.9, 0.0, 0.5]),
                             torch.tensor([2.0, 10.0, 4.0]), gamma=0.9)
    torch.testing.assert_close(out, torch.tensor([2.5412, 0.2 + 0.81, 0.9 ** 1.5 * 4.0]))
    v = mix_values(torch.tensor([3.61, 1.0]), torch.tensor([2.5412, 11.0]), psi=0.9)  # Eq. 20
    torch.testing.assert_close(v, torch.tensor([0.9 * 3.61 + 0.1 * 2.5412, 0.9 + 1.1]))
    torch.testing.assert_close(mix_values(torch.tensor(1.0), torch.tensor(5.0), 1.0), torch.tensor(1.0))


def test_trunc_normal_moments():
    torch.manual_seed(0)
    mu, sd = 0.7, 0.3
    xs = torch.linspace(-1, 1, 20001)
    dist = TruncNormalDist(torch.tensor([mu]), torch.tensor([sd]))
    logp = dist.log_prob(xs[:, None])
    dx = xs[1] - xs[0]
    assert abs(float((logp.exp() * dx).sum()) - 1) < 2e-3
    assert abs(float(-(logp.exp() * logp * dx).sum()) - float(dist.entropy())) < 2e-3
    s = TruncNormalDist(torch.full((20000, 1), mu), torch.full((20000, 1), sd)).sample()
    assert s.min() >= -1 and s.max() <= 1
    assert abs(float(s.mean()) - float((xs * logp.exp() * dx).sum())) < 0.01


def test_config():
    cfg = load_preset("minihack").behavior
    assert isinstance(cfg, BehaviorConfig)
    assert (cfg.imag_horizon, cfg.value_balance, cfg.lambda_, cfg.discount) == (15, 0.9, 0.95, 0.99)
    assert (cfg.lh_critic_layers, cfg.lh_critic_units, cfg.lh_critic_lr) == (4, 400, 2e-4)
    assert (cfg.slow_target_update, cfg.actor_grad) == (100, "auto")
    assert load_preset("minihack", imag_horizon=5).behavior.imag_horizon == 5
    wm = ThickWorldModel(load_preset("cpu-small", seq_len=20), action_dim=3)
    ac = ActorCritic.for_world_model(wm, imag_horizon=4)
    # the behaviour section with the overrides; Δτ̂ clamped to the replay window; shared optimiser settings
    assert (ac.cfg.imag_horizon, ac.max_delta, ac.optim) == (4, 20.0, wm.cfg.optim)
    assert BehaviorConfig.from_dict({"actor_ent": 1e-3}).actor_ent == 1e-3
    with pytest.raises(TypeError, match="actor_ent"):
        BehaviorConfig.from_dict({"actor_entropy": 1e-3})


# ----------------------------------------------------------------- actor-critic on a tiny WM
def _setup(discrete=True, thick=True, predict_discount=True, seed=0, **ac_kw):
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    cfg = load_preset("cpu-small", use_context=thick, predict_discount=predict_discount, **TINY)
    A, B, T = 3, 2, 4
    wm = ThickWorldModel(cfg, action_dim=A, discrete=discrete)
    act = (np.eye(A, dtype=np.float32)[rng.integers(0, A, (B, T))] if discrete
           else rng.uniform(-1, 1, (B, T, A)).astype(np.float32))
    first = np.zeros((B, T), bool)
    first[:, 0] = True
    batch = dict(image=rng.integers(0, 256, (B, T, 32, 32, 3), dtype=np.uint8), action=act,
                 reward=rng.normal(size=(B, T)).astype(np.float32), is_first=first,
                 is_terminal=np.zeros((B, T), bool))
    with torch.no_grad():
        posts, _ = wm.observe(batch)
    ac = ActorCritic.for_world_model(wm, thick=thick, **{**TINY_AC, **ac_kw})
    return wm, ac, posts


def _snap(module):
    return {n: p.detach().clone() for n, p in module.named_parameters()}


def _changed(module, before):
    return any(not torch.equal(p, before[n]) for n, p in module.named_parameters())


@pytest.mark.parametrize("discrete", [True, False])
@pytest.mark.parametrize("thick", [True, False])
def test_train_step_updates_behaviour_only(discrete, thick):
    wm, ac, posts = _setup(discrete, thick)
    assert ac.actor_grad == ("reinforce" if discrete else "dynamics")
    wm_before, actor_before, critic_before = _snap(wm), _snap(ac.actor), _snap(ac.critic)
    for _ in range(2):
        mets = ac.train_step(wm, posts)
    assert all(math.isfinite(v) for v in mets.values()), mets
    for k in ("ac/actor_loss", "ac/critic_loss", "ac/actor_ent", "ac/v_lambda", "ac/target"):
        assert k in mets
    assert _changed(ac.actor, actor_before) and _changed(ac.critic, critic_before)
    assert not _changed(wm, wm_before), "world model parameters must not change"
    assert all(p.grad is None for p in wm.parameters()), "world model must get no gradient"
    if thick:
        assert ac.long_critic is not None and "ac/long_critic_loss" in mets and "ac/v_long" in mets
        assert mets["ac/target"] != mets["ac/v_lambda"]           # V^long is mixed in (Eq. 20)
    else:
        assert ac.long_critic is None and ac.slow_long_critic is None
        assert not any("long" in n for n, _ in ac.named_parameters())
        assert "ac/long_critic_loss" not in mets


@pytest.mark.parametrize("discrete", [True, False])
def test_actor_runs_once_per_imagined_state_and_its_loss_matches_a_second_pass(discrete):
    """The actor loss reuses imagine's actor outputs (``actor_out``): the actor sees each of the
    N·H imagined states once per update, not N·(2H - 1) times, and the loss and gradients equal
    those of a fresh actor pass over the same states (the code before the reuse)."""
    wm, ac, posts = _setup(discrete, thick=False)
    rows = []
    handle = ac.actor.net.register_forward_hook(lambda m, i, o: rows.append(i[0].shape[:-1].numel()))
    N, H = posts["h"].shape[:2].numel(), ac.cfg.imag_horizon
    ac.train_step(wm, posts)
    handle.remove()
    assert sum(rows) == N * H, rows
    torch.manual_seed(3)
    traj = ac.imagine(wm, posts)
    assert traj["actor_out"].shape[:2] == (N, H - 1) and traj["actor_out"].requires_grad
    fresh = ac.actor.net(traj["feat"][:, :-2].detach())
    torch.testing.assert_close(traj["actor_out"], fresh, rtol=1e-6, atol=1e-6)
    a = traj["action"][:, :-1].detach()
    losses = [-(ac.actor.dist_from(out).log_prob(a) + ac.actor.dist_from(out).entropy()).mean()
              for out in (traj["actor_out"], fresh)]
    grads = [torch.autograd.grad(loss, list(ac.actor.parameters()), retain_graph=True) for loss in losses]
    torch.testing.assert_close(losses[0], losses[1])
    for g0, g1 in zip(*grads):
        torch.testing.assert_close(g0, g1, rtol=1e-5, atol=1e-6)


def test_thick_mode_trains_long_critic():
    wm, ac, posts = _setup(thick=True)
    before = _snap(ac.long_critic)
    slow_before = _snap(ac.slow_long_critic)
    ac.train_step(wm, posts)
    assert _changed(ac.long_critic, before)
    assert not _changed(ac.slow_long_critic, slow_before)          # slow copy waits for N updates


@pytest.mark.parametrize("discrete", [False, True])
def test_dynamics_backprop_reaches_actor(discrete):
    wm, ac, posts = _setup(discrete=discrete, thick=True, actor_ent=0.0, actor_grad="dynamics")
    traj = ac.imagine(wm, posts, grad=True)
    assert traj["feat"].requires_grad and traj["action"].requires_grad
    v = ac.slow_critic(traj["feat"]).squeeze(-1)
    ret = lambda_return(traj["reward"][:, :-1], v, traj["discount"][:, :-1], 0.95)
    g = torch.autograd.grad(ret[:, 1:].mean(), list(ac.actor.parameters()), allow_unused=True, retain_graph=True)
    assert any(x is not None and x.abs().sum() > 0 for x in g)
    assert all(p.grad is None for p in wm.parameters())
    # every imagined action a_0..a_{H-1} carries a gradient to the actor's weights, not only the last
    # (a random projection: the entries of a straight-through one-hot sum to 1 whatever the weights)
    proj = torch.randn(traj["action"].shape[-1])
    for t in range(traj["action"].shape[1]):
        gt = torch.autograd.grad((traj["action"][:, t] @ proj).sum(), list(ac.actor.parameters()),
                                 retain_graph=True, allow_unused=True)
        assert any(x is not None and x.abs().sum() > 0 for x in gt), f"a_{t} has no gradient to the actor"


def _reference_dynamics_grad(wm, ac, posts, seed):
    """The dynamics objective's gradient by a pass written here: every imagined action sampled with
    its gradient from the actor on the detached features (DreamerV2's imagine), the same random
    draws as ``imagine`` (same seed, same order of sampling), V^λ on the slow critic (Eq. 33)."""
    rssm, H = wm.rssm, ac.cfg.imag_horizon
    torch.manual_seed(seed)
    state = {k: v.detach().flatten(0, 1) for k, v in posts.items()}
    feats = [rssm.features(state)]
    for _ in range(H):
        a = ac.actor(feats[-1].detach()).sample()
        state = rssm.img_step(state, a, coarse=False)
        feats.append(rssm.features(state))
    feat = torch.stack(feats, 1)
    out = wm.heads.scalars(feat)
    disc = ac.cfg.discount * out["discount"]
    weight = torch.cumprod(torch.cat([torch.ones_like(disc[:, :1]), disc[:, :-1]], 1), 1).detach()
    v = ac.slow_critic(feat).squeeze(-1)
    ret = lambda_return(out["reward"][:, :-1], v, disc[:, :-1], ac.cfg.lambda_)
    objective = -(weight[:, :-2] * ret[:, 1:]).mean()
    return torch.autograd.grad(objective, list(ac.actor.parameters()))


@pytest.mark.parametrize("discrete", [False, True])
def test_dynamics_gradient_equals_a_pass_with_every_action_differentiable(discrete):
    """The actor's dynamics gradient (``actor_grad: dynamics``, actor_ent 0) equals that of a reference
    pass in which every imagined action keeps its gradient: the actor-output reuse of ``imagine``
    must not cut a_0..a_{H-2} off the objective."""
    wm, ac, posts = _setup(discrete=discrete, thick=False, actor_ent=0.0, actor_grad="dynamics")
    ref = _reference_dynamics_grad(wm, ac, posts, seed=7)
    torch.manual_seed(7)
    traj = ac.imagine(wm, posts, grad=True)
    assert "actor_out" in traj                             # the reuse path is the one under test
    v = ac.slow_critic(traj["feat"]).squeeze(-1)
    ret = lambda_return(traj["reward"][:, :-1], v, traj["discount"][:, :-1], ac.cfg.lambda_)
    objective = -(traj["weight"][:, :-2] * ret[:, 1:]).mean()
    got = torch.autograd.grad(objective, list(ac.actor.parameters()))
    assert sum(float(r.abs().sum()) for r in ref) > 0
    for r, g in zip(ref, got):
        torch.testing.assert_close(g, r, rtol=1e-5, atol=1e-7)
    # and train_step's own actor gradient is that one (its loss is this objective at actor_ent 0)
    torch.manual_seed(7)
    params = list(ac.actor.parameters())
    before = [p.detach().clone() for p in params]
    ac.actor_opt.step = lambda *a, **k: None                # keep the weights: read the gradient only
    ac.actor_opt.zero_grad = lambda *a, **k: None
    ac.train_step(wm, posts)
    for p, r, b in zip(params, ref, before):
        assert torch.equal(p.detach(), b)
        torch.testing.assert_close(p.grad, r, rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize("thick", [True, False])
def test_slow_critics_update_every_n(thick):
    wm, ac, posts = _setup(thick=thick, slow_target_update=3)
    pairs = [(ac.critic, ac.slow_critic)] + ([(ac.long_critic, ac.slow_long_critic)] if thick else [])
    init = [_snap(slow) for _, slow in pairs]
    for net, slow in pairs:
        assert all(torch.equal(p, q) for p, q in zip(net.parameters(), slow.parameters()))
    for step in range(1, 4):
        ac.train_step(wm, posts)
        for (net, slow), s0 in zip(pairs, init):
            if step < 3:
                assert not _changed(slow, s0), f"slow copy changed after {step} updates"
                assert _changed(net, s0)
            else:
                assert all(torch.equal(p, q) for p, q in zip(net.parameters(), slow.parameters()))
    assert int(ac.updates) == 3


def test_imagine_shapes_discounts_and_weights():
    wm, ac, posts = _setup(thick=True)
    B, T = posts["z"].shape[:2]
    N, H = B * T, ac.cfg.imag_horizon
    term = torch.zeros(B, T, dtype=torch.bool)
    term[0, 1] = True
    traj = ac.imagine(wm, posts, is_terminal=term)
    assert traj["feat"].shape == (N, H + 1, wm.rssm.feat_dim)
    assert traj["coarse_feat"].shape == (N, H + 1, wm.rssm.coarse_feat_dim)
    assert traj["action"].shape == (N, H, 3) and torch.all(traj["action"].sum(-1) == 1)
    assert traj["reward"].shape == traj["discount"].shape == traj["weight"].shape == (N, H + 1)
    assert not traj["feat"].requires_grad                        # reinforce: no graph kept
    d, w = traj["discount"], traj["weight"]
    assert float(d[1, 0]) == 0.0 and torch.all(w[1, 1:] == 0)   # start 1 = (b 0, t 1) is terminal
    assert torch.allclose(d[0, 0], torch.tensor(0.99)) and torch.all((d > 0) & (d < 1) | (d == 0))
    torch.testing.assert_close(w[:, 1:], torch.cumprod(d[:, :-1], 1))
    # without a discount head the discount is the constant γ
    wm2, ac2, posts2 = _setup(thick=False, predict_discount=False)
    torch.testing.assert_close(ac2.imagine(wm2, posts2)["discount"], torch.full((N, H + 1), 0.99))


def test_long_value_matches_eq19_with_constant_critic():
    wm, ac, posts = _setup(thick=True, abstract_sample=False)
    traj = ac.imagine(wm, posts)
    with torch.no_grad():
        for p in ac.slow_long_critic.parameters():
            p.zero_()
        ac.slow_long_critic.net[-1].bias.fill_(2.0)             # v_χ ≡ 2
    torch.manual_seed(1)
    v_long, _ = ac.long_value(wm, traj)
    N, H = traj["c"].shape[0], ac.cfg.imag_horizon
    assert v_long.shape == (N, H) and torch.isfinite(v_long).all()
    # recompute by hand from one abstract prediction with the same prior sample
    from thick_agents.nn.distributions import onehot_st
    from thick_agents.world_model import abstract_predict
    c = traj["c"][:, :-1].reshape(N * H, -1)
    z = traj["z"][:, :-1].reshape(N * H, *traj["z"].shape[2:])
    torch.manual_seed(1)
    with torch.no_grad():
        A = onehot_st(wm.high_level.prior_logits(c, z).unsqueeze(-2), True).squeeze(-2)
        out = abstract_predict(wm, c, z, A, sample=False)
    dt = out["delta"].clamp(1, ac.max_delta)
    ref = out["reward_gamma"] + 0.99 ** dt * (out["reward"] + 0.99 * out["discount"] * 2.0)
    torch.testing.assert_close(v_long, ref.reshape(N, H))


def test_act():
    wm, ac, posts = _setup(discrete=True, thick=False)
    feat = wm.rssm.features({k: v[:, -1] for k, v in posts.items()})
    a = ac.act(feat)
    assert a.shape == (2, 3) and torch.all(a.sum(-1) == 1)
    torch.testing.assert_close(ac.act(feat, deterministic=True), ac.act(feat, deterministic=True))
    wm, ac, posts = _setup(discrete=False, thick=False)
    feat = wm.rssm.features({k: v[:, -1] for k, v in posts.items()})
    a = ac.act(feat)
    assert a.shape == (2, 3) and a.abs().max() <= 1 and not a.requires_grad


@pytest.mark.parametrize("mode", ["coarse_prior", "precise"])
def test_long_critic_is_trained_on_the_input_it_is_evaluated_on(mode):
    """v_χ is evaluated on coarse predictions (c_τ, ẑ^c_τ) (Eq. 19); with ``coarse_prior`` (the
    release's, the default) its training input is [c_t, ẑ^c_t], ẑ^c_t a sample of the coarse prior
    p^c (Eq. 5) of every imagined state; ``precise`` keeps [c_t, z_t]."""
    wm, ac, posts = _setup(thick=True, long_critic_input=mode)
    n_cat, n_cls = wm.rssm.n_cat, wm.rssm.n_cls
    with torch.no_grad():                                  # p^c certain of class 1 in every categorical
        last = wm.rssm.coarse_prior_net.net[-1]
        last.weight.zero_()
        last.bias.zero_()
        last.bias.view(n_cat, n_cls)[:, 1] = 50.0
    posts = {**posts, "coarse_logits": torch.zeros_like(posts["coarse_logits"])}
    posts["coarse_logits"][..., 1] = 50.0                  # ... and so are the starts' coarse priors
    traj = ac.imagine(wm, posts)
    C = wm.rssm.C
    coarse_c, coarse_z = traj["coarse_feat"][..., :C], traj["coarse_feat"][..., C:]
    torch.testing.assert_close(coarse_c, traj["c"])
    precise_z = traj["z"].flatten(-2)
    class_1 = torch.zeros(n_cat, n_cls)
    class_1[:, 1] = 1.0
    assert not torch.equal(precise_z, class_1.flatten().expand_as(precise_z))  # the two inputs differ here
    if mode == "coarse_prior":
        torch.testing.assert_close(coarse_z, class_1.flatten().expand_as(coarse_z))
    else:
        torch.testing.assert_close(coarse_z, precise_z)
    mets = ac.train_step(wm, posts)                        # and the update runs on it
    assert math.isfinite(mets["ac/long_critic_loss"])


def test_long_critic_input_is_validated_and_old_saves_keep_theirs():
    from thick_agents.config import config_from_saved

    with pytest.raises(ValueError, match="long_critic_input"):
        BehaviorConfig.from_dict(long_critic_input="fine")
    assert load_preset("cpu-small").long_critic_input == "coarse_prior"
    old = {k: v for k, v in load_preset("cpu-small").to_flat_dict().items() if k != "long_critic_input"}
    assert config_from_saved(old).long_critic_input == "precise"   # a model saved before the field existed


def test_replay_targets_hand_computed():
    """The critic's replay loss (critic_replay_scale): λ-returns of the window's own rewards with
    v_slow ≡ 2: a termination cuts the return, a window that runs into another episode after a
    time limit gives that step no target (weight 0, target v_slow)."""
    wm, ac, posts = _setup(thick=False, discount=0.5, lambda_=0.5)
    with torch.no_grad():
        for p in ac.slow_critic.parameters():
            p.zero_()
        ac.slow_critic.net[-1].bias.fill_(2.0)               # v_slow ≡ 2
    reward = torch.tensor([[1.0, 0.0, 4.0, 8.0], [1.0, 2.0, 0.0, 0.0]])
    first = torch.tensor([[True, False, False, True], [True, False, False, True]])
    term = torch.tensor([[False, False, True, False], [False, False, False, False]])
    feat, target, weight = ac.replay_targets(wm, posts, reward, first, term)
    assert feat.shape[:2] == (2, 3)
    # row 0: t=2 terminal -> V_2 = r_2 = 4; V_1 = 0 + 0.5 (0.5*2 + 0.5*4) = 1.5; V_0 = 1 + 0.5 (1 + 0.75) = 1.875
    # row 1: t=2 runs into a new episode (no termination) -> V_2 = v = 2, weight 0;
    #        V_1 = 2 + 0.5 (0.5*2 + 0.5*2) = 3; V_0 = 1 + 0.5 (0.5*2 + 0.5*3) = 2.25
    torch.testing.assert_close(target, torch.tensor([[1.875, 1.5, 4.0], [2.25, 3.0, 2.0]]))
    torch.testing.assert_close(weight, torch.tensor([[1.0, 1.0, 1.0], [1.0, 1.0, 0.0]]))


def test_replay_loss_moves_the_critic_only_when_on():
    torch.manual_seed(0)
    wm, ac, posts = _setup(thick=False)
    replay = {"reward": torch.ones(2, 4), "is_first": torch.zeros(2, 4, dtype=torch.bool),
              "is_terminal": torch.zeros(2, 4, dtype=torch.bool)}
    states = []
    for scale in (0.0, 1.0):
        wm, ac, posts = _setup(thick=False, critic_replay_scale=scale)
        torch.manual_seed(1)
        mets = ac.train_step(wm, posts, replay=replay)
        states.append(_snap(ac.critic))
        assert ("ac/replay_target" in mets) == (scale > 0)
    assert any(not torch.equal(states[0][n], states[1][n]) for n in states[0])


def test_replay_value_loss_is_refused_where_it_has_no_meaning():
    from thick_agents.algorithms.plan2explore import Plan2Explore
    from thick_agents.behavior.director import Hierarchy

    with pytest.raises(ValueError, match="critic_replay_scale"):
        Plan2Explore("thick/Corridor-v0", preset="cpu-small", critic_replay_scale=1.0)
    with pytest.raises(ValueError, match="critic_replay_scale"):
        Hierarchy.train_step(None, None, {}, replay={"reward": torch.zeros(1, 1)})


def test_return_norm_hand_computed():
    from thick_agents.behavior.normalize import ReturnNorm

    adv = torch.tensor([1.0, -2.0, 0.5])
    pct = ReturnNorm("percentile")
    # P95 - P5 of 0..10 in steps of 0.1 is 9; the first batch's debiased average is 9 itself
    assert torch.allclose(pct(adv, torch.linspace(0, 10, 101)), adv / 9)
    # second batch, range 0.45: average (0.99 * 0.09 + 0.01 * 0.45) / (1 - 0.99^2)
    span = (0.99 * 0.09 + 0.01 * 0.45) / (1 - 0.99 ** 2)
    assert torch.allclose(pct(adv, torch.linspace(0, 0.5, 101)), adv / span, rtol=1e-5)
    small = ReturnNorm("percentile")
    assert torch.equal(small(adv, torch.linspace(0, 0.5, 101)), adv)   # max(1, S): small returns kept
    std = ReturnNorm("advantage_std")
    x = torch.tensor([1.0, 2.0, 3.0, 4.0])                            # mean 2.5, E[x^2] 7.5
    assert torch.allclose(std(x, x), (x - 2.5) / math.sqrt(7.5 - 2.5 ** 2), atol=1e-6)
    # the statistics are saved with the agent; the identity has none (older saves load as they are)
    assert set(std.state_dict()) == {"stats", "count"} and not ReturnNorm("none").state_dict()
    with pytest.raises(ValueError, match="return_norm"):
        ReturnNorm("minmax")


def _reward_scaled_grad_norm(return_norm: str, scale: float) -> float:
    """The actor's gradient norm (REINFORCE, no entropy) on one fixed imagined trajectory whose
    rewards are multiplied by ``scale``; the critics output 0, so the advantages scale with it."""
    torch.manual_seed(0)
    F, A, N, H = 6, 3, 64, 5
    ac = ActorCritic(F, A, True, BehaviorConfig(actor_layers=1, actor_units=8, critic_layers=1, critic_units=8,
                                                actor_ent=0.0, imag_horizon=H, return_norm=return_norm))
    for net in (ac.critic, ac.slow_critic):
        for p in net.parameters():
            torch.nn.init.zeros_(p)
    g = torch.Generator().manual_seed(1)
    traj = {"feat": torch.randn(N, H + 1, F, generator=g),
            "action": torch.eye(A)[torch.randint(0, A, (N, H), generator=g)],
            "reward": scale * torch.rand(N, H + 1, generator=g), "discount": torch.full((N, H + 1), 0.99),
            "weight": torch.ones(N, H + 1)}
    return ac.train_step(None, {}, traj=traj)["ac/actor_grad_norm"]


def test_return_norm_makes_the_actor_see_small_rewards():
    """DreamerV2 (``none``): rewards 100x smaller give a 100x smaller actor gradient, which a fixed
    entropy scale then outweighs; ``advantage_std`` standardises the advantages, so the gradient
    does not depend on the reward scale."""
    raw = [_reward_scaled_grad_norm("none", s) for s in (1.0, 0.01)]
    assert raw[1] == pytest.approx(raw[0] / 100, rel=1e-3)
    normed = [_reward_scaled_grad_norm("advantage_std", s) for s in (1.0, 0.01)]
    assert normed[1] == pytest.approx(normed[0], rel=1e-3) and normed[1] > 10 * raw[1]


def test_adaptive_entropy_scale_hand_computed():
    """``actor_ent_target`` (the Director release's ``actent``): per dimension the entropy is
    normalised to [0, 1] and its scale, starting at 1, moves by 1.1 per update towards the target;
    ``0`` is DreamerV2's fixed ``actor_ent`` · H, with no state."""
    from thick_agents.behavior.director import SkillDist
    from thick_agents.behavior.actor_critic import OneHotDist
    from thick_agents.behavior.entropy import EntropyBonus

    uniform, peaked = OneHotDist(torch.zeros(5, 6)), OneHotDist(torch.tensor([[20.0, 0, 0, 0, 0, 0]]))
    fixed = EntropyBonus(0.003)
    bonus, ent = fixed(uniform)
    assert torch.allclose(ent, torch.full((5,), math.log(6))) and torch.allclose(bonus, 0.003 * ent)
    assert not fixed.state_dict()                        # agents saved before the field load unchanged
    auto = EntropyBonus(0.003, target=0.5)
    bonus, _ = auto(uniform)                             # normalised entropy 1 > 0.55: scale 1 / 1.1
    assert torch.allclose(auto.scale, torch.tensor([1 / 1.1])) and torch.allclose(bonus, torch.full((5,), 1 / 1.1))
    for _ in range(200):
        auto(uniform)
    assert auto.scale.item() == pytest.approx(1e-5)      # clipped at the release's min
    low = EntropyBonus(0.003, target=0.5)
    low(peaked)                                          # normalised entropy ~0 < 0.5 / 1.1: x 1.1
    assert torch.allclose(low.scale, torch.tensor([1.1]))
    # inside the tolerance band [0.5 / 1.1, 0.5 * 1.1] the scale stays; a probability p on one of
    # two actions has normalised entropy H(p) / log 2 = 0.5 at p ~ 0.110
    p = 0.110028
    mid = OneHotDist(torch.tensor([[math.log(p), math.log(1 - p)]]))
    band = EntropyBonus(0.003, target=0.5)
    band(mid)
    assert band.scale.item() == 1.0
    # Director's skill code: one scale per categorical, each by its own entropy
    logits = torch.zeros(4, 3, 8)
    logits[:, 1, 0] = 30.0                               # categorical 1 is (nearly) deterministic
    skill = EntropyBonus(0.1, target=0.5, dims=3)
    bonus, ent = skill(SkillDist(logits))
    assert torch.allclose(skill.scale, torch.tensor([1 / 1.1, 1.1, 1 / 1.1]))
    assert torch.allclose(bonus, torch.full((4,), 2 / 1.1), atol=1e-5)   # 1 / 1.1 · 1 + 1.1 · ~0 + 1 / 1.1 · 1
    assert set(skill.state_dict()) == {"scale"}
    with pytest.raises(ValueError, match="actor_ent_target"):
        EntropyBonus(0.003, target=1.0)
    from thick_agents.config import ThickConfig

    for key in ("actor_ent_target", "manager_ent_target", "worker_ent_target"):   # refused at the config
        with pytest.raises(ValueError, match=key):
            ThickConfig(**{key: 1.0})


def test_truncated_normal_entropy_bounds():
    """The continuous actor's normalised entropy is 0 at its smallest std, centred, and tends to 1
    (the uniform distribution on [-1, 1]) for a wide one."""
    narrow = TruncNormalDist(torch.zeros(1, 2), torch.full((1, 2), 0.1), min_std=0.1)
    lo, hi = narrow.entropy_bounds()
    assert torch.allclose(narrow.entropy_per_dim(), torch.full((1, 2), lo)) and hi == pytest.approx(math.log(2))
    wide = TruncNormalDist(torch.zeros(1, 2), torch.full((1, 2), 50.0), min_std=0.1)
    assert torch.allclose((wide.entropy_per_dim() - lo) / (hi - lo), torch.ones(1, 2), atol=1e-3)
    assert torch.allclose(wide.entropy(), wide.entropy_per_dim().sum(-1))


def _bandit_entropy(target: float, steps: int = 1500) -> tuple[float, float]:
    """A 4-armed bandit whose REINFORCE advantage always favours arm 0 (a pull on it +1, others
    0, minus their mean), learnt by Adam (lr 0.003) with entropy bonus ``actor_ent`` 0.003 or the
    adaptive scale aiming at ``target``; returns the normalised entropy's mean and minimum over
    the last 500 steps (the bang-bang controller oscillates around its target)."""
    from thick_agents.behavior.actor_critic import OneHotDist
    from thick_agents.behavior.entropy import EntropyBonus

    torch.manual_seed(0)
    logits = torch.zeros(4, requires_grad=True)
    opt = torch.optim.Adam([logits], lr=0.003)
    bonus_fn = EntropyBonus(0.003, target)
    trace = []
    for _ in range(steps):
        dist = OneHotDist(logits.expand(256, 4))
        a = dist.sample().detach()
        r = a[:, 0]
        bonus, _ = bonus_fn(dist)
        loss = -(dist.log_prob(a) * (r - r.mean()) + bonus).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        trace.append(float(OneHotDist(logits.detach()).entropy() / math.log(4)))
    return float(np.mean(trace[-500:])), float(np.min(trace[-500:]))


def test_adaptive_entropy_holds_the_target_where_a_fixed_scale_collapses():
    """Behaviour: against an advantage that always favours one action, DreamerV2's small fixed
    scale lets the policy collapse towards it; the adaptive scale holds the normalised entropy
    near its target (measured: 0.13 fixed; 0.51, never below 0.42, adaptive)."""
    fixed_mean, _ = _bandit_entropy(0.0)
    auto_mean, auto_min = _bandit_entropy(0.5)
    assert fixed_mean < 0.2
    assert 0.4 < auto_mean < 0.6 and auto_min > 0.3


# ---------------------------------------------------------- actor_grad all_actions (beyond DreamerV2)
def test_lookahead_values_pair_each_state_with_each_action():
    """``lookahead_values[n, t, a]`` is v_slow one prior step from imagined s_t with action a (checked
    against a loop over t and a, the prior's mode so both sides draw nothing)."""
    import functools

    wm, ac, posts = _setup(True, False, actor_grad="all_actions")
    traj = ac.imagine(wm, posts)
    step = wm.rssm.img_step
    wm.rssm.img_step = functools.partial(step, sample=False)
    try:
        q = ac.lookahead_values(wm, traj)
    finally:
        wm.rssm.img_step = step
    N, H1, A = traj["feat"].shape[0], traj["feat"].shape[1], ac.action_dim
    assert q.shape == (N, H1 - 2, A)
    with torch.no_grad():
        for t in range(H1 - 2):
            for a in range(A):
                C, H = wm.rssm.C, wm.rssm.H
                state = {"c": traj["c"][:, t], "h": traj["feat"][:, t, C:C + H], "z": traj["z"][:, t]}
                assert torch.equal(wm.rssm.features(state), traj["feat"][:, t])     # h is that slice of s
                onehot = torch.zeros(N, A)
                onehot[:, a] = 1
                nxt = step(state, onehot, sample=False, coarse=False)
                ref = ac.slow_critic(wm.rssm.features(nxt)).squeeze(-1)
                torch.testing.assert_close(q[:, t, a], ref, rtol=1e-5, atol=1e-6)


def test_all_actions_actor_follows_its_lookahead_values_without_sampling():
    """With Q fixed so that action 2 is worth 0.1 more everywhere, the all-actions objective moves
    every state towards it; its loss is Σ_a π_a (Q_a − π·Q) exactly (entropy scale 0), and two
    updates from the same state give the same actor (no sampled action in the actor's loss)."""
    def run():
        wm, ac, posts = _setup(True, True, actor_grad="all_actions", actor_ent=0.0, actor_lr=3e-2)
        q = torch.zeros(1, 1, ac.action_dim)
        q[..., 2] = 0.1
        ac.lookahead_values = lambda wm_, traj: q.expand(traj["feat"].shape[0], traj["feat"].shape[1] - 2, -1)
        traj = {k: v for k, v in ac.imagine(wm, posts).items() if k != "actor_out"}   # reused below
        probs0 = ac.actor(traj["feat"][:, :-2]).logits.exp().detach()
        expect = -(traj["weight"][:, :-2] * (probs0 * (q - (probs0 * q).sum(-1, keepdim=True))).sum(-1)).mean()
        mets = ac.train_step(wm, posts, traj=traj)
        assert mets["ac/actor_loss"] == pytest.approx(float(expect), rel=1e-5, abs=1e-8)
        for _ in range(30):
            ac.train_step(wm, posts, traj=traj)
        return ac.actor(traj["feat"][:, :-2]).logits.exp().detach(), probs0
    probs, probs0 = run()
    assert (probs[..., 2] > probs0[..., 2] + 0.2).all() and (probs[..., 2] > 0.6).all()
    again, _ = run()
    torch.testing.assert_close(probs, again)


def test_all_actions_is_refused_where_it_has_no_meaning():
    with pytest.raises(ValueError, match="discrete action space"):
        _setup(False, False, actor_grad="all_actions")
    from thick_agents.behavior.director import Hierarchy
    cfg = load_preset("cpu-small", use_context=False, actor_grad="all_actions", **TINY)
    wm = ThickWorldModel(cfg, action_dim=3, discrete=True)
    with pytest.raises(ValueError, match="Director's worker"):
        Hierarchy(wm, cfg)
