"""The optimiser of every network here: Adam with weight decay (DreamerV2 / THICK ``common.Optimizer``)."""
from __future__ import annotations

import math

import torch


class _TFEpsAdamW(torch.optim.AdamW):
    """torch's AdamW with Keras' epsilon: Keras adds ε to the *uncorrected* √v_t, i.e. its step is
    ``lr √(1-β₂ᵗ)/(1-β₁ᵗ) · m_t / (√v_t + ε)``, which is torch's ``lr/(1-β₁ᵗ) · m_t / (√v_t/√(1-β₂ᵗ) + ε_t)``
    with ``ε_t = ε / √(1-β₂ᵗ)``. Each step sets ε_t from ``base_eps`` and the group's step count ``t``
    (both kept in the param group, so they travel with ``state_dict``)."""

    @torch.no_grad()
    def step(self, closure=None):
        for group in self.param_groups:
            group.setdefault("base_eps", group["eps"])
            t = group["tf_step"] = group.get("tf_step", 0) + 1
            group["eps"] = group["base_eps"] / math.sqrt(1.0 - group["betas"][1] ** t)
        return super().step(closure)


def adam(params, lr: float, eps: float, weight_decay: float, decoupled: bool = True,
         eps_convention: str = "tf") -> torch.optim.AdamW:
    """Adam with weight decay ``weight_decay``.

    ``decoupled=True`` (the authors' release, ``tfutils.Optimizer._apply_weight_decay``):
    every weight is multiplied by ``(1 - weight_decay)`` at each step, independently of the
    learning rate; as AdamW, whose decay is ``lr * weight_decay``, with ``weight_decay / lr``.
    ``decoupled=False``: torch's AdamW with ``weight_decay`` as given (a decay of ``lr * wd``).
    ``eps_convention``: ``"tf"`` adds ``eps`` to the uncorrected √v (Keras' Adam, the release's
    optimiser), ``"torch"`` to the bias-corrected √v (torch's Adam); the two differ most in the first
    steps (at step 1 with β₂ = 0.999, Keras' ε is torch's ε x 31.6) and converge as 1 - β₂ᵗ -> 1.
    ``params`` must be floating-point tensors on a device with a fused AdamW (CPU, CUDA, MPS, ...).
    """
    if lr <= 0:
        raise ValueError(f"learning rate must be > 0, got {lr}")
    if eps_convention not in ("tf", "torch"):
        raise ValueError(f"eps_convention must be 'tf' or 'torch', got {eps_convention!r}")
    wd = weight_decay / lr if decoupled else weight_decay
    cls = _TFEpsAdamW if eps_convention == "tf" else torch.optim.AdamW
    # fused: one kernel per parameter for the whole step (CPU and CUDA), ~5x faster than the
    # for-loop; the same update up to float rounding (tests/test_update_tolerance.py)
    return cls(params, lr=lr, eps=eps, weight_decay=wd, fused=True)


def adam_for(params, lr: float, optim) -> torch.optim.AdamW:
    """:func:`adam` with the shared settings of an ``optim`` config section (``OptimConfig``)."""
    return adam(params, lr, optim.adam_eps, optim.weight_decay, optim.decoupled_weight_decay,
                optim.adam_eps_convention)
