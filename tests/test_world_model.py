"""Tests of the THICK world model: shapes, resets, sparsity, Alg. 2, learning, checkpoints."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from thick_agents.config import ThickConfig, available_presets, load_preset
from thick_agents.world_model import (ThickWorldModel, abstract_rollout, abstract_step_all, segment,
                                      sparsity_loss)
from thick_agents.world_model.segmentation import segment_reference

TINY = dict(context_dim=4, deter_dim=32, stoch_categoricals=4, stoch_classes=4, hidden_dim=32, cnn_depth=4,
            head_layers=1, head_units=32, hl_ap_layers=1, hl_ap_units=32, hl_f_layers=1, hl_f_units=32)


def tiny(**kw) -> ThickConfig:
    return load_preset("cpu-small", **{**TINY, **kw})


def random_batch(rng, B=3, T=6, S=32, A=3, discrete=True):
    act = np.eye(A, dtype=np.float32)[rng.integers(0, A, (B, T))] if discrete else rng.uniform(-1, 1, (B, T, A)).astype(np.float32)
    first = np.zeros((B, T), bool)
    first[:, 0] = True
    return dict(image=rng.integers(0, 256, (B, T, S, S, 3), dtype=np.uint8), action=act,
                reward=rng.normal(size=(B, T)).astype(np.float32), is_first=first,
                is_terminal=rng.random((B, T)) < 0.1)


# ------------------------------------------------------------------------------ presets
def test_presets_load_and_override():
    assert set(available_presets()) >= {"minihack", "pinpad", "multiworld", "cpu-small"}
    mh = load_preset("minihack")
    assert (mh.sparsity_scale, mh.hl_actions, mh.use_terminations, mh.predict_discount) == (10.0, 3, True, True)
    assert (mh.context_dim, mh.deter_dim, mh.stoch_categoricals, mh.hl_f_units) == (16, 256, 32, 1024)
    assert load_preset("pinpad").sparsity_scale == 1.0 and load_preset("pinpad").hl_actions == 5
    mw = load_preset("multiworld")
    assert (mw.sparsity_scale, mw.alpha_action, mw.alpha_time) == (25.0, 0.1, 0.1)
    pp = load_preset("pinpad")                         # the release's thick_pinpad scales (Table 1: 1)
    assert (pp.alpha_action, pp.alpha_time, pp.alpha_state, pp.alpha_reward) == (0.1, 0.1, 1.0, 1.0)
    # a config saved with the retired hl_action_loss field still loads
    from thick_agents.config import config_from_saved

    assert config_from_saved({**mw.to_dict(), "hl_action_loss": "nll"}) == mw
    assert load_preset("cpu-small", sparsity_scale=5.0).sparsity_scale == 5.0
    with pytest.raises(TypeError, match="sparsity_scale"):
        load_preset("cpu-small", sparsty_scale=5.0)
    with pytest.raises(KeyError, match="minihack"):
        load_preset("nethack")


# ------------------------------------------------------------------------ shapes / resets
@pytest.mark.parametrize("use_context", [True, False])
def test_observe_imagine_shapes(use_context):
    torch.manual_seed(0)
    cfg = tiny(use_context=use_context)
    wm = ThickWorldModel(cfg, action_dim=3)
    B, T = 3, 6
    posts, priors = wm.observe(random_batch(np.random.default_rng(0), B, T))
    C = cfg.context_dim if use_context else 0
    assert posts["c"].shape == (B, T, C) and posts["h"].shape == (B, T, cfg.deter_dim)
    assert posts["z"].shape == (B, T, 4, 4) and posts["logits"].shape == (B, T, 4, 4)
    assert priors["logits"].shape == (B, T, 4, 4)
    assert all(v.dtype == torch.float32 for v in posts.values())
    assert torch.all(posts["z"].detach().sum(-1) == 1) and set(posts["z"].detach().unique().tolist()) <= {0.0, 1.0}
    if use_context:
        assert posts["gate"].shape == (B, T, C) and priors["coarse_logits"].shape == (B, T, 4, 4)
        assert ((posts["gate"] >= 0) & (posts["gate"] <= 1)).all()
    else:
        assert "gate" not in posts and wm.high_level is None
    feat = wm.rssm.features(posts)
    assert feat.shape == (B, T, wm.rssm.feat_dim) == (B, T, C + cfg.deter_dim + 16)
    start = {k: v[:, -1] for k, v in posts.items()}
    imag = wm.rssm.imagine(torch.zeros(B, 5, 3), start)
    assert imag["z"].shape == (B, 5, 4, 4) and imag["h"].shape == (B, 5, cfg.deter_dim)
    one = wm.rssm.img_step(start, torch.zeros(B, 3))
    assert one["c"].shape == (B, C)


def test_is_first_resets_state():
    torch.manual_seed(0)
    wm = ThickWorldModel(tiny(), action_dim=3).eval()
    batch = random_batch(np.random.default_rng(1), B=2, T=8)
    k = 4
    batch["is_first"][:, k] = True
    with torch.no_grad():
        full, _ = wm.observe(batch, sample=False, noise=False)
        tail, _ = wm.observe({key: v[:, k:] for key, v in batch.items()}, sample=False, noise=False)
        # without the reset the state at k would carry the past: check it really differs
        batch["is_first"][:, k] = False
        carried, _ = wm.observe(batch, sample=False, noise=False)
    for key in ("c", "h", "logits"):
        torch.testing.assert_close(full[key][:, k:], tail[key], rtol=0, atol=1e-5)
    assert not torch.allclose(carried["h"][:, k], tail["h"][:, 0])


@pytest.mark.parametrize("use_context", [True, False])
def test_observe_equals_a_loop_of_filter_steps(use_context):
    """observe computes the priors p^h and p^c after the scan, batched over all steps; it must
    give what a loop of obs_step (a full prior step, then the posterior) gives: the same
    posterior samples (the random stream is kept), the same logits, resets included."""
    wm = ThickWorldModel(tiny(use_context=use_context), action_dim=3).train()
    batch = random_batch(np.random.default_rng(4), B=3, T=7)
    batch["is_first"][1, 3] = True
    data = wm.to_tensors(batch)
    embed = wm.encoder(data["image"].float() / 255.0 - 0.5)
    torch.manual_seed(5)
    posts, priors = wm.rssm.observe(embed, data["action"], data["is_first"])
    torch.manual_seed(5)
    state = wm.rssm.initial(3)
    loop_posts, loop_priors = [], []
    for t in range(7):
        state, prior = wm.rssm.obs_step(state, data["action"][:, t], embed[:, t], data["is_first"][:, t])
        loop_posts.append(state)
        loop_priors.append(prior)
    keys = ["c", "h", "z", "logits"] + (["gate", "coarse_logits"] if use_context else [])
    for key in keys:
        torch.testing.assert_close(posts[key], torch.stack([p[key] for p in loop_posts], 1), rtol=1e-5, atol=1e-6)
    for key in ["logits"] + (["coarse_logits", "gate"] if use_context else []):
        torch.testing.assert_close(priors[key], torch.stack([p[key] for p in loop_priors], 1), rtol=1e-5, atol=1e-6)
    assert "z" not in priors                         # no prior sample is drawn for an observed step


# ------------------------------------------------------------------------------ sparsity
def test_sparsity_gradient_reaches_gate_network():
    torch.manual_seed(0)
    wm = ThickWorldModel(tiny(), action_dim=3).train()
    posts, _ = wm.observe(random_batch(np.random.default_rng(2)))
    loss = sparsity_loss(posts["gate"]).mean()
    assert loss.item() > 0
    loss.backward()
    g = wm.rssm.cell.gate.net[0].weight.grad
    assert g is not None and g.abs().sum() > 0
    # Heaviside's straight-through gradient pushes the gate pre-activations (the last layer's output) down
    assert wm.rssm.cell.gate.net[-1].bias.grad.sum() > 0


def _constant_batch(rng, B=4, T=16):
    """Each sequence shows one fixed random colour whatever the actions: nothing ever changes."""
    col = rng.integers(0, 256, (B, 1, 1, 1, 3), dtype=np.uint8)
    img = np.broadcast_to(col, (B, T, 32, 32, 3)).copy()
    b = random_batch(rng, B, T)
    b["image"], b["reward"][:], b["is_terminal"][:] = img, 0.0, False
    return b


@pytest.mark.parametrize("beta, convention, expect_low", [(50.0, "release", True), (50.0, "eq30", True),
                                                         (0.0, "eq30", False)])
def test_sparsity_scale_controls_change_rate(beta, convention, expect_low):
    """60 updates at lr 1e-2 on a constant batch, three seeds: β^sparse = 50 shuts the gates, β = 0
    keeps most of them open. At this learning rate a seed can shut them without any sparsity
    pressure (seed 0 does with the release's layers, docs/results/release-fidelity.md), so β = 0 is
    judged on the seeds' mean."""
    first, late = [], []
    for seed in (0, 1, 2):
        torch.manual_seed(seed)
        rng = np.random.default_rng(3)
        wm = ThickWorldModel(tiny(sparsity_scale=beta, sparsity_convention=convention, lr=1e-2), action_dim=3)
        torch.manual_seed(seed)   # the training's draws, not shifted by how many the high level's init took
        rates = [wm.train_step(_constant_batch(rng, B=4, T=12))["wm/change_rate"] for _ in range(60)]
        first.append(rates[0])
        late.append(float(np.mean(rates[-5:])))
    if expect_low:
        assert max(late) < 0.05 < min(first), (first, late)
    else:
        assert np.mean(late) > 0.5, late


# ------------------------------------------------------------------------- Alg. 2
def test_segmentation_hand_computed_without_terminations():
    # t:        0  1  2  3  4  5  6  7
    changes = [0, 0, 1, 0, 0, 1, 0, 0]
    rewards = [1., 2., 4., 8., 16., 32., 64., 128.]
    g = 0.5
    s = segment(torch.tensor([changes]).bool(), torch.tensor([rewards], dtype=torch.float64), g)
    assert s.tau[0].tolist() == [2, 2, 5, 5, 5, 8, 8, 8]
    assert s.valid[0].tolist() == [True, True, True, True, True, False, False, False]
    assert s.delta[0, :5].tolist() == [2, 1, 3, 2, 1]
    assert s.target_idx[0, :5].tolist() == [1, 1, 4, 4, 4]
    # r^γ_{t:τ} = Σ_{δ=1}^{Δτ-1} γ^δ r_{t+δ}
    assert s.reward[0, :5].tolist() == [g * 2., 0., g * 8. + g ** 2 * 16., g * 16., 0.]


def test_segmentation_hand_computed_with_terminations_and_episode_starts():
    # t:         0  1  2  3  4  5  6  7  8
    changes = [0, 0, 0, 0, 0, 1, 0, 0, 0]
    terms = [0, 0, 1, 0, 0, 0, 0, 0, 0]
    firsts = [1, 0, 0, 1, 0, 0, 0, 1, 0]      # new episodes at 3 and 7 (7: truncated one before)
    rewards = [1., 1., 1., 1., 2., 4., 8., 16., 32.]
    g = 0.5
    mk = lambda x: torch.tensor([x]).bool()  # noqa: E731
    s = segment(mk(changes), torch.tensor([rewards], dtype=torch.float64), g, mk(terms), mk(firsts))
    # termination at 2 ends t=0,1; the change at 5 ends t=3,4; t=2 (terminal) waits into the next
    # episode and gets nothing; t=5,6 are cut by the episode start at 7; t=7,8 hit the window end
    assert s.valid[0].tolist() == [True, True, False, True, True, False, False, False, False]
    assert s.tau[0, [0, 1, 3, 4]].tolist() == [2, 2, 5, 5]
    assert s.delta[0, [0, 1, 3, 4]].tolist() == [2, 1, 2, 1]
    assert s.reward[0, [0, 1, 3, 4]].tolist() == [g * 1., 0., g * 2., 0.]
    # without terminations t=0..2 all wait for the change... that lies in the next episode: none
    s2 = segment(mk(changes), torch.tensor([rewards], dtype=torch.float64), g, None, mk(firsts))
    assert s2.valid[0].tolist() == [False, False, False, True, True, False, False, False, False]


def test_segmentation_matches_literal_alg2_on_random_sequences():
    gen = torch.Generator().manual_seed(0)
    B, T, g = 64, 20, 0.5
    changes = torch.rand(B, T, generator=gen) < 0.25
    terms = torch.rand(B, T, generator=gen) < 0.08
    firsts = torch.rand(B, T, generator=gen) < 0.08
    rewards = torch.randint(-4, 5, (B, T), generator=gen).double()
    for d, f in ((None, None), (terms, None), (terms, firsts), (None, firsts)):
        s = segment(changes, rewards, g, d, f)
        for b in range(B):
            ref = segment_reference(changes[b].tolist(), rewards[b].tolist(), g,
                                    None if d is None else d[b].tolist(), None if f is None else f[b].tolist())
            got = {t: (int(s.tau[b, t]), int(s.delta[b, t]), float(s.reward[b, t]))
                   for t in range(T) if s.valid[b, t]}
            assert got == ref


# --------------------------------------------------------------------------- high level
def test_high_level_gradients_stay_out_of_low_level():
    torch.manual_seed(0)
    wm = ThickWorldModel(tiny(), action_dim=3)
    data = wm.to_tensors(random_batch(np.random.default_rng(4), T=10))
    _, _, posts = wm.low_level_loss(data)
    loss, metrics, seg = wm.high_level_loss(data, posts)       # posts not detached on purpose
    loss.backward()
    low = [p for n, p in wm.named_parameters() if not n.startswith("high_level.")]
    assert all(p.grad is None for p in low)
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in wm.high_level.parameters())
    assert {"hl/state", "hl/action", "hl/time", "hl/reward", "hl/kl"} <= set(metrics)


