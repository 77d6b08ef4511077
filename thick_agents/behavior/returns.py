"""Value targets of (THICK) Dreamer as pure tensor functions (Eqs. 19, 20, 33).

Index convention (DreamerV2, batch first): an imagined trajectory has H + 1 states
s_0 (the start, a posterior) ... s_H; ``rewards[:, t]`` = r̂_t and ``discounts[:, t]`` = γ̂_t are
the head outputs *at* s_t (r̂_t is the reward of arriving in s_t, γ̂_t = γ · P(s_t is not
terminal), i.e. whether s_{t+1} still counts), ``values[:, t]`` = v(s_t). Targets exist for
s_0 ... s_{H-1}; the value of s_H only bootstraps. The paper counts states from 1 (Eq. 33:
t = 1..H with bootstrap v(ŝ_{H+1})); index t here is the paper's t + 1.
"""
from __future__ import annotations

import torch


def lambda_return(rewards: torch.Tensor, values: torch.Tensor, discounts: torch.Tensor,
                  lam: float) -> torch.Tensor:
    """General λ-return V^λ (Eq. 33), batch first.

    rewards ``(B, H)``: r̂_t for t = 0..H-1; values ``(B, H+1)``: v(s_t) for t = 0..H (the last
    one is the bootstrap); discounts ``(B, H)``: γ̂_t. Returns ``(B, H)``::

        V_t = r̂_t + γ̂_t ((1 - λ) v_{t+1} + λ V_{t+1})   for t < H - 1
        V_{H-1} = r̂_{H-1} + γ̂_{H-1} v_H

    A zero discount at t cuts everything after s_t: V_t = r̂_t.
    """
    H = rewards.shape[1]
    if values.shape[1] != H + 1 or discounts.shape[1] != H:
        raise ValueError(f"need rewards (B, H), values (B, H+1), discounts (B, H); got "
                         f"{tuple(rewards.shape)}, {tuple(values.shape)}, {tuple(discounts.shape)}")
    r, d, v = rewards.unbind(1), discounts.unbind(1), values.unbind(1)   # one stack each in backward
    nxt = v[H]
    out = []
    for t in reversed(range(H)):  # the recursion runs backwards in time
        nxt = r[t] + d[t] * ((1 - lam) * v[t + 1] + lam * nxt)                               # Eq. 33
        out.append(nxt)
    return torch.stack(out[::-1], 1)


def long_horizon_value(r_gamma: torch.Tensor, dt: torch.Tensor, coarse_reward: torch.Tensor,
                       coarse_discount: torch.Tensor, value_long: torch.Tensor, gamma: float,
                       step_discount: torch.Tensor | None = None) -> torch.Tensor:
    """V^long(s_t) of one temporal abstract prediction from s_t (Eq. 19), elementwise on ``(...)``::

        V^long = r̂^γ_{t:τ} + γ^{Δτ̂} (r̂^c_τ + γ̂^c_τ v_χ(ĉ_τ, ẑ_τ))

    r_gamma: r̂^γ_{t:τ(t)} (Σ_{δ=1}^{Δτ-1} γ^δ r_{t+δ} as Eq. 11, so it excludes r̂_t, unless the high
    level was trained with ``hl_reward_start=0``); dt: Δτ̂(t) (real, clamped by the caller);
    coarse_reward / coarse_discount: r̂^c_τ and γ̂^c_τ from o^c at (c_τ, ẑ^c_τ); value_long:
    v_χ(ĉ_τ, ẑ_τ) (slow copy); gamma: the fixed discount γ. ``step_discount``: what is raised to
    Δτ̂ in place of γ (``long_discount='coarse_head'``: γ̂^c_τ, the release's
    ``tf.pow(disc, delta_time)``); None: γ, as Eq. 19.
    """
    base = torch.as_tensor(gamma, dtype=dt.dtype, device=dt.device) if step_discount is None else step_discount
    return r_gamma + torch.pow(base, dt) * (coarse_reward + coarse_discount * value_long)   # Eq. 19


def mix_values(v_lambda: torch.Tensor, v_long: torch.Tensor, psi: float) -> torch.Tensor:
    """V(s_t) = ψ V^λ(s_t) + (1 - ψ) V^long(s_t) (Eq. 20), both for the same state s_t."""
    return psi * v_lambda + (1.0 - psi) * v_long                                         # Eq. 20
