"""ELU (Table 1: MLP activation ELU) computed with ``exp`` instead of ``expm1`` on CPU.

PyTorch's CPU ELU evaluates ``expm1`` for every element, which on this build costs as much as
a 128-wide matmul of the same rows (12000 x 128: ~7-9 ms against ~12 ms for the matmul, one
thread). The same function is

    elu(x) = max(x, exp(min(x, 0)) - 1)

(for x > 0 the right side is 0 < x; for x <= 0, e^x - 1 >= x), four vectorised passes of which
only ``exp`` is costly. It differs from ``expm1`` by at most one float32 rounding of
``exp(x) - 1`` (absolute error <= 6e-8, measured). The backward is PyTorch's own ELU backward
from the saved output (``elu_backward(..., is_result=True)``): grad where x > 0, grad · (out + 1)
elsewhere, with no second exponential.

Small tensors (the 50-step scan's 16-row steps) and non-CPU tensors keep ``F.elu``: there the
kernel launch, not the exponential, is the cost.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

#: fewest elements for which the exp form is used (below it, F.elu's one kernel is faster)
MIN_ELEMENTS = 1 << 15


def _elu_exp(x: torch.Tensor) -> torch.Tensor:
    out = x.clamp(max=0.0).exp_().sub_(1.0)
    return torch.maximum(x, out, out=out)


class _ExpELU(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x):
        out = _elu_exp(x)
        ctx.save_for_backward(out)
        return out

    @staticmethod
    def backward(ctx, grad):
        (out,) = ctx.saved_tensors
        return torch.ops.aten.elu_backward(grad, 1.0, 1.0, 1.0, True, out)


def elu(x: torch.Tensor) -> torch.Tensor:
    """ELU with alpha 1 (the same values as ``F.elu`` within one float32 rounding)."""
    if x.device.type != "cpu" or x.numel() < MIN_ELEMENTS or not x.is_floating_point():
        return F.elu(x)
    if torch.is_grad_enabled() and x.requires_grad:
        return _ExpELU.apply(x)
    return _elu_exp(x)


class ELU(nn.Module):
    """``nn.ELU()`` (alpha 1) through :func:`elu`."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return elu(x)