def test_high_level_loss_scales_weigh_their_terms_only():
    """Eq. 31's alpha^Y: the PinPad preset's alpha_action = alpha_time = 0.1 scale exactly the
    action and time terms of the high-level loss (Eq. 18)."""
    torch.manual_seed(0)
    wm = ThickWorldModel(tiny(), action_dim=3)
    data = wm.to_tensors(random_batch(np.random.default_rng(4), T=10))
    _, _, posts = wm.low_level_loss(data)
    torch.manual_seed(1)
    full, m, _ = wm.high_level_loss(data, posts)
    wm.cfg = wm.cfg.replace(alpha_action=0.1, alpha_time=0.1)
    torch.manual_seed(1)
    scaled, m2, _ = wm.high_level_loss(data, posts)
    assert m2["hl/action"] == pytest.approx(m["hl/action"]) and m2["hl/time"] == pytest.approx(m["hl/time"])
    expected = float(full) - 0.9 * (m["hl/action"] + m["hl/time"])
    assert float(scaled) == pytest.approx(expected, rel=1e-5)
    assert m["hl/action"] > 0.1 and m["hl/time"] > 0.0   # the terms are there to be scaled


def test_train_step_metrics_and_continuous_actions():
    torch.manual_seed(0)
    wm = ThickWorldModel(tiny(), action_dim=2, discrete=False)  # continuous: Gaussian NLL for â (Table 1, MW)
    m = wm.train_step(random_batch(np.random.default_rng(5), A=2, discrete=False))
    for k in ("wm/pred_image", "wm/pred_reward", "wm/pred_discount", "wm/pred_coarse_image", "wm/kl_precise",
              "wm/kl_coarse", "wm/sparsity", "wm/change_rate", "hl/state", "hl/action", "hl/kl"):
        assert k in m and np.isfinite(m[k]), k
    assert all(isinstance(v, float) for v in m.values())


