"""``thick viz contexts``: what a THICK world model's contexts and high level do (paper Figs. 5, 6, 12).

For one sequence the figure shows, column by column (time):

- the input frames i_t,
- the context c_t as a heat strip (one row per unit, blue < 0 < red) with the steps of a
  context change (Λ_t > 0 in any unit) marked by a red bar above,
- for every high-level action Â one row of decoded high-level predictions
  î^c_{τ(t)-1} = o^c(c_t, ẑ_{τ(t)-1}) — the situation the model expects just before the
  next context change — with a red outline on the row of the most likely Â (prior P).

Data flows one way: frames -> world model (observe, Alg. 1 for all Â) -> image.
"""
from __future__ import annotations

import numpy as np
import torch

from thick_agents.viz.images import decode_coarse, label_strip

TILE = 48


def _tile(img: np.ndarray, size: int = TILE) -> np.ndarray:
    import cv2

    return cv2.resize(np.asarray(img, np.uint8), (size, size), interpolation=cv2.INTER_NEAREST)


def _heat(values: np.ndarray, width: int, row_px: int = 6) -> np.ndarray:
    """(C,) in [-1, 1] -> (C*row_px, width, 3): red positive, blue negative."""
    v = np.clip(values, -1, 1)[:, None, None]
    rgb = np.concatenate([255 * np.clip(v, 0, 1), np.zeros_like(v), 255 * np.clip(-v, 0, 1)], -1)
    rgb = 255 - (255 - rgb) * np.abs(v)  # white at 0
    return np.repeat(np.repeat(rgb.astype(np.uint8), row_px, 0), width, 1)


@torch.no_grad()
def context_figure(wm, episode: dict, start: int = 0, steps: int = 16,
                   events: dict[str, np.ndarray] | None = None) -> tuple[np.ndarray, dict]:
    """Render the figure for ``episode`` (arrays ``(T, ...)`` in the replay's convention)
    from step ``start`` for ``steps`` steps; ``events`` (name -> bool ``(T,)``, e.g. the key
    pickup) adds one marked row per event under the context changes. Returns ``(image, data)``;
    ``data`` holds the raw arrays (contexts, change flags, prior over Â) for inspection."""
    if wm.high_level is None:
        raise ValueError("this world model has no contexts (flat RSSM): train a THICK model")
    wm.eval()
    batch = {k: v[None] for k, v in episode.items()}
    posts, _ = wm.observe(batch, sample=False, noise=False)
    from thick_agents.world_model.abstract import abstract_step_all
    from thick_agents.world_model.gatel0rd import context_changed

    sl = slice(start, start + steps)
    c, z = posts["c"][0, sl], posts["z"][0, sl]
    changes = context_changed(posts["gate"])[0, sl].cpu().numpy()
    pred = abstract_step_all(wm, c, z)                                    # (T, n_A, ...)
    nA = pred["z_before"].shape[1]
    images = decode_coarse(wm, c.unsqueeze(1).expand(-1, nA, -1), pred["z_before"])  # (T, n_A, S, S, 3)
    prior = pred["prior"].cpu().numpy()
    frames = episode["image"][sl]
    T = len(frames)
    width = T * TILE
    cols = [_tile(f) for f in frames]
    rows = [label_strip(width, "input i_t"), np.concatenate(cols, 1)]
    marks = np.full((6, width, 3), 255, np.uint8)
    for t in np.flatnonzero(changes):
        marks[:, t * TILE:(t + 1) * TILE] = (220, 30, 30)
    heat = np.concatenate([_heat(c[t].cpu().numpy(), TILE) for t in range(T)], 1)
    rows += [label_strip(width, "context c_t (red bar: context change)"), marks, heat]
    for name, flags in (events or {}).items():
        bar = np.full((6, width, 3), 255, np.uint8)
        for t in np.flatnonzero(np.asarray(flags, bool)[sl]):
            bar[:, t * TILE:(t + 1) * TILE] = (30, 120, 30)
        rows += [label_strip(width, f"event: {name} (green)"), bar]
    best = prior.argmax(-1)
    for a in range(nA):
        tiles = []
        for t in range(T):
            tile = _tile(images[t, a])
            if best[t] == a:
                tile[:2], tile[-2:], tile[:, :2], tile[:, -2:] = (220, 30, 30), (220, 30, 30), (220, 30, 30), (220, 30, 30)
            tiles.append(tile)
        rows += [label_strip(width, f"high level, A={a}: predicted state before the next change"), np.concatenate(tiles, 1)]
    image = np.concatenate(rows, 0)
    return image, {"contexts": c.cpu().numpy(), "changes": changes, "prior": prior}


def load_world_model(path: str):
    """The world model in ``path``: a ``world_model.pt`` (``thick train-world-model``) or an
    agent zip (``thick train``'s ``model.zip``, whose policy holds one)."""
    import zipfile
    from pathlib import Path

    from thick_agents.world_model.thick_world_model import ThickWorldModel

    if Path(path).is_file() and zipfile.is_zipfile(path):
        try:
            with zipfile.ZipFile(path) as archive:
                is_agent = "data" in archive.namelist()
        except zipfile.BadZipFile:
            is_agent = False
        if is_agent:
            from thick_agents.train import load_agent

            return load_agent(path, device="cpu").world_model
    return ThickWorldModel.load(path)


def viz_contexts(model_path: str, env_id: str, out: str = "runs/contexts.png", steps: int = 16, seed: int = 0,
                 policy: str = "auto", tensorboard_dir: str | None = None) -> dict:
    """Collect ``steps`` env steps (the task's scripted policy where there is one, else random),
    take the longest episode,
    draw the figure to ``out`` and, with ``tensorboard_dir``, log it as an image."""
    import gymnasium as gym

    import thick_envs  # noqa: F401
    from thick_agents.data.collect import collect
    from thick_agents.viz.images import save_png

    wm = load_world_model(model_path)
    env = gym.make(env_id, image_size=wm.cfg.data.image_size)
    act = None
    if policy in ("auto", "scripted"):
        try:
            from thick_envs.minihack.scripted import make_scripted_policy

            act = make_scripted_policy(env_id, noise=0.1, seed=seed)
        except (ValueError, ImportError):
            if policy == "scripted":
                raise
    replay = collect(env, steps, **({"policy": act} if act else {}), seed=seed)
    # the longest episode collected (tasks with short episodes, e.g. the corridor, end several)
    episode = max(replay.all_episodes(), key=lambda e: len(e["image"]))
    image, data = context_figure(wm, episode, 0, min(steps, len(episode["image"])))
    path = save_png(out, image)
    if tensorboard_dir:
        from torch.utils.tensorboard import SummaryWriter

        with SummaryWriter(tensorboard_dir) as writer:
            writer.add_image("contexts", image, dataformats="HWC")
    return {"png": str(path), "changes": int(data["changes"].sum()), "steps": len(data["changes"])}
