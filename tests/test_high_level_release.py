"""The high level's paper-vs-release choices (docs/paper-vs-release.md), each against numbers
worked out by hand: Q_θ's end-of-segment state (Eq. 12), F_θ's heads, the state loss (Eq. 31),
the Δτ head (Eq. 16), the loss average (Eq. 18), the first reward of r^γ (Eq. 11) and V^long's
discount (Eq. 19); and that a model saved before these fields loads with its own maths."""
from __future__ import annotations

import math

import pytest
import torch

from thick_agents.behavior import actor_critic as ac_module
from thick_agents.behavior.actor_critic import ActorCritic
from thick_agents.behavior.returns import long_horizon_value
from thick_agents.config import (LEGACY_DEFAULTS, SHARED_HIGH_LEVEL, HighLevelConfig, ThickConfig,
                                 config_from_saved, load_preset)
from thick_agents.world_model import ThickWorldModel, abstract_predict, segment
from thick_agents.world_model.high_level import HighLevel
from thick_agents.world_model.segmentation import segment_reference

NEW_FIELDS = ("hl_head_layers", "hl_state_head_layers", "hl_post_target", "hl_state_loss", "hl_time_dist",
              "hl_loss_mean", "hl_reward_start", "long_discount")
TINY = dict(context_dim=2, deter_dim=16, stoch_categoricals=2, stoch_classes=3, hidden_dim=16, cnn_depth=4,
            head_layers=1, head_units=16, hl_ap_layers=1, hl_ap_units=8, hl_f_layers=1, hl_f_units=8)


def high_level(C=1, n_cat=1, n_cls=2, A=2, **kw) -> HighLevel:
    cfg = HighLevelConfig(**{"hl_actions": 2, "hl_ap_layers": 1, "hl_ap_units": 4, "hl_f_layers": 1,
                             "hl_f_units": 4, "hl_head_layers": 0, "hl_state_head_layers": 0, **kw})
    torch.manual_seed(0)
    return HighLevel.from_config(C, n_cat, n_cls, A, True, cfg)


def one_window(T=4, change_at=2):
    """B = 1, C = 1, one categorical of 2 classes: z is class 0 except at ``change_at - 1`` (class 1),
    the context changes at ``change_at``, so z_{τ-1} ≠ z_τ for the inputs t < change_at."""
    c = torch.zeros(1, T, 1)
    c[:, change_at:] = 1.0
    z = torch.zeros(1, T, 1, 2)
    z[..., 0] = 1.0
    z[0, change_at - 1] = torch.tensor([[0.0, 1.0]])
    changes = torch.zeros(1, T, dtype=torch.bool)
    changes[0, change_at] = True
    return c, z, changes


def run_loss(hl, c, z, changes, rewards=None, z_logits=None, scales=None):
    T = c.shape[1]
    actions = torch.zeros(1, T, hl.A)
    rewards = torch.zeros(1, T) if rewards is None else rewards
    scales = scales or dict(alpha_action=1.0, alpha_state=1.0, alpha_time=1.0, alpha_reward=1.0, alpha_kl=1.0)
    return hl.loss(c, z, actions, changes, rewards, torch.zeros(1, T, dtype=torch.bool), None, gamma=0.5,
                   scales=scales, kl_balance=0.8, z_logits=z_logits)


# ---------------------------------------------------------------------------- Eq. 12: Q's input
@pytest.mark.parametrize("target, want_class", [("z_tau", 0), ("z_before", 1)])
def test_posterior_reads_z_tau_or_z_before(target, want_class):
    """Inputs t = 0, 1 have τ = 2: z_τ is class 0, z_{τ-1} (step 1) class 1. Q's input is
    [c_t, z_t, c_τ, z_·]; its last two numbers are the end state it was given."""
    hl = high_level(hl_post_target=target)
    c, z, changes = one_window()
    seen = []
    hl.post_net.register_forward_hook(lambda m, inp, out: seen.append(inp[0].detach()))
    run_loss(hl, c, z, changes)
    x = seen[0]                                             # (1, T, 2 * (C + Z)) = (1, 4, 6)
    assert x.shape == (1, 4, 6)
    assert torch.equal(x[0, :2, 3], torch.ones(2))          # c_τ = 1 for t = 0, 1
    want = torch.nn.functional.one_hot(torch.tensor(want_class), 2).float()
    assert torch.equal(x[0, 0, 4:], want) and torch.equal(x[0, 1, 4:], want)


