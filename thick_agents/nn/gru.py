"""The recurrent cell f of Eq. 3: the authors' GRU (DreamerV2's ``common.GRUCell``, also in the
THICK release) or torch's ``nn.GRUCell``.

The release's cell, for input ``x (..., I)`` and state ``h (..., H)``::

    r, u~, u = split(W [x, h] + b)              # one dense layer to 3H (LayerNorm on it if ``norm``)
    reset  = σ(r)
    cand   = tanh(reset ⊙ u~)                   # the reset gates the candidate's pre-activation
    update = σ(u − 1)                           # update bias −1: a zero input keeps 73 % of h
    h'     = update ⊙ cand + (1 − update) ⊙ h

torch's ``nn.GRUCell`` is the Cho et al. (2014) cell: separate input and hidden matrices, the reset
applied to the hidden part only, no update bias, and h' = (1 − z) ⊙ n + z ⊙ h.
"""
from __future__ import annotations

import torch
from torch import nn

UPDATE_BIAS = -1.0


class ReleaseGRUCell(nn.Module):
    """The release's GRU cell (module docstring); ``norm``: LayerNorm on the 3H pre-activations
    (DreamerV2's ``rssm.norm``; the THICK release's C-RSSM has ``rnn_norm: no_norm``).
    ``forward(x (B, I), h (B, H)) -> (B, H)``, like ``nn.GRUCell``."""

    def __init__(self, input_size: int, hidden_size: int, norm: bool = False):
        super().__init__()
        self.input_size, self.hidden_size = input_size, hidden_size
        self.layer = nn.Linear(input_size + hidden_size, 3 * hidden_size)   # the release keeps the bias
        self.norm = nn.LayerNorm(3 * hidden_size, eps=1e-3) if norm else None  # Keras LayerNormalization's eps

    def forward(self, x: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
        parts = self.layer(torch.cat([x, h], -1))
        if self.norm is not None:
            parts = self.norm(parts)
        reset, cand, update = parts.chunk(3, -1)
        cand = torch.tanh(torch.sigmoid(reset) * cand)
        update = torch.sigmoid(update + UPDATE_BIAS)
        return h + update * (cand - h)             # = update ⊙ cand + (1 − update) ⊙ h  (Eq. 3)


def make_gru(kind: str, input_size: int, hidden_size: int, norm: bool) -> nn.Module:
    """The cell f of Eq. 3: ``"release"`` (:class:`ReleaseGRUCell`, LayerNorm if ``norm``) or
    ``"torch"`` (``nn.GRUCell``, which has no norm)."""
    if kind == "release":
        return ReleaseGRUCell(input_size, hidden_size, norm)
    if kind == "torch":
        return nn.GRUCell(input_size, hidden_size)
    raise ValueError(f"gru must be 'release' or 'torch', got {kind!r}")
