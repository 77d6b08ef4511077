"""One full update (``agent.train()`` on a fixed batch) is pinned: losses, every logged metric and
the gradients each optimiser steps with, for DreamerV2 and ThickDreamer at cpu-small (both levels
of the world model, actor, critic and, for THICK, the long-horizon critic). Performance work on
the update (fewer synchronisations, fused or compiled kernels) must leave these unchanged.

The constants below were recorded from the code before the sync-removal change (git commit
df0c964, CPU, torch 2.13) with ``python tests/test_update_equivalence.py``. ThickDreamer runs with
``long_critic_input="precise"``, the long-horizon critic's input of that code, and the linear
gate with its dual step (``config.LINEAR_GATE``). The defaults ``coarse_prior``
and the one-hidden-layer gate came later: changes of the method, not of its speed. So did the
release's layers (its GRU cell, Glorot initialisation, Keras' Adam epsilon, the window's first
step, the critics' joint clip, the actor's std offset, the pretrain update): every run here pins
those fields to the values of the recorded code (``PRE_RELEASE_LAYERS``, their ``LEGACY_DEFAULTS``);
tests/test_release_layers.py checks each of them by hand. Both THICK entries also pin the high
level of the code they were recorded on (``config.SHARED_HIGH_LEVEL``: F one 3 x 256 trunk with
linear outputs, a unit-variance Δτ, the mean over valid rows); the release's heads, Δτ head and
loss average, cpu-small's defaults since, also changed the method
(tests/test_high_level_release.py checks them by hand).
"""
import math

import numpy as np
import pytest
import torch

from thick_agents import DreamerV2, ThickDreamer
from thick_agents.config import LEGACY_DEFAULTS, LINEAR_GATE, SHARED_HIGH_LEVEL

ENV = "thick/Corridor-v0"
RTOL = 1e-5
# the fields of the release's layers, at the values of the code the constants were recorded from
PRE_RELEASE_LAYERS = {k: LEGACY_DEFAULTS[k] for k in ("gru", "init", "adam_eps_convention", "window_is_first",
                                                      "critic_clip", "actor_init_std", "pretrain")}


def fixed_batch(agent, seed: int = 0) -> dict:
    """A replay batch of the preset's shape ``(B, T)`` with an episode boundary (a terminal step,
    then a new episode) in every sequence."""
    cfg, A = agent.cfg, agent.world_model.action_dim
    B, T, S = cfg.batch_size, cfg.seq_len, cfg.image_size
    rng = np.random.default_rng(seed)
    action = np.eye(A, dtype=np.float32)[rng.integers(0, A, (B, T))]
    first = np.zeros((B, T), bool)
    terminal = np.zeros((B, T), bool)
    first[:, 0] = True
    cut = rng.integers(5, T - 5, B)
    first[np.arange(B), cut] = True
    terminal[np.arange(B), cut - 1] = True
    action[first] = 0.0
    reward = np.where(rng.random((B, T)) < 0.1, 1.0, 0.0).astype(np.float32)
    reward[first] = 0.0
    image = rng.integers(0, 256, (B, T, S, S, 3), dtype=np.uint8)
    return {"image": image, "action": action, "reward": reward, "is_first": first, "is_terminal": terminal}


def _optimisers(agent) -> dict:
    wm, ac = agent.world_model, agent.actor_critic
    opts = {"wm_low": wm.opt_low, "wm_high": wm.opt_high, "actor": ac.actor_opt, "critic": ac.critic_opt,
            "long_critic": ac.long_critic_opt}
    return {k: v for k, v in opts.items() if v is not None}


def fingerprint(cls, seed: int = 0, defaults: bool = False) -> dict[str, float]:
    """Every metric of one update on ``fixed_batch`` and, per optimiser and parameter group
    (``world_model.encoder``, ``world_model.rssm``, ...), the sum of |grad| it steps with.
    ``defaults``: cpu-small as it is (THICK: its one-hidden-layer gate, the coarse-prior input of
    v_χ) instead of the settings of the code the first constants were recorded from; THICK's high
    level as recorded (``SHARED_HIGH_LEVEL``) and the layers as recorded (``PRE_RELEASE_LAYERS``)
    either way."""
    pinned = {}
    if cls is ThickDreamer:
        pinned = {**SHARED_HIGH_LEVEL} if defaults else {"long_critic_input": "precise", **LINEAR_GATE,
                                                         **SHARED_HIGH_LEVEL}
    agent = cls(ENV, preset="cpu-small", seed=seed, **pinned, **PRE_RELEASE_LAYERS)
    names = {id(p): n for n, p in agent.policy.named_parameters()}
    out: dict[str, float] = {}

    def hook(key):
        def record(opt, args, kwargs):
            for group in opt.param_groups:
                for p in group["params"]:
                    if p.grad is not None:
                        name = "grad/" + key + "/" + ".".join(names[id(p)].split(".")[:2])
                        out[name] = out.get(name, 0.0) + float(p.grad.abs().sum(dtype=torch.float64))
        return record

    handles = [opt.register_step_pre_hook(hook(k)) for k, opt in _optimisers(agent).items()]
    batch = fixed_batch(agent, seed)
    agent.replay.sample = lambda: batch                      # train() draws this batch
    torch.manual_seed(seed)
    metrics = agent.train()
    for h in handles:
        h.remove()
    agent.env.close()
    assert all(isinstance(v, float) for v in metrics.values()), "train() metrics must be python floats"
    return {**metrics, **out}


