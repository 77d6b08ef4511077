"""What the preset fields that follow the authors' release change (they make contexts form at CPU budgets):
the sparsity convention, the cell input shared with the GRU, the deeper coarse prior, decoupled
weight decay, tanh reward squashing, gate noise in imagination and acting, and the surrogate
gate gradient and adaptive β (``sparsity_scale: auto``, beyond the paper)."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from test_world_model import random_batch, tiny
from thick_agents.config import LEGACY_DEFAULTS, ThickConfig, config_from_saved, load_preset
from thick_agents.nn.optim import adam
from thick_agents.world_model import ThickWorldModel
from thick_agents.world_model.gatel0rd import (AdaptiveSparsity, GateL0RDCell, change_rate, retanh,
                                               retanh_surrogate, sparsity_weight)


# ------------------------------------------------------------------------- sparsity convention
def _loss(cfg: ThickConfig, batch) -> tuple[float, torch.Tensor]:
    torch.manual_seed(0)
    wm = ThickWorldModel(cfg, action_dim=3)
    loss, _, posts = wm.low_level_loss(wm.to_tensors(batch))
    return float(loss.detach()), posts["gate"].detach()


@pytest.mark.parametrize("convention, beta, weight", [("release", 10.0, (10.0 + 1.0) / 4), ("eq30", 10.0, 10.0),
                                                      ("release", 0.0, 1.0 / 4), ("eq30", 0.0, 0.0)])
def test_sparsity_term_matches_hand_computed_weight(convention, beta, weight):
    """Eq. 9's sparsity term = w · mean_{B,T} Σ_units Θ(Λ): w = (β + 1) / C for the release's
    mean over units counted twice (ctxt_sparsity + gate_activity), w = β for Eq. 30 literally."""
    batch = random_batch(np.random.default_rng(0), B=3, T=6)
    kw = dict(gate_noise=0.0, reward_transform="identity")
    base, gate = _loss(tiny(sparsity_scale=0.0, sparsity_convention="eq30", **kw), batch)
    loss, gate2 = _loss(tiny(sparsity_scale=beta, sparsity_convention=convention, **kw), batch)
    assert torch.equal(gate, gate2)
    open_per_step = float((gate > 0).sum()) / (3 * 6)            # hand count: mean_{B,T} Σ_C Θ(Λ)
    assert open_per_step > 0
    assert loss - base == pytest.approx(weight * open_per_step, rel=1e-4, abs=1e-5)
    assert sparsity_weight(beta, 4, convention) == pytest.approx(weight)


def test_table1_betas_keep_their_release_meaning():
    """Per unit-step weight of the presets: (β + 1) / 16 for the paper-size presets (C = 16)."""
    for name, beta in (("minihack", 10.0), ("pinpad", 1.0), ("multiworld", 25.0)):
        cfg = load_preset(name)
        assert (cfg.sparsity_convention, cfg.sparsity_scale, cfg.context_dim) == ("release", beta, 16)
        assert sparsity_weight(cfg.sparsity_scale, cfg.context_dim, cfg.sparsity_convention) / cfg.context_dim \
            == pytest.approx((beta + 1) / 16 / 16)


# ------------------------------------------------------------------------- gates that reopen
def test_surrogate_gate_has_retanh_values_and_tanh_gradient():
    x = torch.tensor([-1.0, -0.2, 0.5], requires_grad=True)
    y = retanh_surrogate(x)
    assert torch.equal(y.detach(), retanh(x.detach()))
    y.sum().backward()
    torch.testing.assert_close(x.grad, 1 - torch.tanh(x.detach()) ** 2)
    x2 = x.detach().clone().requires_grad_(True)
    retanh(x2).sum().backward()
    assert x2.grad[:2].tolist() == [0.0, 0.0]                 # exact ReTanh: shut gates learn nothing


def test_shut_gate_gets_task_gradient_only_with_surrogate():
    torch.manual_seed(0)
    for grad, expect in (("exact", False), ("surrogate", True)):
        cell = GateL0RDCell(3, 2, gate_noise=0.0, layers=0, units=128, noise_always=False, gate_grad=grad)
        with torch.no_grad():
            cell.gate.net[-1].bias.fill_(-5.0)                      # every gate shut
        c, lam = cell(torch.randn(4, 3), torch.zeros(4, 2))
        assert (lam == 0).all()
        (c - 1.0).pow(2).sum().backward()                         # a task loss that wants c to move
        got = cell.gate.net[-1].bias.grad.abs().sum() > 0
        assert bool(got) == expect, grad


def test_coarse_image_grad_c_removes_only_the_direct_path_into_c():
    """coarse_image_grad_c false: the loss is unchanged, and the coarse image term no longer
    reaches c_t through c_t's place in o^c's decoder input (Eq. 8). ``posts["c"]`` feeds only
    the heads, so its gradient is that direct path alone; the path through z_t, whose posterior
    reads c_t inside the scan (Eq. 4), is left as it is."""
    model = ThickWorldModel(tiny(), action_dim=3)
    data = model.to_tensors(random_batch(np.random.default_rng(0)))
    C = model.rssm.C
    seen = {}
    model.coarse_heads.decoder.register_forward_pre_hook(lambda m, args: seen.__setitem__("x", args[0]))
    out = {}
    for flag in (True, False):
        model.cfg.world_model.coarse_image_grad_c = flag
        torch.manual_seed(0)
        loss, logged, posts = model.low_level_loss(data)
        term = logged["wm/pred_coarse_image"]
        g_c, g_x = torch.autograd.grad(term, [posts["c"], seen["x"]], allow_unused=True, retain_graph=True)
        cell_grad = torch.autograd.grad(term, model.rssm.cell.proposal.net[-1].weight)[0]
        out[flag] = (loss.detach(), g_c, g_x, cell_grad)
    assert torch.equal(out[True][0], out[False][0])                     # same forward values
    direct = out[True][2][..., :C]                                        # d term / d c at the decoder input
    assert direct.abs().sum() > 0
    torch.testing.assert_close(out[True][1], direct)
    assert out[False][1] is None                                          # no direct path left
    assert out[False][3].abs().sum() > 0                                  # c's cell still learns via z_t
    assert not torch.allclose(out[True][3], out[False][3])
    assert load_preset("minihack").world_model.coarse_image_grad_c      # the release's behaviour


def test_adaptive_beta_dual_steps_by_hand():
    """β = β⁺ - β⁻; each log takes ±lr · clip((rate - target) / target, -1, 1) per update."""
    s = AdaptiveSparsity(target=0.1, init=2.0, lr=0.05)
    assert s.beta.item() == 0.0
    s.update(torch.tensor(0.3))                     # (0.3 - 0.1) / 0.1 = 2, clipped to 1
    assert s.beta.item() == pytest.approx(2.0 * (math.exp(0.05) - math.exp(-0.05)))
    s.update(torch.tensor(0.15))                    # +0.5
    assert s.beta.item() == pytest.approx(2.0 * (math.exp(0.075) - math.exp(-0.075)))
    for _ in range(3):
        s.update(torch.tensor(0.0))                 # -1: lowered as fast as raised, then negative
    assert s.beta.item() == pytest.approx(2.0 * (math.exp(-0.075) - math.exp(0.075)))
    for _ in range(1000):
        s.update(torch.tensor(0.0))
    assert s.beta.item() == pytest.approx(1e-3 - 1e3)   # bounds of both logs
    with pytest.raises(ValueError, match="target_change_rate"):
        AdaptiveSparsity(target=0.0, init=1.0, lr=0.003)


def test_adaptive_beta_proportional_term_by_hand():
    """sparsity_kp > 0: p = kp · min(ē, 0) with ē the average error; β = e^(I⁺ + p) - e^(I⁻ - p)."""
    s = AdaptiveSparsity(target=0.1, init=2.0, lr=0.05, kp=2.0, ema=0.5)
    s.update(torch.tensor(0.3))                     # e = +1: integral +0.05, ē = 0.5, no shift above
    assert s.beta.item() == pytest.approx(2.0 * (math.exp(0.05) - math.exp(-0.05)), rel=1e-5)
    s.update(torch.tensor(0.05))                    # e = -0.5: integral 0.025, ē = 0.5 + 0.5 (-1) = 0
    assert s.beta.item() == pytest.approx(2.0 * (math.exp(0.025) - math.exp(-0.025)), rel=1e-5)
    s.update(torch.tensor(0.05))                    # integral 0.0, ē = -0.25, p = -0.5
    assert s.beta.item() == pytest.approx(2.0 * (math.exp(-0.5) - math.exp(0.5)), rel=1e-5)
    assert AdaptiveSparsity(target=0.1, init=1.0, lr=0.003).state_dict().keys() == {"log_beta"}
    with pytest.raises(ValueError, match="sparsity_kp"):
        AdaptiveSparsity(target=0.1, init=1.0, lr=0.003, kp=-1.0)


def test_change_rate_leaves_out_episode_starts():
    gate = torch.zeros(2, 4, 3)
    gate[:, 0] = 1.0                                # every start "changes" (initialisation)
    gate[0, 2, 1] = 0.4
    first = torch.zeros(2, 4, dtype=torch.bool)
    first[:, 0] = True
    first[1, 3] = True
    gate[1, 3] = 1.0
    assert change_rate(gate, first).item() == pytest.approx(1 / 5)


def test_auto_mode_adapts_beta_logs_it_and_saves_it(tmp_path):
    from thick_agents.config import parse_overrides

    over = parse_overrides(["sparsity_scale=auto", "target_change_rate=0.05"])
    assert over == {"sparsity_scale": "auto", "target_change_rate": 0.05}
    cfg = tiny(**over, sparsity_init=1.0, sparsity_lr=0.1)
    wm = ThickWorldModel(cfg, action_dim=3)
    rng = np.random.default_rng(0)
    m = [wm.train_step(random_batch(rng)) for _ in range(3)]
    assert all("wm/sparsity_scale" in x and "wm/change_rate" in x for x in m)
    # fresh gates are open at most steps (rate >> 0.05): β⁺ rises and β⁻ falls by e^0.1 per update
    assert min(x["wm/change_rate"] for x in m) > 0.1
    beta = math.exp(0.3) - math.exp(-0.3)
    assert [x["wm/sparsity_scale"] for x in m] == pytest.approx([0.0, 2 * math.sinh(0.1), 2 * math.sinh(0.2)])
    assert wm.sparsity_scale().item() == pytest.approx(beta, rel=1e-5)
    wm.save(tmp_path / "wm.pt")
    assert ThickWorldModel.load(tmp_path / "wm.pt").sparsity_scale().item() == pytest.approx(beta, rel=1e-5)
    with pytest.raises(ValueError, match="sparsity_scale"):
        tiny(sparsity_scale="often")


def test_adaptive_beta_can_steer_the_noise_free_rate():
    """``sparsity_rate_gates: noise_free``: the dual step reads the rate of the gates without their
    noise on the same trajectory (what ``thick bench contexts`` scores), logged beside the noisy one."""
    rng = np.random.default_rng(0)
    batch = random_batch(rng)
    for noise in (0.0, 2.0):
        torch.manual_seed(0)
        wm = ThickWorldModel(tiny(sparsity_scale="auto", sparsity_rate_gates="noise_free", gate_noise=noise,
                                  sparsity_lr=0.1), action_dim=3)
        data = wm.to_tensors(batch)
        # the noise's draw fixed here, not by what the modules' init drew before it (the high level's
        # heads draw more since they became fields). A fresh gate opens almost everywhere (rate ~1),
        # so only some draws shut all C units of a step; seed 2 is one (seeds 0 and 1 are not)
        torch.manual_seed(2)
        _, logged, posts = wm.low_level_loss(data)
        assert "gate_noise_free" not in posts                         # popped: nothing downstream sees it
        noisy, clean = float(logged["wm/change_rate"]), float(logged["wm/change_rate_noise_free"])
        if noise == 0.0:
            assert clean == noisy                                     # no noise: the same gates
        else:
            assert clean != noisy                                     # std 2 noise flips many gates
        # the dual step reads the noise-free rate of its own update, not the noisy one
        seen = []
        wm.sparsity.update = lambda rate: seen.append(float(rate))
        m = wm.train_step(batch)
        assert seen == [pytest.approx(m["wm/change_rate_noise_free"])]
        if noise:
            assert m["wm/change_rate_noise_free"] != m["wm/change_rate"]
    default = ThickWorldModel(tiny(sparsity_scale="auto"), action_dim=3)
    assert "wm/change_rate_noise_free" not in default.low_level_loss(default.to_tensors(batch))[1]


# ------------------------------------------------------------------------- the release's C-RSSM
def test_gate_reads_the_embedding_shared_with_the_gru():
    torch.manual_seed(0)
    x = dict(action=torch.eye(3)[[0, 1]], c=torch.zeros(2, 4), z=torch.eye(4).expand(2, 4, 4))
    for mode, shared in (("embedding", True), ("raw", False)):
        wm = ThickWorldModel(tiny(gate_input=mode), action_dim=3)
        rssm = wm.rssm
        assert rssm.cell.gate.net[0].in_features == (32 if shared else 3 + 16) + 4
        _, gate = rssm.context_step(x["action"], x["c"], x["z"], noise=False)
        with torch.no_grad():
            rssm.gru_in.net[0].weight.add_(1.0)                   # perturb the GRU's input embedding
        _, gate2 = rssm.context_step(x["action"], x["c"], x["z"], noise=False)
        assert (not torch.equal(gate, gate2)) == shared, mode
        assert rssm.gru.input_size == 32 + (4 if shared else 0)   # the GRU reads [e, c_t] when shared


def test_coarse_prior_depth_and_skip_of_z_prev():
    deep = ThickWorldModel(tiny(coarse_prior_layers=3), action_dim=3).rssm
    lin = [m for m in deep.coarse_trunk.modules() if isinstance(m, torch.nn.Linear)]
    assert len(lin) == 4 and lin[-1].out_features == 32            # 3 hidden layers, then to deter_dim
    assert deep.coarse_prior_net.net[0].in_features == 16 + 32     # [z_{t-1}, trunk output]
    flat = ThickWorldModel(tiny(coarse_prior_layers=0), action_dim=3).rssm
    assert flat.coarse_trunk is None and flat.coarse_prior_net.net[0].in_features == 3 + 4 + 16
    a, c, z = torch.zeros(2, 3), torch.zeros(2, 4), torch.eye(4).expand(2, 4, 4)
    assert deep.coarse_prior(a, c, z).shape == (2, 4, 4)


@pytest.mark.parametrize("decoupled", [True, False])
def test_weight_decay_multiplies_weights_by_one_minus_wd(decoupled):
    w = torch.nn.Parameter(torch.full((3,), 2.0))
    opt = adam([w], lr=1e-3, eps=1e-5, weight_decay=1e-2, decoupled=decoupled)
    w.grad = torch.zeros(3)                         # no gradient: only the decay acts
    opt.step()
    factor = (1 - 1e-2) if decoupled else (1 - 1e-3 * 1e-2)
    torch.testing.assert_close(w.detach(), torch.full((3,), 2.0 * factor))


def test_world_model_optimisers_decay_as_configured():
    wm = ThickWorldModel(tiny(weight_decay=1e-6, lr=1e-4), action_dim=3)
    assert wm.opt_low.param_groups[0]["weight_decay"] == pytest.approx(1e-6 / 1e-4)
    wm2 = ThickWorldModel(tiny(weight_decay=1e-6, lr=1e-4, decoupled_weight_decay=False), action_dim=3)
    assert wm2.opt_low.param_groups[0]["weight_decay"] == pytest.approx(1e-6)


def test_reward_targets_squashed_with_tanh():
    batch = random_batch(np.random.default_rng(2))
    batch["reward"][0, :3] = [5.0, -2.0, 0.01]
    for mode, f in (("tanh", np.tanh), ("identity", lambda r: r)):
        wm = ThickWorldModel(tiny(reward_transform=mode), action_dim=3)
        np.testing.assert_allclose(wm.to_tensors(batch)["reward"].numpy(), f(batch["reward"]), rtol=1e-6)


def test_gate_noise_when_imagining_and_acting():
    torch.manual_seed(0)
    for always in (True, False):
        wm = ThickWorldModel(tiny(gate_noise=0.5, gate_noise_always=always), action_dim=3).eval()
        state = wm.rssm.initial(64)
        a = torch.zeros(64, 3)
        g1 = wm.rssm.img_step(state, a, sample=False)["gate"]        # eval mode, noise=None
        g2 = wm.rssm.img_step(state, a, sample=False)["gate"]
        assert (not torch.equal(g1, g2)) == always
        d1 = wm.rssm.img_step(state, a, sample=False, noise=False)["gate"]
        assert torch.equal(d1, wm.rssm.img_step(state, a, sample=False, noise=False)["gate"])


def test_saved_configs_without_the_new_fields_load_as_they_were():
    cfg = config_from_saved({"name": "old"})
    assert {k: getattr(cfg, k) for k in LEGACY_DEFAULTS} == LEGACY_DEFAULTS
    assert config_from_saved({"gate_input": "embedding"}).gate_input == "embedding"


def test_cpu_small_sets_beta_by_a_target_rate_paper_presets_keep_table1():
    cpu = load_preset("cpu-small")
    assert (cpu.sparsity_scale, cpu.target_change_rate, cpu.gate_grad) == ("auto", 0.1, "surrogate")
    assert cpu.adaptive_sparsity and ThickWorldModel(tiny(), action_dim=3).sparsity is not None
    for name in ("minihack", "pinpad", "multiworld"):
        cfg = load_preset(name)
        assert not cfg.adaptive_sparsity and cfg.gate_grad == "exact"
    fixed = ThickWorldModel(tiny(sparsity_scale=10.0), action_dim=3)
    assert fixed.sparsity is None and fixed.sparsity_scale() == 10.0