# ---------------------------------------------------------------------------- F's heads
def test_release_layout_of_f():
    """The defaults: a 3 x 1024 trunk, one hidden layer in the ẑ head, two in the others (the
    release's thick_utils.py); Q and P Table 1's 3 x 200."""
    cfg = HighLevelConfig()
    hl = HighLevel.from_config(4, 2, 3, 5, True, cfg)
    linear = lambda m: [x.out_features for x in m.modules() if isinstance(x, torch.nn.Linear)]  # noqa: E731
    assert linear(hl.trunk) == [1024] * 3
    assert linear(hl.z_out) == [1024, 6]
    assert linear(hl.a_out) == [1024, 1024, 5] and linear(hl.r_out) == [1024, 1024, 1]
    assert linear(hl.dt_out) == [1024, 1024, 2]                  # μ and s of the Δτ head
    assert linear(hl.prior_net) == [200, 200, 200, 5] and linear(hl.post_net) == [200, 200, 200, 5]


def test_legacy_layout_keeps_the_saved_parameter_names():
    """A model saved with linear outputs (every field's legacy value) builds the same parameters."""
    old = config_from_saved(load_preset("cpu-small").to_dict() | {"high_level": {
        k: v for k, v in load_preset("cpu-small").high_level.to_dict().items() if k not in NEW_FIELDS}})
    for k in NEW_FIELDS:
        assert getattr(old, k) == LEGACY_DEFAULTS[k]
    hl = HighLevel.from_config(2, 2, 3, 4, True, old.high_level)
    shapes = {k: tuple(v.shape) for k, v in hl.state_dict().items() if not k.startswith(("post_net", "prior_net"))}
    assert shapes == {"trunk.net.0.weight": (256, 2 + 6 + 3), "trunk.net.0.bias": (256,),
                      "trunk.net.2.weight": (256, 256), "trunk.net.2.bias": (256,),
                      "z_out.weight": (6, 256), "z_out.bias": (6,), "a_out.weight": (4, 256), "a_out.bias": (4,),
                      "dt_out.weight": (1, 256), "dt_out.bias": (1,), "r_out.weight": (1, 256), "r_out.bias": (1,)}


# ---------------------------------------------------------------------------- Eq. 31: state target
def test_posterior_kl_state_loss_against_a_hand_kl():
    """q(z_{τ-1}) = (0.7, 0.3), F's ẑ = (0.4, 0.6): KL = 0.7 ln(0.7/0.4) + 0.3 ln(0.3/0.6); the
    one-hot sample's cross entropy is -ln 0.6 (class 1) instead."""
    hl = high_level(hl_state_loss="posterior_kl")
    with torch.no_grad():
        hl.z_out.weight.zero_()
        hl.z_out.bias.copy_(torch.tensor([0.4, 0.6]).log())
    c, z, changes = one_window()
    q = torch.full((1, 4, 1, 2), 0.5).log()
    q[0, 1] = torch.tensor([[0.7, 0.3]]).log()               # the posterior at τ - 1 = 1
    _, m, _ = run_loss(hl, c, z, changes, z_logits=q)
    kl = 0.7 * math.log(0.7 / 0.4) + 0.3 * math.log(0.3 / 0.6)
    assert m["hl/state"] == pytest.approx(2 * kl / 3, rel=1e-5)             # 2 valid rows of B·(T-1) = 3
    hl.state_loss = "sample"
    _, m, _ = run_loss(hl, c, z, changes, z_logits=q)
    assert m["hl/state"] == pytest.approx(-2 * math.log(0.6) / 3, rel=1e-5)


