"""Scale-free actor objectives: the running statistics that ``return_norm`` divides the actor's
advantages (or, with dynamics gradients, its returns) by. Both go beyond DreamerV2, whose actor
sees raw returns next to a fixed entropy scale, so a task with small rewards (Plan2Explore's
intrinsic reward ~0.01 a step, Director's segment-averaged rewards) leaves the actor near uniform.

* ``percentile`` (DreamerV3, Hafner et al. 2023, Sec. "Robust predictions"): S = an exponential
  moving average (decay 0.99) of the range between the 95th and the 5th percentile of the
  λ-returns of each batch; the objective is divided by max(1, S), so large returns are scaled
  down and small ones are left as they are (not amplified).
* ``advantage_std`` (Director's release, ``advnorm: {impl: mean_std, decay: 0.99}``): the
  advantages are centred and divided by their running standard deviation, so even tiny
  advantages reach unit scale (the divisor is at most ``1 / max_scale`` smaller than 1).

The statistics are buffers: saved with the agent and restored on resume.
"""
from __future__ import annotations

import torch
from torch import nn

CHOICES = ("none", "percentile", "advantage_std")


class ReturnNorm(nn.Module):
    """``normalize(adv, returns)`` for the actor's objective (see the module docstring).
    ``impl``: one of ``CHOICES``; ``decay``: of the moving averages; ``max_scale``: the largest
    factor ``advantage_std`` may multiply by (the release's ``max: 1e8``)."""

    def __init__(self, impl: str = "none", decay: float = 0.99, max_scale: float = 1e8):
        super().__init__()
        if impl not in CHOICES:
            raise ValueError(f"return_norm must be one of {CHOICES}, got {impl!r}")
        self.impl, self.decay, self.max_scale = impl, decay, max_scale
        if impl != "none":  # no state for the identity: agents saved before this field load unchanged
            # percentile: the EMA of the range; advantage_std: of the mean and of the square;
            # ``count``: updates seen, for the zero-start debiasing of the averages
            self.register_buffer("stats", torch.zeros(2))
            self.register_buffer("count", torch.zeros(()))

    def _ema(self, values: torch.Tensor) -> torch.Tensor:
        """Update the moving averages with ``values`` (as many as ``stats`` uses) and return
        them debiased (divided by 1 - decay^count, so the first batch is not shrunk towards 0)."""
        n = values.shape[0]
        self.stats[:n].mul_(self.decay).add_((1 - self.decay) * values)
        self.count += 1
        return self.stats[:n] / (1 - torch.pow(self.decay, self.count))   # no host synchronisation

    def forward(self, adv: torch.Tensor, returns: torch.Tensor) -> torch.Tensor:
        """The normalised ``adv``: the statistics are updated from this batch first (from
        ``returns``, the λ-returns, for ``percentile``; from ``adv`` for ``advantage_std``), and
        no gradient flows through them."""
        if self.impl == "none":
            return adv
        with torch.no_grad():
            if self.impl == "percentile":
                flat = returns.detach().flatten().float()
                lo, hi = torch.quantile(flat, torch.tensor([0.05, 0.95], device=flat.device))
                (span,) = self._ema((hi - lo)[None])
                return adv / span.clamp(min=1.0)
            flat = adv.detach().flatten().float()
            mean, sq = self._ema(torch.stack([flat.mean(), flat.square().mean()]))
            std = (sq - mean.square()).clamp(min=0).sqrt()
            scale = (1 / (std + 1e-8)).clamp(max=self.max_scale)
        return (adv - mean) * scale
