"""The optimiser of every network here: Adam with weight decay (DreamerV2 / THICK ``common.Optimizer``)."""
from __future__ import annotations

import torch


def adam(params, lr: float, eps: float, weight_decay: float, decoupled: bool = True) -> torch.optim.AdamW:
    """Adam with weight decay ``weight_decay``.

    ``decoupled=True`` (the authors' release, ``tfutils.Optimizer._apply_weight_decay``):
    every weight is multiplied by ``(1 - weight_decay)`` at each step, independently of the
    learning rate; as AdamW, whose decay is ``lr * weight_decay``, with ``weight_decay / lr``.
    ``decoupled=False``: torch's AdamW with ``weight_decay`` as given (a decay of ``lr * wd``).
    ``params`` must be floating-point tensors on a device with a fused AdamW (CPU, CUDA, MPS, ...).
    """
    if lr <= 0:
        raise ValueError(f"learning rate must be > 0, got {lr}")
    wd = weight_decay / lr if decoupled else weight_decay
    # fused: one kernel per parameter for the whole step (CPU and CUDA), ~5x faster than the
    # for-loop; the same update up to float rounding (tests/test_update_tolerance.py)
    return torch.optim.AdamW(params, lr=lr, eps=eps, weight_decay=wd, fused=True)
