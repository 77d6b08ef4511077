"""Multi-layer perceptron with ELU activations (Table 1: MLP activation ELU)."""
from __future__ import annotations

import torch
from torch import nn

from thick_agents.nn.activation import ELU


class MLP(nn.Module):
    """``layers`` hidden Linear+ELU layers of ``units`` features, then a Linear to ``out_dim``.

    Input ``(..., in_dim)`` -> output ``(..., out_dim)``; ``out_dim=None`` ends with the last
    hidden layer (``(..., units)``). ``layers=0`` is a single Linear.
    """

    def __init__(self, in_dim: int, out_dim: int | None, layers: int, units: int):
        super().__init__()
        mods: list[nn.Module] = []
        d = in_dim
        for _ in range(layers):
            mods += [nn.Linear(d, units), ELU()]
            d = units
        if out_dim is not None:
            mods.append(nn.Linear(d, out_dim))
            d = out_dim
        if not mods:
            mods.append(nn.Identity())
        self.net = nn.Sequential(*mods)
        self.out_dim = d

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)