def test_posterior_kl_needs_the_logits():
    hl = high_level(hl_state_loss="posterior_kl")
    with pytest.raises(ValueError, match="logits"):
        run_loss(hl, *one_window())


# ---------------------------------------------------------------------------- Eq. 16: the Δτ head
def test_time_head_mode_sample_and_nll_by_hand():
    """μ = 2, s = -1: σ = elu(-1) + 1.1 = e^-1 + 0.1; the mode Δτ̂ = relu(2) + 1 = 3, a draw
    3 + σ ε; -log p(Δτ = 5) = 0.5 ((4 - 2)/σ)^2 + ln σ + 0.5 ln 2π."""
    hl = high_level(hl_time_dist="pos_normal")
    with torch.no_grad():
        hl.dt_out.weight.zero_()
        hl.dt_out.bias.copy_(torch.tensor([2.0, -1.0]))
    pred = hl.predict(torch.eye(2)[:1], torch.zeros(1, 1), torch.zeros(1, 1, 2))
    sigma = math.exp(-1) + 0.1
    assert pred["delta"].item() == pytest.approx(3.0) and pred["delta_std"].item() == pytest.approx(sigma)
    assert hl.sample_delta(pred, False).item() == pytest.approx(3.0)
    torch.manual_seed(7)
    eps = torch.randn(1).item()
    torch.manual_seed(7)
    assert hl.sample_delta(pred, True).item() == pytest.approx(3.0 + sigma * eps, rel=1e-6)
    want = 0.5 * ((4.0 - 2.0) / sigma) ** 2 + math.log(sigma) + 0.5 * math.log(2 * math.pi)
    assert hl.time_nll(pred, torch.tensor([5.0])).item() == pytest.approx(want, rel=1e-6)
    with torch.no_grad():
        hl.dt_out.bias.copy_(torch.tensor([-0.5, 0.0]))                  # relu clips the mean at 0
    pred = hl.predict(torch.eye(2)[:1], torch.zeros(1, 1), torch.zeros(1, 1, 2))
    assert pred["delta"].item() == 1.0 and pred["delta_std"].item() == pytest.approx(1.1)


def test_unit_time_head_is_the_old_mean_and_mse():
    hl = high_level(hl_time_dist="unit_mse")
    with torch.no_grad():
        hl.dt_out.weight.zero_()
        hl.dt_out.bias.fill_(2.5)
    pred = hl.predict(torch.eye(2)[:1], torch.zeros(1, 1), torch.zeros(1, 1, 2))
    assert "delta_std" not in pred and hl.sample_delta(pred, True).item() == 2.5
    assert hl.time_nll(pred, torch.tensor([4.0])).item() == pytest.approx(0.5 * 1.5 ** 2)


def test_abstract_prediction_samples_delta_only_when_asked():
    wm = ThickWorldModel(load_preset("cpu-small", **TINY), action_dim=3)
    c, z = torch.zeros(5, 2), torch.nn.functional.one_hot(torch.zeros(5, 2, dtype=torch.long), 3).float()
    A = torch.eye(3)[[0, 1, 2, 0, 1]]
    mode = abstract_predict(wm, c, z, A, sample=False)
    assert torch.equal(mode["delta"], mode["delta_mode"])
    torch.manual_seed(0)
    drawn = abstract_predict(wm, c, z, A, sample=True)
    assert not torch.equal(drawn["delta"], drawn["delta_mode"])
    assert torch.allclose(drawn["delta_mode"], mode["delta_mode"])