def test_abstract_predictions_batched_over_all_actions():
    torch.manual_seed(0)
    cfg = tiny(gate_noise_always=False)          # deterministic gates: two calls must agree
    wm = ThickWorldModel(cfg, action_dim=3).eval()
    posts, _ = wm.observe(random_batch(np.random.default_rng(6), B=5, T=4))
    c, z = posts["c"][:, -1].detach(), posts["z"][:, -1].detach()
    out = abstract_step_all(wm, c, z)
    nA = cfg.hl_actions
    assert out["c"].shape == (5, nA, cfg.context_dim) and out["z"].shape == (5, nA, 4, 4)
    assert out["a_before"].shape == (5, nA, 3) and out["delta"].shape == (5, nA)
    assert out["prior"].shape == (5, nA) and torch.allclose(out["prior"].sum(-1), torch.ones(5))
    assert out["reward"].shape == (5, nA) and out["discount"].shape == (5, nA)
    roll = abstract_rollout(wm, c, z, K=3, actions=torch.zeros(5, 3, dtype=torch.long))
    assert roll["c"].shape == (5, 3, cfg.context_dim) and roll["time"].shape == (5, 3)
    # the first roll-out step with Â = 0 equals the batched prediction for action 0
    torch.testing.assert_close(roll["c"][:, 0], out["c"][:, 0])
    assert abstract_rollout(wm, c, z, K=2)["A"].shape == (5, 2, nA)


