"""A tiny synthetic task with a hidden bit that flips at known times (for the tests).

A ring of ``n_cells`` cells drawn as a 32x32 image: the agent is a white block in its cell,
the switch (cell 0) a grey mark. Actions: left / right. A hidden bit b flips whenever the
agent arrives on the switch. A lamp (top bar) shows b's colour (red / blue) only while the
agent stands on the lamp cell (``n_cells // 2``) and is dark grey otherwise, so predicting the
lamp needs a memory of b that changes exactly at the flips.
"""
from __future__ import annotations

import numpy as np

COLOURS = np.array([[255, 0, 0], [0, 0, 255]], np.uint8)


def render(x: int, bit: int, n_cells: int, size: int = 32) -> np.ndarray:
    img = np.zeros((size, size, 3), np.uint8)
    w = size // n_cells
    img[0:8] = COLOURS[bit] if x == n_cells // 2 else 60       # lamp
    img[10:14, 0:w] = 128                                       # switch mark, cell 0
    img[16:30, x * w:(x + 1) * w] = 255                         # agent
    return img


def make_batch(rng: np.random.Generator, B: int, T: int, n_cells: int = 4, size: int = 32) -> dict:
    """A batch in ThickWorldModel format plus ``flip`` ``(B, T)`` bool (b flipped at step t),
    ``bit`` and ``pos`` ``(B, T)``. One episode per row (is_first at step 0, never terminal)."""
    image = np.zeros((B, T, size, size, 3), np.uint8)
    action = np.zeros((B, T, 2), np.float32)
    flip = np.zeros((B, T), bool)
    bit = np.zeros((B, T), np.int64)
    pos = np.zeros((B, T), np.int64)
    for b in range(B):
        x, hb = int(rng.integers(1, n_cells)), int(rng.integers(2))
        for t in range(T):
            if t > 0:
                a = int(rng.integers(2))
                action[b, t, a] = 1.0                               # a_{t-1} is stored at t
                x = (x + (1 if a else -1)) % n_cells
                if x == 0:
                    hb ^= 1
                    flip[b, t] = True
            image[b, t] = render(x, hb, n_cells, size)
            bit[b, t], pos[b, t] = hb, x
    is_first = np.zeros((B, T), bool)
    is_first[:, 0] = True
    return dict(image=image, action=action, reward=np.zeros((B, T), np.float32), is_first=is_first,
                is_terminal=np.zeros((B, T), bool), flip=flip, bit=bit, pos=pos)