# ---------------------------------------------------------------------------- Eq. 18: the average
@pytest.mark.parametrize("mean, rows", [("all_rows", 3), ("valid_rows", 2)])
def test_loss_average_over_all_or_valid_rows(mean, rows):
    """T = 4, a change at 2: rows t = 0, 1 have Δτ = 2, 1; with Δτ̂ = 0 the unit head's NLLs are
    0.5·4 and 0.5·1. The release divides by the B·(T-1) = 3 input rows, 'valid_rows' by 2."""
    hl = high_level(hl_time_dist="unit_mse", hl_loss_mean=mean)
    with torch.no_grad():
        hl.dt_out.weight.zero_()
        hl.dt_out.bias.zero_()
    _, m, seg = run_loss(hl, *one_window())
    assert seg.valid[0].tolist() == [True, True, False, False]
    assert m["hl/time"] == pytest.approx(2.5 / rows, rel=1e-6)
    assert m["hl/mean_delta"] == pytest.approx(1.5)                   # metrics stay per valid row


# ---------------------------------------------------------------------------- Eq. 11: r^γ's start
@pytest.mark.parametrize("start", [1, 0])
def test_segment_reward_from_delta_one_or_zero(start):
    """r = (8, 1, 2, 4, 0), a change at 3, γ = 0.5: t = 0 has Δτ = 3 and r^γ = 0.5·1 + 0.25·2 = 1
    (Eq. 11), plus r_0 = 8 from δ = 0 (the release); t = 2: 0 or r_2 = 2."""
    changes = torch.tensor([[False, False, False, True, False]])
    r = torch.tensor([[8.0, 1.0, 2.0, 4.0, 0.0]])
    seg = segment(changes, r, 0.5, reward_start=start)
    want = {0: 1.0 + 8.0 * (1 - start), 1: 0.5 * 2.0 + 1.0 * (1 - start), 2: 2.0 * (1 - start)}
    for t, v in want.items():
        assert seg.reward[0, t].item() == pytest.approx(v)
        assert segment_reference([False, False, False, True, False], r[0].tolist(), 0.5,
                                 reward_start=start)[t][2] == pytest.approx(v)


def test_high_level_loss_uses_its_reward_start():
    hl = high_level(hl_reward_start=0)
    c, z, changes = one_window()
    _, _, seg = run_loss(hl, c, z, changes, rewards=torch.tensor([[3.0, 0.0, 0.0, 0.0]]))
    assert seg.reward[0, 0].item() == 3.0                               # r_0 itself, δ = 0


# ---------------------------------------------------------------------------- Eq. 19: the discount
def test_long_value_discount_from_the_coarse_head_by_hand():
    """r̂^γ = 0.5, Δτ̂ = 3, r̂^c = 1, v_χ = 2 and γ̂^c = γ P(continue) = 0.99·0.9 = 0.891:
    Eq. 19 gives 0.5 + 0.99^3 (1 + 0.891·2), the release 0.5 + 0.891^3 (1 + 0.891·2)."""
    args = [torch.tensor(x) for x in (0.5, 3.0, 1.0, 0.891, 2.0)]
    assert long_horizon_value(*args, 0.99).item() == pytest.approx(0.5 + 0.99 ** 3 * 2.782, rel=1e-6)
    assert long_horizon_value(*args, 0.99, step_discount=torch.tensor(0.891)).item() == pytest.approx(
        0.5 + 0.891 ** 3 * 2.782, rel=1e-6)


class Const(torch.nn.Module):
    def __init__(self, value: float):
        super().__init__()
        self.value = value

    def forward(self, x):
        return torch.full((*x.shape[:-1], 1), self.value)


