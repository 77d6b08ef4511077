"""GateL0RD cell g_phi: the sparsely changing context c_t (Suppl. D.1, Eqs. 25-27)."""
from __future__ import annotations

import torch
from torch import nn

from thick_agents.nn.distributions import heaviside_st
from thick_agents.nn.mlp import MLP


def retanh(x: torch.Tensor) -> torch.Tensor:
    """ReTanh(x) = max(0, tanh(x))."""
    return torch.tanh(x).clamp(min=0.0)


class GateL0RDCell(nn.Module):
    """c_t = g(a_{t-1}, c_{t-1}, z_{t-1}) with a proposal net g^p and a gate net g^g.

    ``forward(x, c_prev)`` with cell input ``x = [a_{t-1}, z_{t-1}]`` ``(B, in_dim)`` and
    ``c_prev`` ``(B, C)`` returns ``(c_t (B, C), gate Λ_t (B, C))``. No multiplicative output
    gate: the context itself is the output and feeds the GRU f (Suppl. D.1).
    Gate noise N(0, gate_noise^2) is added before ReTanh while ``self.training`` (or when
    ``noise=True`` is asked for); at evaluation the gate is deterministic.
    """

    def __init__(self, in_dim: int, context_dim: int, gate_noise: float = 0.1,
                 layers: int = 0, units: int = 128):
        super().__init__()
        self.context_dim = context_dim
        self.gate_noise = gate_noise
        self.proposal = MLP(in_dim + context_dim, context_dim, layers, units)  # g^p
        self.gate = MLP(in_dim + context_dim, context_dim, layers, units)      # g^g

    def forward(self, x: torch.Tensor, c_prev: torch.Tensor, noise: bool | None = None):
        return self.forward_xc(torch.cat([x, c_prev], -1), c_prev, noise)

    def forward_xc(self, xc: torch.Tensor, c_prev: torch.Tensor, noise: bool | None = None):
        """``forward`` with the cell input already concatenated: ``xc = [x, c_prev]``."""
        c_hat = torch.tanh(self.proposal(xc))                               # Eq. 25
        pre = self.gate(xc)
        if (self.training if noise is None else noise) and self.gate_noise > 0:
            pre = pre + self.gate_noise * torch.randn_like(pre)
        lam = retanh(pre)                                                   # Eq. 26
        c = torch.lerp(c_prev, c_hat, lam)       # Eq. 27: lam * c_hat + (1 - lam) * c_prev
        return c, lam


def context_changed(gate: torch.Tensor) -> torch.Tensor:
    """A context change at t is Λ_t > 0 in any unit: ``(..., C)`` -> bool ``(...)``."""
    return (gate > 0).any(-1)


def sparsity_loss(gate: torch.Tensor) -> torch.Tensor:
    """L^sparse per step: ||Δc_t||_0 = Σ_units Θ(Λ_t) with a straight-through gradient;
    ``(..., C)`` -> ``(...)`` (Eq. 30)."""
    return heaviside_st(gate).sum(-1)                                       # Eq. 30
