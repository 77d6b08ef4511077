"""High-level training data from low-level context changes (Eqs. 10-11, Alg. 2), vectorised.

For every step t of a window, τ(t) is the first later step with a context change or an
episode end (Eq. 10):

    τ(t) = min{τ > t : c_τ ≠ c_{τ-1}  or  d_τ = 1}

Episode boundaries inside a window (``is_first`` at step k, as in Dreamer replay that
samples across episodes) cut segments: a step k with ``is_first`` is never a target (its
"change" is the state reset), and an input t < k still waiting at k gets no target. Inputs
waiting when the window ends get none either; ``valid`` marks the t's that have one.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch


@dataclass
class Segments:
    """Per step t, all ``(B, T)``.

    tau:        τ(t) (long); ``T`` where there is no target in the window
    delta:      Δτ(t) = τ(t) - t (long, Eq. 11)
    target_idx: τ(t) - 1, the step whose z (and whose action a_{τ-1}) is predicted (long)
    reward:     r^γ_{t:τ(t)} = Σ_{δ=1}^{Δτ-1} γ^δ r_{t+δ} (float, Eq. 11 / Alg. 2 line 7); from δ = 0
                with ``reward_start=0`` (the release, which includes r_t)
    valid:      bool, t has a target τ(t) inside the window and the same episode
    """

    tau: torch.Tensor
    delta: torch.Tensor
    target_idx: torch.Tensor
    reward: torch.Tensor
    valid: torch.Tensor


def segment(changes: torch.Tensor, rewards: torch.Tensor | None = None, gamma: float = 0.99,
            terminations: torch.Tensor | None = None, is_first: torch.Tensor | None = None,
            reward_start: int = 1) -> Segments:
    """Alg. 2 without a loop over time.

    changes:      ``(B, T)`` bool, c_t ≠ c_{t-1} (gate Λ_t > 0 in any unit)
    rewards:      ``(B, T)`` float r_t, or None (reward targets are then zeros)
    terminations: ``(B, T)`` bool d_t, or None (suites that do not use terminations, Table 1)
    is_first:     ``(B, T)`` bool, first step of an episode, or None
    reward_start: the first δ of r^γ: 1 as Eq. 11; 0 adds r_t (the release's ``inter_returns``,
                  thick_utils.py ``gen_thick_data``: a reverse scan from r_t)
    """
    B, T = changes.shape
    dev = changes.device
    changes = changes.bool()
    first = is_first.bool() if is_first is not None else torch.zeros_like(changes)
    target = changes if terminations is None else changes | terminations.bool()
    target = target & ~first                                  # a reset is not a context change
    event = target | first
    steps = torch.arange(T, device=dev)
    idx = torch.where(event, steps.expand(B, T), torch.full_like(changes, T, dtype=torch.long))
    # first event at or after k: reverse cumulative minimum
    at_or_after = torch.flip(torch.cummin(torch.flip(idx, [1]), 1).values, [1])
    tau = torch.cat([at_or_after[:, 1:], torch.full((B, 1), T, device=dev, dtype=torch.long)], 1)  # Eq. 10
    in_window = tau < T
    valid = in_window & target.gather(1, tau.clamp(max=T - 1))
    delta = tau - steps                                                                    # Eq. 11
    target_idx = tau - 1
    if rewards is None:
        rgam = torch.zeros(B, T, device=dev)
    else:
        # r^γ_t = Σ_{k=t+start}^{τ(t)-1} γ^{k-t} r_k as a masked (T x T) weighting
        k = steps.view(1, 1, T)
        t = steps.view(1, T, 1)
        mask = (k >= t + reward_start) & (k < tau.unsqueeze(-1))                           # (B, T, T)
        expo = (k - t).clamp(min=0).to(rewards.dtype)
        weights = torch.pow(torch.as_tensor(gamma, dtype=rewards.dtype, device=dev), expo) * mask
        rgam = (weights * rewards.unsqueeze(1)).sum(-1)                                    # Eq. 11
    return Segments(tau=tau, delta=delta, target_idx=target_idx, reward=rgam, valid=valid)


def segment_reference(changes, rewards, gamma, terminations=None, is_first=None, reward_start=1):
    """Literal Alg. 2 (Python loops) for a single sequence ``(T,)``; used by the tests.
    Returns ``{t: (tau, delta, r_gamma)}`` for every input t that received a target."""
    T = len(changes)
    out, pending = {}, []
    for tau in range(T):
        first = bool(is_first[tau]) if is_first is not None else False
        if first:
            pending = []                                            # episode boundary
        elif changes[tau] or (terminations is not None and terminations[tau]):
            for t in pending:
                dt = tau - t
                r = sum(gamma ** d * rewards[t + d] for d in range(reward_start, dt))  # Alg. 2 line 7
                out[t] = (tau, dt, r)
            pending = []
        pending.append(tau)                                         # Alg. 2 line 10
    return out
