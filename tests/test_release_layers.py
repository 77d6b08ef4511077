"""The release's layers, by hand: the GRU cell of Eq. 3, Keras' Adam epsilon, Glorot
initialisation, the replay window's first step, the joint clip of the critics, the actor's std and
the pretrain updates (each a field; ``LEGACY_DEFAULTS`` keeps older models as they were)."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from thick_agents.behavior import ActorCritic
from thick_agents.behavior.actor_critic import Actor
from thick_agents.config import LEGACY_DEFAULTS, ThickConfig, config_from_saved, load_preset
from thick_agents.data.replay import SequenceReplay
from thick_agents.nn.gru import ReleaseGRUCell
from thick_agents.nn.init import initialise
from thick_agents.nn.optim import adam
from thick_agents.world_model import ThickWorldModel

sig = lambda x: 1.0 / (1.0 + math.exp(-x))  # noqa: E731


# ------------------------------------------------------------------------------ the GRU cell
def test_release_gru_keeps_73_percent_of_h_on_a_zero_input():
    """All weights and biases 0: reset σ(0), candidate tanh(0) = 0, update σ(0 - 1) = 0.2689, so
    h' = 0.7311 h: the update bias -1 is what keeps h."""
    cell = ReleaseGRUCell(1, 2)
    torch.nn.init.zeros_(cell.layer.weight)
    torch.nn.init.zeros_(cell.layer.bias)
    h = torch.tensor([[1.0, -2.0]])
    out = cell(torch.zeros(1, 1), h)
    keep = 1 - sig(-1.0)
    torch.testing.assert_close(out, torch.tensor([[keep * 1.0, keep * -2.0]]))
    assert abs(keep - 0.7311) < 1e-4


def test_release_gru_equations_on_two_units():
    """reset = σ(r), cand = tanh(reset · c), update = σ(u - 1), h' = update · cand + (1 - update) · h,
    with [r, c, u] = W [x, h] + b; and the same with LayerNorm (eps 1e-3) on [r, c, u]."""
    x, h = np.array([0.5]), np.array([0.3, -0.4])
    W = np.array([[0.2, -0.1, 0.4], [0.5, 0.3, -0.2], [-0.3, 0.8, 0.1],
                  [0.6, -0.5, 0.2], [0.1, 0.2, 0.3], [-0.4, 0.1, -0.6]])   # (3H, I + H)
    b = np.array([0.1, -0.2, 0.05, 0.3, -0.1, 0.2])

    def by_hand(parts):
        r, c, u = parts[:2], parts[2:4], parts[4:]
        reset = 1 / (1 + np.exp(-r))
        cand = np.tanh(reset * c)
        update = 1 / (1 + np.exp(-(u - 1.0)))
        return update * cand + (1 - update) * h

    parts = W @ np.concatenate([x, h]) + b
    normed = (parts - parts.mean()) / np.sqrt(parts.var() + 1e-3)
    for norm, want in ((False, by_hand(parts)), (True, by_hand(normed))):
        cell = ReleaseGRUCell(1, 2, norm=norm)
        with torch.no_grad():
            cell.layer.weight.copy_(torch.tensor(W, dtype=torch.float32))
            cell.layer.bias.copy_(torch.tensor(b, dtype=torch.float32))
        out = cell(torch.tensor(x[None], dtype=torch.float32), torch.tensor(h[None], dtype=torch.float32))
        np.testing.assert_allclose(out.detach().numpy()[0], want, rtol=1e-5, atol=1e-6)


def test_the_rssm_cell_follows_the_gru_field():
    tiny = dict(deter_dim=8, stoch_categoricals=2, stoch_classes=2, hidden_dim=8, cnn_depth=2, head_layers=1,
                head_units=8, hl_ap_layers=1, hl_ap_units=8, hl_f_layers=1, hl_f_units=8, context_dim=2)
    thick = ThickWorldModel(load_preset("cpu-small", gru="release", **tiny), action_dim=2)
    flat = ThickWorldModel(load_preset("cpu-small", use_context=False, gru="release", **tiny), action_dim=2)
    old = ThickWorldModel(load_preset("cpu-small", gru="torch", **tiny), action_dim=2)
    assert load_preset("minihack").gru == "release" and load_preset("cpu-small").gru == "torch"   # the budget preset's
    assert isinstance(thick.rssm.gru, ReleaseGRUCell) and thick.rssm.gru.norm is None    # the THICK release
    assert isinstance(flat.rssm.gru, ReleaseGRUCell) and flat.rssm.gru.norm is not None  # DreamerV2
    assert isinstance(old.rssm.gru, torch.nn.GRUCell)


