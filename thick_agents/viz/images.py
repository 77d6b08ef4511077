"""Pictures people would rather look at than read: contact sheets of episodes.

All images are RGB uint8 ``(H, W, 3)``; OpenCV does the drawing and the PNG writing.
"""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

LABEL_PX = 18


LABEL_FONT, LABEL_SCALE, LABEL_MARGIN = 0, 0.45, 4       # cv2.FONT_HERSHEY_SIMPLEX


def label_lines(width: int, text: str) -> list[str]:
    """``text`` broken at spaces into lines that fit ``width`` px at the label font (a word wider
    than the strip is cut into pieces that fit), so no label runs off the picture."""
    import cv2

    room = max(width - 2 * LABEL_MARGIN, 1)

    def fits(s: str) -> bool:
        return cv2.getTextSize(s, LABEL_FONT, LABEL_SCALE, 1)[0][0] <= room

    lines: list[str] = []
    for word in text.split():
        while not fits(word) and len(word) > 1:             # a word too wide for any line: split it
            cut = max(k for k in range(1, len(word)) if fits(word[:k]) or k == 1)
            lines.append(word[:cut])
            word = word[cut:]
        if lines and fits(f"{lines[-1]} {word}"):
            lines[-1] = f"{lines[-1]} {word}"
        else:
            lines.append(word)
    return lines or [""]


def label_strip(width: int, text: str) -> np.ndarray:
    """A white strip ``(LABEL_PX * lines, width, 3)`` with ``text`` in black, wrapped onto as many
    lines of :data:`LABEL_PX` px as it needs to fit the width (:func:`label_lines`)."""
    import cv2

    lines = label_lines(width, text)
    strip = np.full((LABEL_PX * len(lines), width, 3), 255, np.uint8)
    for i, line in enumerate(lines):
        cv2.putText(strip, line, (LABEL_MARGIN, LABEL_PX * (i + 1) - 5), LABEL_FONT, LABEL_SCALE, (0, 0, 0), 1,
                    cv2.LINE_AA)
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
