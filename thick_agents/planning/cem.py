"""Cross-entropy method (CEM) over action sequences, as in PlaNet (used by Eq. 23).

Defaults are PlaNet's: horizon 12, 1000 candidates, top-k 100, 10 iterations. All
candidates of an iteration are scored by ONE call ``evaluate(actions (N, H, A)) -> (N,)``
(or ``(B, N, H, A) -> (B, N)`` for a batch of B independent problems).

Continuous actions: a diagonal Gaussian per step and action dimension; samples are
clipped to ``[low, high]``; mean and std are refit to the top-k each iteration.

Discrete actions (``discrete=D``): an independent categorical over the D actions per
step; candidates are one-hot ``(N, H, D)``. After each iteration the probabilities are
refit to the action frequencies among the top-k and mixed with the uniform distribution,
``p ← (1 − ε)·freq + ε/D`` with ``ε = prob_floor``, so no action's probability ever
drops to zero (each stays >= ε/D) and the search cannot collapse prematurely.
"""
from __future__ import annotations

from typing import Callable

import torch

__all__ = ["cem_plan", "shift_plan"]


def shift_plan(plan: torch.Tensor, fill: float | torch.Tensor = 0.0) -> torch.Tensor:
    """Warm start for MPC: drop the executed first step and append ``fill`` at the end.

    ``plan (..., H, A)`` -> ``(..., H, A)``. For a continuous mean use ``fill=0`` (the
    prior mean); for discrete probabilities use ``fill=1/D`` (uniform)."""
    out = torch.roll(plan, shifts=-1, dims=-2).clone()
    out[..., -1, :] = fill
    return out


