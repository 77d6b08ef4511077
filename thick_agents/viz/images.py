"""Pictures people would rather look at than read: contact sheets of episodes.

All images are RGB uint8 ``(H, W, 3)``; OpenCV does the drawing and the PNG writing.
"""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

LABEL_PX = 18


def label_strip(width: int, text: str) -> np.ndarray:
    import cv2

    strip = np.full((LABEL_PX, width, 3), 255, np.uint8)
    cv2.putText(strip, text, (4, LABEL_PX - 5), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    return strip


def contact_sheet(rows: Sequence[tuple[str, Sequence[np.ndarray]]], tile: int = 96, gap: int = 2) -> np.ndarray:
    """One labelled row of frames per entry: ``[(title, [frame, ...]), ...] -> (H, W, 3)``.

    Frames are scaled to ``tile`` x ``tile`` with nearest-neighbour (pixel art stays
    crisp); rows with fewer frames are padded white.
    """
    import cv2

    if not rows:
        raise ValueError("contact_sheet needs at least one row")
    n_cols = max(len(frames) for _, frames in rows)
    width = n_cols * (tile + gap) - gap
    blocks = []
    for title, frames in rows:
        row = np.full((tile, width, 3), 255, np.uint8)
        for i, frame in enumerate(frames):
            row[:, i * (tile + gap) : i * (tile + gap) + tile] = cv2.resize(
                np.asarray(frame, np.uint8), (tile, tile), interpolation=cv2.INTER_NEAREST
            )
        blocks += [label_strip(width, title), row, np.full((gap * 2, width, 3), 255, np.uint8)]
    return np.concatenate(blocks, axis=0)


def decode_coarse(wm, c, z) -> np.ndarray:
    """î^c = o^c(c, ẑ) (Eq. 8's coarse image head) as RGB uint8 ``(..., S, S, 3)`` for contexts
    ``c (..., C)`` and one-hot states ``z (..., n_cat, n_cls)``: what the model thinks a
    (predicted) state looks like, e.g. a subgoal (Fig. 16) or a high-level prediction."""
    import torch

    with torch.no_grad():
        feat = torch.cat([c, z.flatten(-2)], -1)
        image = wm.coarse_heads.decoder(feat)                                 # in [-0.5, 0.5]
        return ((image.clamp(-0.5, 0.5) + 0.5) * 255).round().to(torch.uint8).cpu().numpy()


def decode_precise(wm, states: dict) -> np.ndarray:
    """î = o(s) (Eq. 7's image head) as RGB uint8 ``(..., S, S, 3)`` for latent states ``states``
    (``{c, h, z}`` of ``(...)``-led tensors, e.g. an imagined roll-out ``(B, T, ...)``): what the
    model expects to see, e.g. along a planner's imagined plan."""
    import torch

    with torch.no_grad():
        image = wm.heads.decoder(wm.rssm.features(states))                   # in [-0.5, 0.5]
        return ((image.clamp(-0.5, 0.5) + 0.5) * 255).round().to(torch.uint8).cpu().numpy()


def pick_frames(frames: Sequence[np.ndarray], n: int) -> list[np.ndarray]:
    """``n`` frames evenly spaced over an episode, first and last included."""
    if len(frames) <= n:
        return list(frames)
    idx = np.linspace(0, len(frames) - 1, n).round().astype(int)
    return [frames[i] for i in idx]


def save_png(path: str | Path, rgb: np.ndarray) -> Path:
    """Write an RGB image as PNG (creating parent folders); returns the path."""
    import cv2

    from thick_agents.atomic import atomic_path

    path = Path(path)
    with atomic_path(path) as tmp:
        if not cv2.imwrite(str(tmp), np.ascontiguousarray(rgb[..., ::-1])):
            raise OSError(f"could not write {path}")
    return path


def to_png_bytes(rgb: np.ndarray) -> bytes:
    """PNG-encode an RGB image (for ``IPython.display.Image`` or TensorBoard)."""
    import cv2

    ok, buf = cv2.imencode(".png", np.ascontiguousarray(np.asarray(rgb, np.uint8)[..., ::-1]))
    if not ok:
        raise ValueError("could not PNG-encode the image")
    return buf.tobytes()