# ------------------------------------------------------------------------------ Adam's epsilon
@pytest.mark.parametrize("convention", ["tf", "torch"])
def test_adam_epsilon_conventions_by_hand(convention):
    """A constant gradient g = 1e-4 (where eps = 1e-5 matters), no weight decay. Keras' step t is
    lr √(1-β₂ᵗ)/(1-β₁ᵗ) m_t / (√v_t + ε); torch's lr (m_t/(1-β₁ᵗ)) / (√(v_t/(1-β₂ᵗ)) + ε)."""
    lr, eps, g, b1, b2 = 1e-3, 1e-5, 1e-4, 0.9, 0.999
    w = torch.nn.Parameter(torch.zeros(1))
    opt = adam([w], lr, eps, 0.0, True, eps_convention=convention)
    m = v = 0.0
    want = 0.0
    for t in range(1, 4):
        opt.zero_grad()
        (g * w).sum().backward()
        opt.step()
        m, v = b1 * m + (1 - b1) * g, b2 * v + (1 - b2) * g * g
        if convention == "tf":
            want -= lr * math.sqrt(1 - b2 ** t) / (1 - b1 ** t) * m / (math.sqrt(v) + eps)
        else:
            want -= lr * (m / (1 - b1 ** t)) / (math.sqrt(v / (1 - b2 ** t)) + eps)
        assert w.item() == pytest.approx(want, rel=1e-5), t
    # step 1 by the numbers: Keras moves 0.240 lr, torch 0.909 lr
    first = {"tf": 0.0316228e-4 / (0.0316228e-4 + 1e-5), "torch": 1e-4 / 1.1e-4}[convention]
    assert first == pytest.approx({"tf": 0.24025, "torch": 0.90909}[convention], rel=1e-4)


def test_tf_epsilon_survives_a_state_dict_round_trip():
    w = torch.nn.Parameter(torch.ones(3))
    opt = adam([w], 1e-3, 1e-5, 0.0, True, eps_convention="tf")
    for _ in range(2):
        opt.zero_grad()
        w.sum().backward()
        opt.step()
    w2 = torch.nn.Parameter(w.detach().clone())
    opt2 = adam([w2], 1e-3, 1e-5, 0.0, True, eps_convention="tf")
    opt2.load_state_dict(opt.state_dict())
    for o, p in ((opt, w), (opt2, w2)):
        o.zero_grad()
        p.sum().backward()
        o.step()
    assert torch.equal(w, w2) and opt2.param_groups[0]["tf_step"] == 3


# ------------------------------------------------------------------------------ initialisation
def test_tf_init_is_glorot_uniform_with_zero_biases():
    torch.manual_seed(0)
    lin, conv = torch.nn.Linear(300, 100), torch.nn.Conv2d(8, 16, 4)
    initialise(torch.nn.Sequential(lin, conv), "tf")
    for w, fans in ((lin.weight, 300 + 100), (conv.weight, (8 + 16) * 16)):
        bound = math.sqrt(6 / fans)
        assert w.abs().max() <= bound and w.abs().max() > 0.95 * bound
        assert float(w.detach().std()) == pytest.approx(bound / math.sqrt(3), rel=0.05)
    assert torch.count_nonzero(lin.bias) == 0 and torch.count_nonzero(conv.bias) == 0
    torch.manual_seed(0)
    kept = torch.nn.Linear(300, 100)
    before = kept.weight.detach().clone()
    initialise(kept, "torch")
    assert torch.equal(kept.weight, before) and torch.count_nonzero(kept.bias) > 0
    with pytest.raises(ValueError, match="init"):
        initialise(kept, "keras")


def test_every_network_of_an_agent_starts_with_zero_biases_under_tf_init():
    tiny = dict(deter_dim=8, stoch_categoricals=2, stoch_classes=2, hidden_dim=8, cnn_depth=2, head_layers=1,
                head_units=8, hl_ap_layers=1, hl_ap_units=8, hl_f_layers=1, hl_f_units=8, context_dim=2,
                actor_layers=1, actor_units=8, critic_layers=1, critic_units=8, lh_critic_layers=1, lh_critic_units=8)
    for init, zero in (("tf", True), ("torch", False)):
        wm = ThickWorldModel(load_preset("cpu-small", init=init, **tiny), action_dim=2)
        ac = ActorCritic.for_world_model(wm)
        biases = [m.bias for net in (wm, ac) for m in net.modules()
                  if isinstance(m, (torch.nn.Linear, torch.nn.Conv2d, torch.nn.ConvTranspose2d)) and m.bias is not None]
        assert biases and all((torch.count_nonzero(b) == 0) == zero for b in biases), init
        assert all(torch.equal(p, q) for p, q in zip(ac.critic.parameters(), ac.slow_critic.parameters()))


