"""The kernel floor (`thick bench floor`'s kernel_s): which ops are recorded, how they are replayed."""
import itertools

import torch

from thick_agents.benchmarks import kernel_floor
from thick_agents.benchmarks.kernel_floor import _build, _meta, record_kernels, time_kernels


def _step(x, w, b):
    y = torch.addmm(b, x, w)              # one addmm
    y = torch.relu(y) * 2.0               # elementwise: not a FLOP-carrying kernel
    return y @ w.t()                      # one mm on a transposed (non-contiguous) weight


def test_records_only_flop_kernels_by_signature_forward_and_backward():
    x, w, b = torch.randn(5, 3), torch.randn(3, 3, requires_grad=True), torch.randn(3)
    calls = record_kernels(lambda: _step(x, w, b).sum().backward())
    ops = {}
    for key, n in calls.items():
        ops[str(key[0])] = ops.get(str(key[0]), 0) + n
    # forward: addmm + mm; backward: one mm each for the second product's two gradients
    # (its input's and w's) and for addmm's weight gradient (x and b need none)
    assert ops == {"aten.addmm.default": 1, "aten.mm.default": 4}
    assert all(str(k[0].overloadpacket) in ("aten.addmm", "aten.mm") for k in calls)
    # the same shapes twice are one signature called twice
    calls2 = record_kernels(lambda: [_step(x, w.detach(), b) for _ in range(2)])
    assert sorted(calls2.values()) == [2, 2] and len(calls2) == 2


def test_rebuilt_arguments_keep_shape_and_strides():
    t = torch.randn(4, 6).t()                           # strides (1, 6)
    e = torch.randn(3, 1).expand(3, 5)                  # a zero stride
    for src in (t, e):
        built = _build(_meta(src), torch.Generator().manual_seed(0), torch.device("cpu"))
        assert built.shape == src.shape and built.stride() == src.stride() and built.dtype == src.dtype
    meta = _meta((t, [1, 2], "same", None))
    built = _build(meta, torch.Generator().manual_seed(0), torch.device("cpu"))
    assert built[1] == [1, 2] and built[2] == "same" and built[3] is None


def test_kernel_seconds_are_median_call_time_times_calls(monkeypatch):
    x, w, b = torch.randn(5, 3), torch.randn(3, 3), torch.randn(3)
    calls = record_kernels(lambda: [_step(x, w, b) for _ in range(3)])
    clock = itertools.count()                           # every perf_counter() call is one second on
    monkeypatch.setattr(kernel_floor.time, "perf_counter", lambda: float(next(clock)))
    res = time_kernels(calls, repeats=3)
    assert res["calls"] == 6 and res["signatures"] == 2
    assert res["kernel_s"] == 6.0                        # 1 s per call x 6 calls
    assert res["by_op"] == {"addmm": 3.0, "mm": 3.0}