# recorded from the code before the sync-removal change (git commit df0c964); see the docstring
EXPECTED = {
    "dreamer": {
        "wm/pred_image": 132.43393,
        "wm/pred_reward": 0.022181207,
        "wm/pred_discount": 0.6793797,
        "wm/kl_precise": 0.05930632,
        "wm/pred": 133.1355,
        "wm/kl": 0.05930632,
        "wm/loss": 133.19481,
        "wm/grad_norm": 83.320312,
        "ac/actor_grad_norm": 0.0013356918,
        "ac/critic_grad_norm": 0.064098582,
        "ac/critic": -0.09568812,
        "ac/critic_loss": 0.0052929008,
        "ac/actor_loss": 0.029945578,
        "ac/actor_ent": 0.69085687,
        "ac/v_lambda": 0.10005409,
        "ac/target": 0.10005409,
        "ac/critic_slow": -0.095710516,
        "ac/imag_reward": 0.059079982,
        "ac/imag_discount": 0.53972507,
        "ac/updates": 1,
        "grad/wm_low/world_model.encoder": 1.3483289,
        "grad/wm_low/world_model.rssm": 30.383578,
        "grad/wm_low/world_model.heads": 1102.1996,
        "grad/actor/actor_critic.actor": 0.14462174,
        "grad/critic/actor_critic.critic": 4.7148284,
    },
    "thick-dreamer": {
        "wm/pred_image": 135.9957,
        "wm/pred_reward": 0.022356482,
        "wm/pred_discount": 0.71011144,
        "wm/kl_precise": 0.05830821,
        "wm/pred_coarse_image": 134.93852,
        "wm/pred_coarse_reward": 0.023079414,
        "wm/pred_coarse_discount": 0.64182436,
        "wm/kl_coarse": 0.083273605,
        "wm/sparsity": 3.9675,
        "wm/pred": 272.3316,
        "wm/kl": 0.14158182,
        "wm/loss": 272.47318,
        "wm/change_rate": 0.99869794,
        "wm/gate_mean": 0.060110036,
        "wm/sparsity_scale": 0,
        "wm/grad_norm": 162.48811,
        "hl/grad_norm": 1.5313309,
        "hl/state": 44.383911,
        "hl/action": 0.6932323,
        "hl/time": 0.48121777,
        "hl/reward": 0.00072942086,
        "hl/kl": 0.0019809878,
        "hl/loss": 45.561069,
        "hl/valid_frac": 0.95999998,
        "hl/mean_delta": 1.0013021,
        "ac/delta_mean": 1,
        "ac/long_value_slow": -0.0059554125,
        "ac/hl_reward_gamma": 0.025669865,
        "ac/v_long": 0.061459981,
        "ac/actor_grad_norm": 0.0013396913,
        "ac/critic_grad_norm": 0.043040697,
        "ac/critic": -0.029818352,
        "ac/critic_loss": 0.0027059931,
        "ac/long_critic_grad_norm": 0.0373579,
        "ac/long_critic": -0.0074154199,
        "ac/long_critic_loss": 0.0021316167,
        "ac/actor_loss": 0.020569064,
        "ac/actor_ent": 0.69150442,
        "ac/v_lambda": 0.10781563,
        "ac/target": 0.10318007,
        "ac/critic_slow": -0.02978038,
        "ac/imag_reward": 0.060563155,
        "ac/imag_discount": 0.52353144,
        "ac/updates": 1,
        "grad/wm_low/world_model.encoder": 1.4177197,
        "grad/wm_low/world_model.rssm": 29.95946,
        "grad/wm_low/world_model.heads": 732.50376,
        "grad/wm_low/world_model.coarse_heads": 793.9909,
        "grad/wm_high/world_model.high_level": 277.35273,
        "grad/actor/actor_critic.actor": 0.12963625,
        "grad/critic/actor_critic.critic": 3.0503119,
        "grad/long_critic/actor_critic.long_critic": 2.3644921,
    },
    # cpu-small's own THICK settings (but its high level as SHARED_HIGH_LEVEL), recorded from the
    # code that added this entry
    "thick-dreamer-defaults": {
        "wm/pred_image": 131.43692,
        "wm/pred_reward": 0.025418658,
        "wm/pred_discount": 0.73225904,
        "wm/kl_precise": 0.055738997,
        "wm/pred_coarse_image": 130.82585,
        "wm/pred_coarse_reward": 0.033293568,
        "wm/pred_coarse_discount": 0.6745128,
        "wm/kl_coarse": 0.074759997,
        "wm/sparsity": 4.6975002,
        "wm/pred": 263.72827,
        "wm/kl": 0.13049899,
        "wm/loss": 263.85876,
        "wm/change_rate": 0.99869794,
        "wm/gate_mean": 0.060441777,
        "wm/sparsity_scale": 0,
        "wm/grad_norm": 82.638199,
        "hl/grad_norm": 1.4760857,
        "hl/state": 44.377087,
        "hl/action": 0.69265932,
        "hl/time": 0.44486031,
        "hl/reward": 0.0014625696,
        "hl/kl": 0.0020129757,
        "hl/loss": 45.518078,
        "hl/valid_frac": 0.95999998,
        "hl/mean_delta": 1.0013021,
        "ac/delta_mean": 1,
        "ac/long_value_slow": 0.10146376,
        "ac/hl_reward_gamma": 0.048414428,
        "ac/v_long": 0.038286701,
        "ac/actor_grad_norm": 0.001109531,
        "ac/critic_grad_norm": 0.020568868,
        "ac/critic": -0.052803874,
        "ac/critic_loss": 0.0008471699,
        "ac/long_critic_grad_norm": 0.021093749,
        "ac/long_critic": 0.10147256,
        "ac/long_critic_loss": 0.00093988457,
        "ac/actor_loss": 0.0099406103,
        "ac/actor_ent": 0.69238323,
        "ac/v_lambda": 0.016732926,
        "ac/target": 0.018888306,
        "ac/critic_slow": -0.052756738,
        "ac/imag_reward": 0.01235055,
        "ac/imag_discount": 0.51285684,
        "ac/updates": 1,
        "grad/wm_low/world_model.encoder": 2.0729308,
        "grad/wm_low/world_model.rssm": 44.622931,
        "grad/wm_low/world_model.heads": 929.4611,
        "grad/wm_low/world_model.coarse_heads": 883.47778,
        "grad/wm_high/world_model.high_level": 273.61312,
        "grad/actor/actor_critic.actor": 0.099669191,
        "grad/critic/actor_critic.critic": 1.5357069,
        "grad/long_critic/actor_critic.long_critic": 1.2490806,
    },
}