# ------------------------------------------------------------------------------ replay windows
@pytest.mark.parametrize("mark", [True, False])
def test_window_is_first_marks_every_window_start(mark):
    replay = SequenceReplay(seq_len=7, batch_size=64, seed=0, window_is_first=mark)
    ep = {"image": np.zeros((30, 4, 4, 3), np.uint8), "action": np.eye(2, dtype=np.float32)[np.arange(30) % 2],
          "reward": np.arange(30, dtype=np.float32), "is_first": np.arange(30) == 0,
          "is_terminal": np.arange(30) == 29}
    replay.add_episode(ep)
    batch = replay.sample()
    starts = batch["reward"][:, 0]
    assert (starts > 0).any()                                          # some windows start mid-episode
    np.testing.assert_array_equal(batch["is_first"][:, 0], True if mark else starts == 0)
    # later steps keep the data's own marks (a crossing into the episode's next copy: reward 0)
    np.testing.assert_array_equal(batch["is_first"][:, 1:], batch["reward"][:, 1:] == 0)
    assert replay.episodes[0]["is_first"].sum() == 1                   # the stored episode is untouched


# ------------------------------------------------------------------------------ critics' clip
def _tiny_thick(seed=0, **kw):
    from tests.test_behavior import _setup
    return _setup(discrete=True, thick=True, seed=seed, **kw)


def test_joint_critic_clip_is_one_global_norm_over_both_critics():
    torch.manual_seed(3)
    _, ac_sep, _ = _tiny_thick(critic_clip="separate")
    wm, ac, posts = _tiny_thick(critic_clip="joint")
    torch.manual_seed(11)
    sep = ac_sep.train_step(wm, posts)
    torch.manual_seed(11)
    joint = ac.train_step(wm, posts)
    both = math.hypot(sep["ac/critic_grad_norm"], sep["ac/long_critic_grad_norm"])
    assert joint["ac/critic_grad_norm"] == joint["ac/long_critic_grad_norm"] == pytest.approx(both, rel=1e-5)
    assert joint["ac/critic_loss"] == pytest.approx(sep["ac/critic_loss"], rel=1e-6)


# ------------------------------------------------------------------------------ actor's std
@pytest.mark.parametrize("init_std, want", [(0.0, 2 * sig(0.0) + 0.1), (2.0, 2 * sig(1.0) + 0.1)])
def test_trunc_normal_std_is_dreamerv2s(init_std, want):
    actor = Actor(4, 2, "trunc_normal", 1, 8, 0.1, init_std)
    dist = actor.dist_from(torch.zeros(1, 4))                           # raw output 0: mean 0, s = 0
    torch.testing.assert_close(dist.std, torch.full((1, 2), want))
    assert abs(2 * sig(0.0) + 0.1 - 1.1) < 1e-9                        # DreamerV2: 1.1 at s = 0


# ------------------------------------------------------------------------------ saved configs
def test_a_config_saved_before_these_fields_loads_as_it_was_trained():
    saved = ThickConfig().to_dict()
    for section in saved.values():
        if isinstance(section, dict):
            for key in ("gru", "init", "adam_eps_convention", "window_is_first", "critic_clip", "actor_init_std",
                        "pretrain"):
                section.pop(key, None)
    cfg = config_from_saved(saved)
    assert (cfg.gru, cfg.init, cfg.adam_eps_convention, cfg.window_is_first, cfg.critic_clip, cfg.actor_init_std,
            cfg.pretrain) == ("torch", "torch", "torch", False, "separate", 2.0, 0)
    new = ThickConfig()
    assert (new.gru, new.init, new.adam_eps_convention, new.window_is_first, new.critic_clip, new.actor_init_std,
            new.pretrain, new.prefill) == ("release", "tf", "tf", True, "joint", 0.0, 1, 10000)
    assert {k: LEGACY_DEFAULTS[k] for k in ("gru", "init")} == {"gru": "torch", "init": "torch"}