# ------------------------------------------------------------------------ checkpoints
def test_save_load_round_trip_and_corrupt_files(tmp_path):
    torch.manual_seed(0)
    rng = np.random.default_rng(7)
    wm = ThickWorldModel(tiny(), action_dim=3)
    batch = random_batch(rng)
    wm.train_step(batch)
    path = tmp_path / "wm.pt"
    wm.save(path)
    assert isinstance(torch.load(path, weights_only=True), dict)
    wm2 = ThickWorldModel.load(path)
    wm.eval(), wm2.eval()
    with torch.no_grad():
        p1, q1 = wm.observe(batch, sample=False, noise=False)
        p2, q2 = wm2.observe(batch, sample=False, noise=False)
        img1 = wm.heads(wm.rssm.features(p1))["image"]
        img2 = wm2.heads(wm2.rssm.features(p2))["image"]
    for k in p1:
        assert torch.equal(p1[k], p2[k]), k
    assert torch.equal(img1, img2) and torch.equal(q1["coarse_logits"], q2["coarse_logits"])
    # training continues identically (optimiser state restored): the loss is computed before the
    # optimiser steps, so compare what the steps leave, weights and Adam's moments, after two of them
    for _ in range(2):
        torch.manual_seed(1)
        m1 = wm.train_step(batch)
        torch.manual_seed(1)
        m2 = wm2.train_step(batch)
    assert m1["wm/loss"] == pytest.approx(m2["wm/loss"], rel=1e-6)
    for (k, a), b in zip(wm.state_dict().items(), wm2.state_dict().values()):
        torch.testing.assert_close(a, b, atol=1e-6, rtol=0, msg=k)
    for opt, opt2 in ((wm.opt_low, wm2.opt_low), (wm.opt_high, wm2.opt_high)):
        for i, per_param in opt.state_dict()["state"].items():
            for key, value in per_param.items():
                torch.testing.assert_close(value, opt2.state_dict()["state"][i][key], atol=1e-6, rtol=0)

    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"\x00not a checkpoint" * 50)
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    foreign = tmp_path / "foreign.pt"
    torch.save({"weights": torch.zeros(3)}, foreign)
    for bad, msg in ((garbage, "not a readable"), (truncated, "not a readable"), (foreign, "not a THICK")):
        with pytest.raises(ValueError, match=msg):
            ThickWorldModel.load(bad)
    other = ThickWorldModel(tiny(deter_dim=16), action_dim=3)
    with pytest.raises(ValueError, match="do not fit"):
        other.load_checkpoint(path)