@pytest.mark.parametrize("algo", ["dreamer", "thick-dreamer", "thick-dreamer-defaults"])
def test_one_update_is_pinned(algo):
    got = fingerprint(DreamerV2 if algo == "dreamer" else ThickDreamer, defaults=algo.endswith("defaults"))
    want = EXPECTED[algo]
    assert set(got) == set(want), (sorted(set(got) - set(want)), sorted(set(want) - set(got)))
    bad = {k: (got[k], v) for k, v in want.items() if not math.isclose(got[k], v, rel_tol=RTOL, abs_tol=1e-8)}
    assert not bad, bad


def test_floor_bench_shape_and_arithmetic():
    from thick_agents.benchmarks.floor_bench import run

    tiny = dict(batch_size=2, seq_len=8, cnn_depth=4, deter_dim=16, hidden_dim=16, stoch_categoricals=4,
                stoch_classes=4, context_dim=4, head_units=16, head_layers=1, hl_ap_units=16, hl_ap_layers=1,
                hl_f_units=16, hl_f_layers=1, actor_units=16, actor_layers=1, critic_units=16, critic_layers=1,
                lh_critic_units=16, lh_critic_layers=1, imag_horizon=3, train_every=100)
    res = run(presets=("cpu-small",), algos=("dreamer", "thick-dreamer"), updates=1, env_id=ENV, overrides=tiny)
    assert set(res) >= {"peak_gflops", "results"} and res["peak_gflops"] > 0
    rows = {r["algo"]: r for r in res["results"]}
    assert set(rows) == {"dreamer", "thick-dreamer"}
    for r in rows.values():
        assert {"preset", "algo", "gflop", "s_per_update", "x_floor"} <= set(r) and r["preset"] == "cpu-small"
        assert r["gflop"] > 0 and r["s_per_update"] > 0
        assert math.isclose(r["x_floor"], r["s_per_update"] / (r["gflop"] / res["peak_gflops"]), rel_tol=1e-2)
        # x_floor split into the kernels' own loss and the time outside them
        assert r["kernel_s"] > 0 and {"addmm", "convolution", "convolution_backward"} <= set(r["kernel_by_op"])
        assert math.isclose(r["kernel_x_floor"] * r["x_kernels"], r["x_floor"], rel_tol=2e-2)
        assert math.isclose(sum(r["kernel_by_op"].values()), r["kernel_s"], rel_tol=1e-2)
    assert rows["thick-dreamer"]["gflop"] > rows["dreamer"]["gflop"]
    assert set(res["thick_over_flat_flops"]) == {"cpu-small"}


if __name__ == "__main__":   # prints the fingerprints in the form of EXPECTED
    for algo, cls in (("dreamer", DreamerV2), ("thick-dreamer", ThickDreamer), ("thick-dreamer-defaults", ThickDreamer)):
        fp = fingerprint(cls, defaults=algo.endswith("defaults"))
        print(f'    "{algo}": {{')
        for k, v in fp.items():
            print(f"        \"{k}\": {v:.8g},")
        print("    },")
