"""``thick bench floor``: how close a full agent update comes to the machine's FLOP floor.

Per preset and algorithm: the FLOPs of one full update (``agent.train()``: world model, both
levels for THICK, and actor-critic, forward and backward) counted by torch's
``FlopCounterMode``; the machine's fp32 matmul peak (best of a few timed square ``torch.mm``,
TF32 off); seconds per update (median of ``updates`` timed updates after one warm-up each, the
agents alternating in one process so that machine noise hits all of them); and

    x_floor = s_per_update / (gflop / peak_gflops)

i.e. how many times the time a perfect fp32 matmul machine would need. Agents are built and
their replay filled as ``update_bench`` does (a prefill of one step, then ``learn(seq_len + 1)``).

``x_floor`` is then split in two (``kernel_floor``): ``kernel_s``, the update's own matmuls and
convolutions replayed alone at their shapes, and

    x_floor = kernel_x_floor * x_kernels,   kernel_x_floor = kernel_s / floor_s,   x_kernels = s_per_update / kernel_s

``kernel_x_floor`` is what the kernels lose at these shapes against the square-mm peak (only
other shapes, i.e. another model, can win it back); ``x_kernels`` is the time outside them.
"""
from __future__ import annotations

import statistics
import time

import torch

from thick_agents.benchmarks.kernel_floor import record_kernels, time_kernels
from thick_agents.benchmarks.timing import sync
from thick_agents.benchmarks.update_bench import ready_agents

PEAK_SIZES = (1024, 2048, 3072)
PEAK_REPEATS = 5


def _sig(x: float, digits: int = 4) -> float:
    """``x`` rounded to ``digits`` significant digits."""
    return float(f"{x:.{digits}g}")


def matmul_peak_gflops(device: torch.device | str = "cpu", sizes=PEAK_SIZES, repeats: int = PEAK_REPEATS) -> float:
    """The best fp32 ``torch.mm`` rate in GFLOP/s over square sizes ``sizes`` (TF32 off)."""
    device = torch.device(device)
    tf32 = torch.backends.cuda.matmul.allow_tf32
    torch.backends.cuda.matmul.allow_tf32 = False
    best = 0.0
    try:
        for n in sizes:
            gen = torch.Generator(device="cpu").manual_seed(n)
            a = torch.randn(n, n, generator=gen).to(device)
            b = torch.randn(n, n, generator=gen).to(device)
            out = torch.empty(n, n, device=device)
            torch.mm(a, b, out=out)                                  # warm-up
            sync(device)
            for _ in range(repeats):
                start = time.perf_counter()
                torch.mm(a, b, out=out)
                sync(device)
                best = max(best, 2.0 * n ** 3 / (time.perf_counter() - start) / 1e9)
            del a, b, out
    finally:
        torch.backends.cuda.matmul.allow_tf32 = tf32
    return best


def update_flops(agent) -> int:
    """FLOPs of one full update ``agent.train()`` (which it runs), counted on the plain
    transposed convolutions: the decoder's sub-pixel form (``nn/conv.py``) also multiplies the
    zero border it pads with (up to 2x that layer's FLOPs), work the maths does not need, which
    would lower ``x_floor`` without making anything faster."""
    from torch.utils.flop_counter import FlopCounterMode

    from thick_agents.nn.conv import plain_deconvolutions

    counter = FlopCounterMode(display=False)
    with counter, plain_deconvolutions():
        agent.train()
    return counter.get_total_flops()


def _timed_update(agent, device: torch.device) -> float:
    sync(device)
    start = time.perf_counter()
    agent.train()
    sync(device)
    return time.perf_counter() - start


def run(presets=("cpu-small",), algos=("dreamer", "thick-dreamer"), device="auto", updates=5,
        env_id="thick/KeyRoom-Fixed-S5-v0", seed=0, overrides=None) -> dict:
    """See the module docstring. Returns ``{"peak_gflops": P, "results": [{"preset", "algo",
    "gflop", "s_per_update", "x_floor", ...}], "thick_over_flat_s": {preset: r},
    "thick_over_flat_flops": {preset: r}}`` (the ratios only where both algorithms ran)."""
    presets, algos = list(presets), list(algos)
    if updates < 1:
        raise ValueError(f"updates must be >= 1, got {updates}")
    peak, peak_device = None, None
    rows = []
    for preset in presets:
        agents = ready_agents(algos, env_id, preset, seed, device, overrides)
        dev = torch.device(next(iter(agents.values())).device)
        if peak is None or dev != peak_device:
            peak, peak_device = _sig(matmul_peak_gflops(dev)), dev
        flops = {algo: update_flops(agent) for algo, agent in agents.items()}
        for agent in agents.values():                                     # warm-up
            _timed_update(agent, dev)
        kernels = {algo: time_kernels(record_kernels(agent.train), device=dev) for algo, agent in agents.items()}
        times = {algo: [] for algo in algos}
        for _ in range(updates):
            for algo, agent in agents.items():
                times[algo].append(_timed_update(agent, dev))
        for algo, agent in agents.items():
            # x_floor from the reported (rounded) figures, so that they agree with each other
            gflop, s = _sig(flops[algo] / 1e9), _sig(statistics.median(times[algo]))
            floor_s, kernel_s = gflop / peak, _sig(kernels[algo]["kernel_s"])
            rows.append({"preset": preset, "algo": algo, "gflop": gflop, "s_per_update": s,
                         "x_floor": _sig(s / floor_s, 3) if floor_s > 0 else None, "floor_s": _sig(floor_s),
                         "kernel_s": kernel_s, "kernel_x_floor": _sig(kernel_s / floor_s, 3) if floor_s > 0 else None,
                         "x_kernels": _sig(s / kernel_s, 3) if kernel_s > 0 else None,
                         "kernel_by_op": {op: _sig(v) for op, v in kernels[algo]["by_op"].items()},
                         "device": str(dev), "threads": torch.get_num_threads(), "env": env_id,
                         "updates": updates})
            agent.env.close()
    out = {"peak_gflops": peak, "results": rows}
    by = {(r["preset"], r["algo"]): r for r in rows}
    both = [p for p in presets if (p, "dreamer") in by and (p, "thick-dreamer") in by]
    if both:
        ratio = lambda p, k: _sig(by[(p, "thick-dreamer")][k] / by[(p, "dreamer")][k], 3)  # noqa: E731
        out["thick_over_flat_s"] = {p: ratio(p, "s_per_update") for p in both}
        out["thick_over_flat_flops"] = {p: ratio(p, "gflop") for p in both}
    return out