# ------------------------------------------------------------------------- image decoder
def _decode_plain(dec, feat):
    """ConvDecoder.forward with every layer as the plain nn module (no sub-pixel form)."""
    from thick_agents.nn.conv import ConvDecoder

    first = dec.net[0]
    k, cout = first.kernel_size[0], first.out_channels
    w = first.weight.permute(0, 2, 3, 1).reshape(dec.width, k * k * cout)
    x = torch.addmm(first.bias.repeat(k * k), dec.fc(feat), w).view(-1, k, k, cout).permute(0, 3, 1, 2)
    assert isinstance(dec, ConvDecoder)
    return dec.net[1:](x).permute(0, 2, 3, 1)


@pytest.mark.parametrize("size,depth", [(32, 4), (64, 4), (64, 16)])
def test_decoder_subpixel_path_equals_transposed_convolutions(size, depth):
    """The kernel-6 deconvolutions run as sub-pixel convolutions (nn/conv.py): same image, and the
    gradients of ConvTranspose2d itself, for every layer and the input."""
    from thick_agents.nn.conv import ConvDecoder, _subpixel

    torch.manual_seed(0)
    dec = ConvDecoder(24, depth, size)
    assert any(_subpixel(m) for m in dec.net)                # the fast path is taken
    feat = torch.randn(5, 24, requires_grad=True)
    target = torch.randn(5, size, size, 3)
    grads = []
    for fn in (dec, lambda f: _decode_plain(dec, f)):
        out = fn(feat)
        assert out.shape == (5, size, size, 3)
        loss = ((out - target) ** 2).sum()
        grads.append((out.detach(), torch.autograd.grad(loss, [feat, *dec.parameters()])))
    (fast, g_fast), (plain, g_plain) = grads
    from thick_agents.nn.conv import plain_deconvolutions

    with plain_deconvolutions():
        assert not any(_subpixel(m) for m in dec.net)
        torch.testing.assert_close(dec(feat).detach(), plain, rtol=0, atol=0)   # the same as the plain loop
    assert any(_subpixel(m) for m in dec.net)
    torch.testing.assert_close(fast, plain, rtol=1e-5, atol=1e-5)
    for a, b in zip(g_fast, g_plain):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5)
    dec.net[-1].bias.data += 1.0                             # the bias reaches every output pixel
    torch.testing.assert_close(dec(feat) - fast, torch.ones_like(fast), rtol=1e-5, atol=1e-5)
