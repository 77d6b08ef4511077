"""What each context change is worth to the world model's loss (Eq. 9), and what it costs.

For a trained THICK world model and one episode, every context change t (deterministic
gates, mode z: as ``thick bench contexts`` scores them) is suppressed in turn: the episode
is filtered again with the gate forced shut at t (c_t = c_{t-1}, Λ_t = 0; the later steps
run as the model would, and may change the context themselves). The change's **value** is
the rise of the summed per-step loss from t on, split into its terms (precise and coarse
NLLs at the preset's scales, ``kl_precise`` and ``kl_coarse``; ``coarse_image`` is the
part of the coarse NLL from the image); its **cost** is the sparsity term it pays at t
(the model's weight per unit-step times the units it opens). A change whose value stays
below its cost is one the sparsity loss would remove, all else kept.

The value of a change that does *not* exist (e.g. at an item pickup the model ignores) is
not measured here; the per-step loss terms at chosen steps (:func:`filter_losses` with no
step shut) bound what such a change could save.
"""
from __future__ import annotations

from collections import defaultdict

import numpy as np
import torch

from thick_agents.nn.conv import preprocess_image
from thick_agents.nn.distributions import categorical_kl

TERMS = ("pred", "pred_coarse", "kl_precise", "kl_coarse")


@torch.no_grad()
def filter_losses(model, episode: dict, shut: int | None = None) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray]:
    """Filter one whole ``episode`` (deterministic gates, mode z) with the gate forced shut at
    step ``shut`` (None: nowhere). Returns ``(terms, changes, units)``: per-step loss terms
    ``(T,)`` (:data:`TERMS` and ``coarse_image``), the change mask ``(T,)`` (step 0 False: the
    context is initialised there) and the number of open gate units per step ``(T,)``."""
    rssm, wmc = model.rssm, model.cfg.world_model
    model.eval()
    data = model.to_tensors({k: np.asarray(v)[None] for k, v in episode.items()
                             if k in ("image", "action", "reward", "is_first", "is_terminal")})
    image = preprocess_image(data["image"])
    embed = model.encoder(image)
    keep = (~data["is_first"]).to(embed.dtype)
    actions = data["action"] * keep[..., None]
    state, posts, z_prev = rssm.initial(1, embed.device), [], []
    for t in range(embed.shape[1]):                         # the scan of CRSSM.observe, Eqs. 2-4
        prev = rssm._reset(state, keep[:, t])
        zp = prev["z"].flatten(-2)
        z_prev.append(zp)
        off = torch.ones(1, dtype=torch.bool, device=embed.device) if t == shut else None
        c, gate, x = rssm._context(actions[:, t], prev["c"], zp, False, shut=off)
        h = rssm.gru(x, prev["h"])
        state = rssm._posterior(c, h, embed[:, t], sample=False)
        state["gate"] = gate
        posts.append(state)
    post = {k: torch.stack([p[k] for p in posts], 1) for k in posts[0]}
    prior = rssm._logits(rssm.prior_net, torch.cat([post["c"], post["h"]], -1))                 # Eq. 6
    coarse = rssm._coarse_logits(actions, post["c"], torch.stack(z_prev, 1))                   # Eq. 5
    disc = (~data["is_terminal"]).float()
    scale = {"image": wmc.image_scale, "reward": wmc.reward_scale, "discount": wmc.discount_scale}
    nll = model.heads.nll(rssm.features(post), image, data["reward"], disc)                    # Eq. 7
    cnll = model.coarse_heads.nll(rssm.coarse_features(post), image, data["reward"], disc)     # Eq. 8
    terms = {"pred": wmc.pred_scale * sum(scale[k] * v for k, v in nll.items()),
             "pred_coarse": wmc.pred_scale * sum(scale[k] * v for k, v in cnll.items()),
             "kl_precise": wmc.kl_scale * categorical_kl(post["logits"], prior),
             "kl_coarse": wmc.kl_scale * categorical_kl(post["logits"], coarse),
             "coarse_image": wmc.pred_scale * wmc.image_scale * cnll["image"]}
    terms = {k: v[0].cpu().numpy().astype(np.float64) for k, v in terms.items()}
    open_units = (post["gate"][0] > 0).sum(-1).cpu().numpy()
    changes = open_units > 0
    changes[0] = False
    return terms, changes, open_units


def episode_change_values(model, episode: dict) -> list[dict]:
    """Every change of ``episode``: ``{"t", "value", "cost", "terms": {term: rise}}``."""
    weight = float(model.sparsity_weight())
    base, changes, units = filter_losses(model, episode)
    out = []
    for t in np.flatnonzero(changes):
        forced, _, _ = filter_losses(model, episode, shut=int(t))
        rise = {k: float((forced[k][t:] - base[k][t:]).sum()) for k in (*TERMS, "coarse_image")}
        out.append({"t": int(t), "value": sum(rise[k] for k in TERMS), "cost": weight * float(units[t]),
                    "terms": rise})
    return out


def _summary(rows: list[dict]) -> dict:
    v = np.array([r["value"] for r in rows])
    return {"changes": len(rows), "value_mean": round(float(v.mean()), 3), "value_median": round(float(np.median(v)), 3),
            "cost_mean": round(float(np.mean([r["cost"] for r in rows])), 3),
            "worth_their_cost_pct": round(100.0 * float(np.mean([r["value"] > r["cost"] for r in rows])), 1),
            "terms_mean": {k: round(float(np.mean([r["terms"][k] for r in rows])), 3) for k in rows[0]["terms"]}}


def change_values(model, episodes: list[dict], marks: list[np.ndarray], cells: list[np.ndarray] | None = None,
                  window: int = 1, top: int = 8) -> dict:
    """Values and costs of all changes in ``episodes``, summarised ``by_event`` (within
    ±``window`` steps of an event in ``marks``, ``before`` the episode's first event, or
    ``after`` it) and, with ``cells`` (the agent's (x, y) per step), ``at_cell`` (the ``top``
    cells with the most changes). JSON-ready."""
    groups, at = defaultdict(list), defaultdict(list)
    for i, ep in enumerate(episodes):
        ev = np.flatnonzero(marks[i])
        for r in episode_change_values(model, ep):
            t = r["t"]
            if len(ev) and np.abs(ev - t).min() <= window:
                groups["at_event"].append(r)
            elif not len(ev) or t < ev[0]:
                groups["before"].append(r)
            else:
                groups["after"].append(r)
            if cells is not None:
                at[tuple(int(v) for v in cells[i][t])].append(r)
    out = {"sparsity_weight": round(float(model.sparsity_weight()), 4),
           "by_event": {k: _summary(v) for k, v in groups.items()}}
    if cells is not None:
        ranked = sorted(at.items(), key=lambda kv: (-len(kv[1]), kv[0]))[:top]
        out["at_cell"] = {f"{x},{y}": _summary(v) for (x, y), v in ranked}
    return out
