"""Output heads o(y | s) / o^c(y | c, z) (Eqs. 7-8): image, reward, optional discount."""
from __future__ import annotations

import torch
from torch import nn

from thick_agents.nn.conv import ConvDecoder
from thick_agents.nn.distributions import bernoulli_nll, mse_nll
from thick_agents.nn.mlp import MLP


class Heads(nn.Module):
    """Image decoder (unit Gaussian), reward (unit Gaussian) and discount (Bernoulli) heads on
    features ``(B, T, F)``."""

    def __init__(self, feat_dim: int, depth: int, image_size: int, layers: int, units: int,
                 predict_discount: bool):
        super().__init__()
        self.decoder = ConvDecoder(feat_dim, depth, image_size)
        self.reward = MLP(feat_dim, 1, layers, units)
        self.discount = MLP(feat_dim, 1, layers, units) if predict_discount else None

    def forward(self, feat: torch.Tensor, image_feat: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """-> image mean ``(B, T, H, W, 3)``, reward mean ``(B, T)``, discount logits ``(B, T)``.
        ``image_feat``: the image decoder's input where it differs from ``feat`` (the same
        values with part of them detached, ``coarse_image_grad_c: false``)."""
        out = {"image": self.decoder(feat if image_feat is None else image_feat), "reward": self.reward(feat).squeeze(-1)}
        if self.discount is not None:
            out["discount_logits"] = self.discount(feat).squeeze(-1)
        return out

    def scalars(self, feat: torch.Tensor) -> dict[str, torch.Tensor]:
        """Reward mean and discount probability ``(...)`` without decoding the image."""
        out = {"reward": self.reward(feat).squeeze(-1)}
        if self.discount is not None:
            out["discount"] = torch.sigmoid(self.discount(feat).squeeze(-1))
        return out

    def nll(self, feat: torch.Tensor, image: torch.Tensor, reward: torch.Tensor,
            discount: torch.Tensor | None, image_feat: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """Per-step NLLs ``(B, T)`` of the targets (image in [-0.5, 0.5], ``discount`` = 1 - d_t);
        ``image_feat`` as in :meth:`forward`."""
        pred = self(feat, image_feat)
        out = {"image": mse_nll(pred["image"], image, 3), "reward": mse_nll(pred["reward"], reward)}
        if self.discount is not None and discount is not None:
            out["discount"] = bernoulli_nll(pred["discount_logits"], discount)
        return out
