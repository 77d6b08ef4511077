"""ELU (Table 1: MLP activation) computed faster on CPU, with the same values up to float rounding.

torch's CPU ELU evaluates ``expm1`` (SLEEF's, accurate to 1 ulp), which is ~2.5x slower than its
``exp``; on the 12000-row activations of imagination it took about as long as the matmul before
it. Here, on CPU tensors of at least ``MIN_NUMEL`` elements::

    elu(x) = max(x, exp(min(x, 0)) - 1)

(for x > 0 the second term is 0; for x <= 0 it is the larger, as e^x >= 1 + x), in four passes
over the tensor into one buffer. ``exp(x) - 1`` loses relative precision near 0 that ``expm1``
keeps: the absolute error stays below 1.2e-7 (half an ulp of 1). The backward reads the output
alone (dy/dx = 1 where y > 0, else y + 1 = e^x), as torch's in-place ELU does.
Elsewhere (GPU, where one fused kernel is faster; small tensors, where the extra calls cost more
than they save) it is ``torch.nn.functional.elu``.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

MIN_NUMEL = 1 << 15


class _ExpFormELU(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x):
        y = torch.clamp_max(x, 0.0).exp_().sub_(1.0)
        torch.maximum(y, x, out=y)
        ctx.save_for_backward(y)
        return y

    @staticmethod
    def backward(ctx, grad):
        (y,) = ctx.saved_tensors
        return torch.ops.aten.elu_backward(grad, 1.0, 1.0, 1.0, True, y)


def elu(x: torch.Tensor) -> torch.Tensor:
    """ELU with alpha 1 (see the module docstring for the CPU form)."""
    if x.device.type == "cpu" and x.numel() >= MIN_NUMEL and x.dtype == torch.float32:
        return _ExpFormELU.apply(x)
    return F.elu(x)


class ELU(nn.Module):
    """``nn.ELU()`` (alpha 1) through :func:`elu`; no parameters, so checkpoints are unaffected."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return elu(x)