def _mask_first(probs: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """``probs (B, H, A)`` with the first step's disallowed actions (``mask (B, A)`` False) at 0."""
    probs = probs.clone()
    first = probs[:, 0] * mask
    first = torch.where(first.sum(-1, keepdim=True) > 0, first, mask.to(first.dtype))
    probs[:, 0] = first / first.sum(-1, keepdim=True).clamp_min(1e-12)
    return probs


@torch.no_grad()
def cem_plan(evaluate: Callable[[torch.Tensor], torch.Tensor], action_dim: int, horizon: int = 12,
             candidates: int = 1000, top_k: int = 100, iterations: int = 10, discrete: int | None = None,
             low: float = -1.0, high: float = 1.0, init_mean: torch.Tensor | None = None,
             init_std: float | torch.Tensor = 1.0, generator: torch.Generator | None = None,
             device: torch.device | str | None = None, batch: int | None = None, select: str = "mean",
             prob_floor: float = 0.01, min_std: float = 0.0,
             allowed: torch.Tensor | None = None) -> tuple[torch.Tensor, dict]:
    """Plan an action sequence with CEM.

    Args:
        evaluate: ``actions (N, H, A) -> returns (N,)`` (``(B, N, H, A) -> (B, N)`` when
            ``batch=B``); called exactly once per iteration with all N candidates.
        action_dim: A. With ``discrete=D`` it must equal D (one-hot width).
        horizon: H, steps per candidate sequence.
        candidates: N, sequences sampled per iteration.
        top_k: k, elites refitted per iteration.
        iterations: number of refits.
        discrete: number of discrete actions D, or None for continuous actions.
        low: lower clip of continuous actions.
        high: upper clip of continuous actions.
        init_mean: warm start, ``(H, A)`` (or ``(B, H, A)``): Gaussian mean (continuous) or
            per-step probabilities (discrete; rows are renormalised). See ``shift_plan``.
        init_std: initial Gaussian std (scalar or broadcastable to ``(B, H, A)``).
        generator: torch.Generator for reproducible sampling (on ``device``).
        device: where candidates are sampled (defaults to ``init_mean``'s device, else CPU).
        batch: B independent problems solved together, or None for one problem.
        select: ``"mean"`` returns the final distribution's mean (continuous, as PlaNet)
            or per-step mode as one-hot (discrete); ``"best"`` returns the best candidate
            evaluated over all iterations.
        prob_floor: ε of the discrete refit (see module doc).
        min_std: lower bound of the refit Gaussian std (0 = PlaNet).
        allowed: discrete only, ``(A,)`` (``(B, A)`` with ``batch``) bool: the actions the first
            step may take (None: all); the others get probability 0 at every iteration. A row
            without an allowed action allows all.
    Returns:
        ``plan (H, A)`` (``(B, H, A)`` with ``batch``) and ``info`` with ``mean`` (final
        mean / probabilities), ``std`` (continuous only), ``best_actions``,
        ``best_return`` (``()``/``(B,)``) and ``returns_per_iter`` (``(iterations,)`` or
        ``(iterations, B)``: mean top-k return per iteration).
    """
    if top_k > candidates:
        raise ValueError(f"top_k={top_k} exceeds candidates={candidates}")
    if discrete is not None and action_dim != discrete:
        raise ValueError(f"discrete={discrete} needs action_dim == discrete (one-hot), got {action_dim}")
    if select not in ("mean", "best"):
        raise ValueError(f"select must be 'mean' or 'best', got {select!r}")
    if device is None:
        device = init_mean.device if init_mean is not None else torch.device("cpu")
    B = 1 if batch is None else batch
    H, A, N = horizon, action_dim, candidates
    shape = (B, H, A)

    if init_mean is not None:
        mean = init_mean.to(device=device, dtype=torch.float32).expand(shape).clone()
    elif discrete is None:
        mean = torch.full(shape, (low + high) / 2, device=device)
    else:
        mean = torch.full(shape, 1.0 / A, device=device)
    if discrete is None:
        std = torch.as_tensor(init_std, dtype=torch.float32, device=device).expand(shape).clone()
    else:
        mean = mean.clamp_min(0) / mean.clamp_min(0).sum(-1, keepdim=True).clamp_min(1e-12)
        std = None
    first_mask = None
    if allowed is not None:
        if discrete is None:
            raise ValueError("allowed applies to discrete actions only")
        first_mask = torch.as_tensor(allowed, device=device).bool().reshape(B, A)
        first_mask = first_mask | ~first_mask.any(-1, keepdim=True)             # nothing allowed: all are
        mean = _mask_first(mean, first_mask)

    best_ret = torch.full((B,), -float("inf"), device=device)
    best_act = torch.zeros(shape, device=device)
    per_iter = []
    rows = torch.arange(B, device=device)[:, None]
    for _ in range(iterations):
        if discrete is None:
            noise = torch.randn((B, N, H, A), generator=generator, device=device)
            acts = (mean[:, None] + std[:, None] * noise).clamp(low, high)          # (B, N, H, A)
        else:
            idx = torch.multinomial(mean.reshape(B * H, A), N, replacement=True, generator=generator)
            idx = idx.reshape(B, H, N).transpose(1, 2)                                 # (B, N, H)
            acts = torch.nn.functional.one_hot(idx, A).float()                         # (B, N, H, A)
        ret = evaluate(acts[0] if batch is None else acts)
        ret = torch.as_tensor(ret, device=device, dtype=torch.float32).reshape(B, N)
        top_ret, top_idx = ret.topk(top_k, dim=1)                                      # (B, k)
        elite = acts[rows, top_idx]                                                    # (B, k, H, A)
        improved = top_ret[:, 0] > best_ret
        best_ret = torch.where(improved, top_ret[:, 0], best_ret)
        best_act = torch.where(improved[:, None, None], elite[:, 0], best_act)
        per_iter.append(top_ret.mean(1))
        if discrete is None:
            mean = elite.mean(1)
            std = elite.std(1, unbiased=False).clamp_min(min_std)
        else:
            mean = (1 - prob_floor) * elite.mean(1) + prob_floor / A                  # top-k frequencies + floor
            if first_mask is not None:
                mean = _mask_first(mean, first_mask)

    if select == "best":
        plan = best_act
    elif discrete is None:
        plan = mean
    else:
        plan = torch.nn.functional.one_hot(mean.argmax(-1), A).float()
    info = {"mean": mean, "std": std, "best_actions": best_act, "best_return": best_ret,
            "returns_per_iter": torch.stack(per_iter) if per_iter else torch.empty(0, B)}
    if batch is None:
        plan = plan[0]
        info = {k: (v[0] if k != "returns_per_iter" and v is not None else v) for k, v in info.items()}
        info["returns_per_iter"] = info["returns_per_iter"][:, 0]
    return plan, info
