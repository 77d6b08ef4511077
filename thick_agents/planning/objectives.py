"""Low-level planning objective of THICK PlaNet (Eqs. 23-24).

The CEM planner (``cem.py``) maximises, over low-level action sequences,
``Σ_{t'} r̂_{t'} + κ · sim(z_{t'}, ẑ^goal)`` (Eq. 23), where ``sim`` is the cosine
similarity of the *logits* of the categorical state distributions (Eq. 24).
"""
from __future__ import annotations

import torch

__all__ = ["SIMILARITIES", "goal_similarity", "logit_cosine_similarity", "prob_cosine_similarity", "subgoal_return"]


def logit_cosine_similarity(logits: torch.Tensor, goal_logits: torch.Tensor, eps: float = 1e-8) -> torch.Tensor:
    """Eq. 24: cosine similarity of the flattened logits of two categorical states.

    Args:
        logits: ``(..., n_cat, n_cls)`` logits l_t of the distribution that produced z_t.
        goal_logits: ``(..., n_cat, n_cls)`` logits l^goal of the subgoal distribution;
            broadcastable against ``logits`` (e.g. ``(n_cat, n_cls)`` for one goal).
    Returns:
        ``(...)`` similarity in [0, 1].

    The logits are taken as *normalised* logits, i.e. log-probabilities
    ``log_softmax(l)`` per categorical. Every entry is then <= 0, so the dot product
    of two such vectors is >= 0 and the cosine lies in [0, 1] -- the property the
    paper states for Eq. 24 (raw, unnormalised logits could give negative cosines).
    Normalising also makes sim = 1 whenever both states come from the same
    distribution, whatever per-categorical offset the raw logits carry, which is
    the paper's motivation for comparing logits instead of samples.
    """
    l = torch.log_softmax(logits, dim=-1).flatten(-2)            # (..., n_cat*n_cls), all <= 0
    g = torch.log_softmax(goal_logits, dim=-1).flatten(-2)
    dot = (l * g).sum(-1)                                         # Eq. 24 numerator l_t · l^goal
    norm = l.norm(dim=-1) * g.norm(dim=-1)                        # Eq. 24 denominator ||l_t|| ||l^goal||
    return (dot / norm.clamp_min(eps)).clamp(0.0, 1.0)            # Eq. 24 (clamp: rounding only)


def prob_cosine_similarity(logits: torch.Tensor, goal_logits: torch.Tensor, eps: float = 1e-8) -> torch.Tensor:
    """Eq. 24 as the authors' release computes it (``hl_mcts.cat_prob_cosine_sim_seq``, its
    default ``hl_goal_distance: logit``): per categorical, the cosine similarity of the class
    *probabilities* softmax(l_t) and softmax(l^goal); then the mean over the categoricals.
    ``(..., n_cat, n_cls)`` -> ``(...)`` in [0, 1].

    An uncertain (flat) state scores low against a confident goal (1/sqrt(n_cls) for a one-hot
    one); against the same goal the cosine of log-probabilities (:func:`logit_cosine_similarity`)
    gives a flat state ~0.94 (8 classes), close to a near match, since all the goal's unlikely
    classes share one large negative value."""
    p = torch.softmax(logits, dim=-1)
    g = torch.softmax(goal_logits, dim=-1)
    cos = (p * g).sum(-1) / (p.norm(dim=-1) * g.norm(dim=-1)).clamp_min(eps)   # (..., n_cat)
    return cos.mean(-1).clamp(0.0, 1.0)


SIMILARITIES = {"probs": prob_cosine_similarity, "log_probs": logit_cosine_similarity}


def goal_similarity(kind: str):
    """The sim of Eq. 24 named by the preset field ``subgoal_similarity``."""
    if kind not in SIMILARITIES:
        raise ValueError(f"subgoal_similarity must be one of {tuple(SIMILARITIES)}, got {kind!r}")
    return SIMILARITIES[kind]


def subgoal_return(rewards: torch.Tensor, similarities: torch.Tensor, kappa: float = 0.025) -> torch.Tensor:
    """Eq. 23 objective for N candidate action sequences.

    Args:
        rewards: ``(N, H)`` predicted rewards r̂_{t'} along each imagined trajectory.
        similarities: ``(N, H)`` sim(z_{t'}, ẑ^goal) (Eq. 24) of the same imagined states.
        kappa: long-horizon scale κ (Table 1: 0.025).
    Returns:
        ``(N,)`` return ``Σ_{t'} (r̂_{t'} + κ · sim_{t'})``: as in Eq. 23 the similarity
        term sits inside the sum, so it is counted at *every* step of the horizon,
        not only at the last one.
    """
    if rewards.shape != similarities.shape:
        raise ValueError(f"rewards {tuple(rewards.shape)} and similarities {tuple(similarities.shape)} differ")
    return (rewards + kappa * similarities).sum(-1)               # Eq. 23
