"""The kernel floor of an update: its own matmuls and convolutions, timed alone at their shapes.

``x_floor`` (``floor_bench``) compares an update with a machine that runs every FLOP at the
peak of a large square ``torch.mm``. A model of 128-wide layers never sees that peak: a
(12000 x 128) @ (128 x 128) product or a 16-channel convolution runs far below it. This module
splits the gap in two:

- :func:`record_kernels` runs one update under a ``TorchDispatchMode`` and records every call
  of a FLOP-carrying op (those of ``torch.utils.flop_counter.flop_registry``: mm, addmm, bmm,
  convolution, convolution_backward, ...) by its signature: the op, each tensor argument's
  shape, strides and dtype, and the other arguments.
- :func:`time_kernels` replays each distinct signature alone on fresh random tensors of the
  same layout (median of ``repeats`` after a warm-up) and sums time x calls: ``kernel_s``, the
  time the update would take if nothing but its FLOP-carrying kernels ran, back to back, with
  warm caches.

Then ``kernel_s / floor_s`` is how far the kernels themselves are from the square-mm peak at
these shapes (no change outside the kernels can beat it without changing the maths), and
``s_per_update / kernel_s`` is everything else: elementwise ops, sampling, copies, Python.
"""
from __future__ import annotations

import statistics
import time
from collections import Counter

import torch
from torch.utils._python_dispatch import TorchDispatchMode
from torch.utils.flop_counter import flop_registry

from thick_agents.benchmarks.timing import sync


def _meta(x):
    """A hashable description of one argument: tensors by layout, containers element-wise."""
    if isinstance(x, torch.Tensor):
        return ("T", tuple(x.shape), tuple(x.stride()), x.dtype, x.device.type)
    if isinstance(x, (list, tuple)):
        return (type(x).__name__, tuple(_meta(v) for v in x))
    return ("V", x)


def _build(meta, generator: torch.Generator, device: torch.device):
    """A fresh argument from its description (random tensors with the recorded strides)."""
    kind = meta[0]
    if kind == "T":
        _, shape, stride, dtype, _ = meta
        if any(s == 0 for s in shape):
            return torch.empty_strided(shape, stride, dtype=dtype, device=device)
        span = 1 + sum((n - 1) * st for n, st in zip(shape, stride))
        base = torch.randn(span, generator=generator, dtype=torch.float32).to(device=device, dtype=dtype)
        return base.as_strided(shape, stride)
    if kind in ("list", "tuple"):
        items = [_build(m, generator, device) for m in meta[1]]
        return items if kind == "list" else tuple(items)
    return meta[1]


class _Recorder(TorchDispatchMode):
    def __init__(self):
        super().__init__()
        self.calls: Counter = Counter()

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        if func.overloadpacket in flop_registry:
            self.calls[(func, _meta(tuple(args)), _meta(tuple(sorted(kwargs.items()))))] += 1
        return func(*args, **kwargs)


def record_kernels(fn) -> Counter:
    """Run ``fn()`` once and return how often each FLOP-carrying signature ran: a ``Counter``
    keyed by ``(op, args description, kwargs description)``."""
    recorder = _Recorder()
    with recorder:
        fn()
    return recorder.calls


def time_kernels(calls: Counter, device: torch.device | str = "cpu", repeats: int = 3) -> dict:
    """Replay every recorded signature alone; returns ``{"kernel_s", "signatures", "calls",
    "by_op": {op: seconds}}`` (seconds = median time of one call x its number of calls)."""
    if repeats < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats}")
    device = torch.device(device)
    gen = torch.Generator(device="cpu").manual_seed(0)
    total, by_op = 0.0, Counter()
    with torch.no_grad():
        for key, n in calls.items():
            func, args_meta, kwargs_meta = key
            args = _build(args_meta, gen, device)
            kwargs = dict(_build(kwargs_meta, gen, device))
            func(*args, **kwargs)                                           # warm-up
            sync(device)
            times = []
            for _ in range(repeats):
                start = time.perf_counter()
                func(*args, **kwargs)
                sync(device)
                times.append(time.perf_counter() - start)
            seconds = statistics.median(times) * n
            total += seconds
            by_op[str(func.overloadpacket).removeprefix("aten.")] += seconds
    return {"kernel_s": total, "signatures": len(calls), "calls": sum(calls.values()),
            "by_op": dict(by_op.most_common())}
