"""Temporal abstract prediction (Alg. 1) and K-step abstract roll-outs, batched.

From a context c_t ``(N, C)`` and stochastic state z_t ``(N, n_cat, n_cls)`` the high level
predicts, for every high-level action Â at once, the state and action just before the next
context change; the low-level coarse pathway turns them into c_τ and ẑ^c_τ.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F

from thick_agents.nn.distributions import onehot_st


def _sample_action(hl, pred: dict, sample: bool) -> torch.Tensor:
    if hl.discrete:
        return onehot_st(pred["a_logits"].unsqueeze(-2), sample).squeeze(-2)
    if sample:
        return (pred["a_mean"] + pred["a_std"] * torch.randn_like(pred["a_std"])).clamp(-1, 1)
    return pred["a_mean"]


@torch.no_grad()
def abstract_predict(wm, c: torch.Tensor, z: torch.Tensor, A: torch.Tensor, sample: bool = False,
                     noise: bool | None = None) -> dict:
    """Alg. 1 for given one-hot high-level actions ``A (..., n_A)`` and ``c (..., C)``,
    ``z (..., n_cat, n_cls)`` with the same leading dims. Returns a dict of ``(...)``-led tensors:
    ``c`` = c_τ, ``z`` = ẑ^c_τ, ``z_before`` = ẑ_{τ-1} (``z_before_logits`` its logits, the subgoal
    l^goal of Eq. 24), ``a_before`` = â_{τ-1}, ``delta`` = Δτ̂ (Eq. 16:
    drawn with ``sample`` where the Δτ head is a distribution, ``hl_time_dist='pos_normal'``, as the
    release imagines; else the mode, also ``delta_mode``),
    ``reward_gamma`` = r̂^γ_{t:τ}, ``reward`` = r̂^c_τ and ``discount`` = γ̂^c_τ (where predicted).
    ``noise``: the gate noise of c_τ's step (None: the preset's, see ``GateL0RDCell``)."""
    hl, rssm = wm.high_level, wm.rssm
    pred = hl.predict(A, c, z)                                    # Alg. 1 lines 3-6
    z_before = onehot_st(pred["z_logits"], sample)               # ẑ_{τ-1}
    a_before = _sample_action(hl, pred, sample)                  # â_{τ-1}
    c_tau, _ = rssm.context_step(a_before, c, z_before, noise)   # line 7, Eq. 2
    zc_logits = rssm.coarse_prior(a_before, c_tau, z_before)     # line 8, Eq. 5
    z_tau = onehot_st(zc_logits, sample)
    out = {"c": c_tau, "z": z_tau, "z_before": z_before, "z_before_logits": pred["z_logits"], "a_before": a_before,
           "delta": hl.sample_delta(pred, sample), "delta_mode": pred["delta"], "reward_gamma": pred["reward"]}
    out.update(wm.coarse_heads.scalars(torch.cat([c_tau, z_tau.flatten(-2)], -1)))  # line 9, Eq. 8
    return out


@torch.no_grad()
def abstract_step_all(wm, c: torch.Tensor, z: torch.Tensor, sample: bool = False, noise: bool | None = None) -> dict:
    """Alg. 1 for every high-level action: ``c (N, C)``, ``z (N, n_cat, n_cls)`` -> dict of
    ``(N, n_A, ...)`` tensors (as ``abstract_predict``) plus ``prior`` = P(Â | c, z) ``(N, n_A)``."""
    nA = wm.high_level.n_actions
    N = c.shape[0]
    A = torch.eye(nA, device=c.device).expand(N, nA, nA)
    out = abstract_predict(wm, c.unsqueeze(1).expand(N, nA, c.shape[-1]),
                           z.unsqueeze(1).expand(N, nA, *z.shape[1:]), A, sample, noise)
    out["prior"] = wm.high_level.prior_logits(c, z).softmax(-1)     # Eq. 15
    return out


@torch.no_grad()
def abstract_rollout(wm, c: torch.Tensor, z: torch.Tensor, K: int, actions: torch.Tensor | None = None,
                     sample: bool = False) -> dict:
    """K-step temporal abstract roll-out from ``c (N, C)``, ``z (N, n_cat, n_cls)``.

    ``actions``: high-level action indices ``(N, K)`` (e.g. from a planner); None samples
    Â_k ~ P(Â | c, z) at every step (Alg. 1 line 2). Returns a dict of ``(N, K, ...)`` tensors
    (keys of ``abstract_predict``, plus ``A`` one-hot ``(N, K, n_A)`` and ``time`` = cumulative
    Δτ̂ ``(N, K)``)."""
    hl = wm.high_level
    steps = []
    for k in range(K):  # K abstract steps (not environment time)
        if actions is None:
            logits = hl.prior_logits(c, z)
            A = onehot_st(logits.unsqueeze(-2), True).squeeze(-2)
        else:
            A = F.one_hot(actions[:, k].long(), hl.n_actions).to(c.dtype)
        out = abstract_predict(wm, c, z, A, sample)
        out["A"] = A
        steps.append(out)
        c, z = out["c"], out["z"]
    res = {key: torch.stack([s[key] for s in steps], 1) for key in steps[0]}
    res["time"] = res["delta"].clamp(min=1.0).cumsum(1)
    return res
