"""The actor's entropy bonus: DreamerV2's fixed scale, or the Director release's scale that
adapts towards a target entropy (``actor_ent_target``).

* fixed (``target == 0``, DreamerV2): bonus = ``actor_ent`` · H(π), the entropy summed over the
  action dimensions, in nats.
* adaptive (``0 < target < 1``; danijar/director ``configs.yaml``: ``actent: {impl: mult,
  target: 0.5, min: 1e-5, max: 1e2, vel: 0.1}``, ``actent_norm: True``, ``actent_perdim: True``,
  and ``tfutils.AutoAdapt``): each action dimension d (one for a categorical action, one per
  categorical of Director's skill code, one per continuous dimension) has its entropy normalised
  to [0, 1], ĥ_d = (H_d - lo_d) / (hi_d - lo_d), and its own scale β_d, which starts at 1 and is
  updated before every loss from the batch mean of ĥ_d: ÷ 1.1 when it lies above target · 1.1,
  × 1.1 when below target / 1.1, unchanged in between, clipped to [1e-5, 1e2]. bonus = Σ_d β_d ĥ_d.
  So an actor whose entropy sits at its maximum loses its bonus within ~100 updates and is moved
  by its advantages alone, and one that collapses gets it back: the normalised entropy is held
  near the target whatever the scale of the returns.

The scales are a buffer (only in adaptive mode, so agents saved before this existed load
unchanged): saved with the agent and restored on resume.
"""
from __future__ import annotations

import torch
from torch import nn

VELOCITY, TOLERANCE, SCALE_MIN, SCALE_MAX = 0.1, 0.1, 1e-5, 1e2   # the release's actent / AutoAdapt


class EntropyBonus(nn.Module):
    """``bonus(dist)`` -> the entropy term ``(...)`` the actor maximises (module docstring).
    ``scale``: the fixed scale (``actor_ent``); ``target``: 0 for the fixed scale, else the
    normalised entropy the adaptive scales aim at; ``dims``: the action dimensions with their
    own scale (adaptive mode)."""

    def __init__(self, scale: float, target: float = 0.0, dims: int = 1):
        super().__init__()
        if not 0.0 <= target < 1.0:
            raise ValueError(f"actor_ent_target must be in [0, 1) (0: the fixed scale actor_ent), got {target}")
        self.fixed, self.target = float(scale), float(target)
        if target > 0:
            self.register_buffer("scale", torch.ones(dims))

    @property
    def adaptive(self) -> bool:
        return self.target > 0

    def forward(self, dist) -> tuple[torch.Tensor, torch.Tensor]:
        """(bonus, entropy): the bonus to add to the actor's objective per sample, and the
        distribution's entropy in nats (summed over dimensions) for the metrics."""
        if not self.adaptive:
            ent = dist.entropy()
            return self.fixed * ent, ent
        per_dim = dist.entropy_per_dim()                                    # (..., D)
        lo, hi = dist.entropy_bounds()
        normed = (per_dim - lo) / (hi - lo)                                 # actent_norm: in [0, 1]
        with torch.no_grad():                                               # AutoAdapt.update, then the loss
            avg = normed.detach().flatten(0, -2).mean(0)
            up = (avg < self.target / (1 + TOLERANCE)).to(avg.dtype)        # too little entropy: push harder
            down = (avg > self.target * (1 + TOLERANCE)).to(avg.dtype)
            factor = up * (1 + VELOCITY) + down / (1 + VELOCITY) + (1 - up - down)
            self.scale.mul_(factor).clamp_(SCALE_MIN, SCALE_MAX)
        return (self.scale * normed).sum(-1), per_dim.sum(-1)