@pytest.mark.parametrize("choice", ["gamma", "coarse_head"])
def test_actor_critic_long_value_uses_its_discount(choice, monkeypatch):
    """``long_value`` with a stubbed abstract prediction (Δτ̂ = 3, P(continue) = 0.9) and v_χ = 2."""
    wm = ThickWorldModel(load_preset("cpu-small", **TINY), action_dim=3)
    ac = ActorCritic.for_world_model(wm, long_discount=choice)
    N, H = 2, 3

    def fake(wm_, c, z, A, sample=False):
        full = lambda v: torch.full(c.shape[:-1], v)  # noqa: E731
        return {"c": c, "z": z, "delta": full(3.0), "reward_gamma": full(0.5), "reward": full(1.0),
                "discount": full(0.9)}
    monkeypatch.setattr(ac_module, "abstract_predict", fake)
    ac.slow_long_critic = Const(2.0)
    traj = {"c": torch.zeros(N, H + 1, 2), "z": torch.zeros(N, H + 1, 2, 3)}
    v, _ = ac.long_value(wm, traj)
    disc = 0.99 * 0.9
    base = 0.99 if choice == "gamma" else disc
    assert v.shape == (N, H)
    assert torch.allclose(v, torch.full((N, H), 0.5 + base ** 3 * (1.0 + disc * 2.0)))


# ---------------------------------------------------------------------------- the action loss
def test_discrete_action_loss_is_a_cross_entropy_of_logits():
    """Ours: -log softmax(logits)[a]. (The release's CCEL_logits reads probabilities as logits,
    OneHotDist._pad, which flattens the loss; docs/paper-vs-release.md.)"""
    hl = high_level()
    logits = torch.tensor([[2.0, 0.0]])
    nll = hl.action_nll({"a_logits": logits}, torch.tensor([[0.0, 1.0]]))
    assert nll.item() == pytest.approx(math.log(1 + math.exp(2.0)), rel=1e-6)


# ---------------------------------------------------------------------------- defaults and legacy
def test_defaults_name_the_paper_or_the_release():
    cfg = ThickConfig()
    assert (cfg.hl_post_target, cfg.hl_state_loss, cfg.hl_reward_start, cfg.long_discount) == (
        "z_tau", "sample", 1, "gamma")                                   # the paper states these
    assert (cfg.hl_time_dist, cfg.hl_loss_mean, cfg.hl_f_layers, cfg.hl_head_layers,
            cfg.hl_state_head_layers) == ("pos_normal", "all_rows", 3, 2, 1)   # silent: the release's
    assert all(k in LEGACY_DEFAULTS for k in NEW_FIELDS)
    assert {k: LEGACY_DEFAULTS[k] for k in SHARED_HIGH_LEVEL if k != "hl_f_layers"} == {
        k: v for k, v in SHARED_HIGH_LEVEL.items() if k != "hl_f_layers"}


def test_world_model_trains_with_every_release_choice():
    """A train step with the release's value of every field: the posterior's logits reach the state
    KL (the loss differs from the sample's cross entropy), and nothing is NaN."""
    import numpy as np

    release = dict(hl_post_target="z_before", hl_state_loss="posterior_kl", hl_reward_start=0,
                   hl_time_dist="pos_normal", hl_loss_mean="all_rows")
    rng = np.random.default_rng(0)
    B, T = 2, 6
    batch = dict(image=rng.integers(0, 256, (B, T, 32, 32, 3), dtype=np.uint8),
                 action=np.eye(3, dtype=np.float32)[rng.integers(0, 3, (B, T))],
                 reward=rng.normal(size=(B, T)).astype(np.float32), is_first=np.eye(1, T, dtype=bool).repeat(B, 0),
                 is_terminal=np.zeros((B, T), bool))
    states = {}
    for name, kw in (("release", release), ("sample", {**release, "hl_state_loss": "sample"})):
        torch.manual_seed(0)
        wm = ThickWorldModel(load_preset("cpu-small", **TINY, **kw), action_dim=3)
        m = wm.train_step(batch)
        assert all(math.isfinite(v) for k, v in m.items() if k.startswith("hl/")), m
        states[name] = m["hl/state"]
    assert states["release"] != states["sample"]
