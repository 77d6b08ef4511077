"""Distributions as plain tensor functions (no torch.distributions objects in the hot path).

Categoricals are given by logits of shape ``(..., n_cat, n_cls)``; log-likelihoods and KLs
are summed over the event dimensions and keep the leading ``(...)`` shape.
"""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F


def onehot_st(logits: torch.Tensor, sample: bool = True) -> torch.Tensor:
    """Straight-through one-hot sample (DreamerV2): ``(..., n_cat, n_cls)`` logits -> one-hot of
    the same shape whose gradient is that of the class probabilities. ``sample=False``: mode.

    Sampling is by the inverse CDF: one uniform ``u`` per categorical, the class is the first
    index whose cumulative probability reaches ``u`` -- an exact draw from the same categorical as
    ``torch.multinomial``, with ``n_cls`` times fewer random numbers and no per-class noise.
    """
    probs = logits.softmax(-1)
    if sample:
        cdf = probs.cumsum(-1)
        # u in (0, total]: the class found always has probability > 0 and lies in range
        u = (1.0 - torch.rand(cdf.shape[:-1] + (1,), dtype=cdf.dtype, device=cdf.device)) * cdf[..., -1:]
        # the number of classes whose cumulative probability is below u, i.e. (cdf < u).sum(-1),
        # found by binary search: the same index, without a bool -> int64 copy of the whole cdf
        idx = torch.searchsorted(cdf, u)
    else:
        idx = probs.argmax(-1, keepdim=True)
    onehot = torch.zeros_like(probs).scatter_(-1, idx, 1.0)
    if not (probs.requires_grad and torch.is_grad_enabled()):
        return onehot  # no graph: the straight-through term would add exactly zero
    return onehot + (probs - probs.detach())  # exact one-hot values, gradient of probs


def skip_onehot_sample(logits: torch.Tensor) -> None:
    """Draw (and discard) the random numbers ``onehot_st(logits, True)`` would draw, without the
    sample: a caller that skips a sample it does not need keeps the random stream, so every
    later sample is the one it would have been. Only the shape, dtype and device of ``logits``
    ``(..., n_cat, n_cls)`` are read (any tensor of that shape will do, e.g. a one-hot state)."""
    torch.rand(logits.shape[:-1] + (1,), dtype=logits.dtype, device=logits.device)


def categorical_kl(logits_p: torch.Tensor, logits_q: torch.Tensor) -> torch.Tensor:
    """KL[p || q] for ``(..., n_cat, n_cls)`` logits, summed over categoricals -> ``(...)``."""
    logp = logits_p.log_softmax(-1)
    logq = logits_q.log_softmax(-1)
    return (logp.exp() * (logp - logq)).sum((-1, -2))


def balanced_kl(post_logits: torch.Tensor, prior_logits: torch.Tensor, balance: float = 0.8) -> torch.Tensor:
    """KL balancing (DreamerV2; Eq. 29 / Eq. 32): ``balance * KL[sg(q) || p] + (1 - balance) *
    KL[q || sg(p)]`` -> ``(...)``. ``balance`` weights the prior's learning."""
    kl_prior = categorical_kl(post_logits.detach(), prior_logits)
    kl_post = categorical_kl(post_logits, prior_logits.detach())
    return balance * kl_prior + (1.0 - balance) * kl_post


def categorical_nll(logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """-log p(target) for one-hot (or soft) ``target`` and logits ``(..., n_cat, n_cls)`` -> ``(...)``
    (categorical cross entropy, summed over categoricals)."""
    return -(target * logits.log_softmax(-1)).sum((-1, -2))


def mse_nll(mean: torch.Tensor, target: torch.Tensor, event_dims: int = 0) -> torch.Tensor:
    """NLL of a unit-variance Gaussian without its constant, ``0.5 * (x - mu)^2``, summed over the
    last ``event_dims`` dimensions."""
    # one pass forward and one backward (mse_loss_backward: 2 (mean - target) grad) where
    # ``0.5 * (mean - target) ** 2`` takes three and four; the same values (the factors are powers of 2)
    sq = F.mse_loss(mean, target, reduction="none")
    return 0.5 * sq.sum(tuple(range(-event_dims, 0))) if event_dims else 0.5 * sq


def gaussian_nll(mean: torch.Tensor, std: torch.Tensor, target: torch.Tensor, event_dims: int = 1) -> torch.Tensor:
    """Full Gaussian NLL (with constant), summed over the last ``event_dims`` dimensions."""
    nll = 0.5 * ((target - mean) / std) ** 2 + std.log() + 0.5 * math.log(2 * math.pi)
    return nll.sum(tuple(range(-event_dims, 0))) if event_dims else nll


def bernoulli_nll(logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """-log Bernoulli(target | sigmoid(logits)), elementwise."""
    return F.binary_cross_entropy_with_logits(logits, target, reduction="none")


class _HeavisideST(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x):  # noqa: D401
        return (x > 0).to(x.dtype)

    @staticmethod
    def backward(ctx, grad):
        return grad


def heaviside_st(x: torch.Tensor) -> torch.Tensor:
    """Heaviside step Θ(x) = [x > 0] with a straight-through (identity) gradient (Eq. 30)."""
    return _HeavisideST.apply(x)
