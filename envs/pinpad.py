"""VisualPinPad (Hafner et al., Director; THICK paper Sec. 3): activate pads in order.

## Description
A 16 x 14 walled grid holds N = 3, 4 or 5 coloured pads (4 x 4 blocks of cells, or
3 x 4 for five pads); the agent is a black cell. The task: step on the pads in the order
1, 2, ..., N.

## Action Space
``Discrete(5)``: 0 noop, 1 up, 2 down, 3 right, 4 left. Moving into a wall leaves the
agent in place.

## Observation Space
``Box(0, 255, (S, S, 3), uint8)``; the scene is drawn at 4 px per cell (64 x 56 px) above
an 8 px strip that shows the pads visited so far (the last N distinct steps of the
sequence), then resized to S x S with OpenCV's INTER_AREA (S = ``image_size``, default
64: no resize). The pad the agent stands on is drawn brighter.

## Rewards
+10 on the step at which the pads visited so far end with 1, 2, ..., N (stepping on a
pad appends it to the sequence; staying on, or re-entering, the same pad counts once).
Otherwise 0. After a success, for 10 steps the screen is tinted (the agent is frozen,
actions are ignored, reward 0); then the agent respawns at a random free (non-pad) cell
and the sequence clears.

## Starting State
The agent at a random free (non-pad) cell; the sequence empty.

## Episode End
Never terminates (a continual task); truncation comes from Gymnasium's TimeLimit, 2000
steps by default, settable with ``gym.make(id, max_episode_steps=L)``. Info: ``success``
and ``is_success`` (bool, True on the rewarded step), ``sequence`` (tuple of pad numbers
visited since the last clear), ``tint_steps_left`` (int).

## Arguments
``n_pads`` (3, 4 or 5), ``image_size`` (S), ``render_mode`` (``"rgb_array"`` or None),
``action_repeat`` (R, default 1 as in the paper and Director's PinPad): one agent step repeats
its action R times (stopping at a success) and returns the sum of their rewards, the last
frame and the last info; the time limit counts agent steps.
"""
from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .common import image_space, repeat_count, resize_frame, validate_action

# '#' wall, ' ' floor, digit = pad number. Rows are y (top first), columns x.
LAYOUTS: dict[int, str] = {
    3: """
################
#1111      3333#
#1111      3333#
#1111      3333#
#1111      3333#
#              #
#              #
#              #
#              #
#     2222     #
#     2222     #
#     2222     #
#     2222     #
################""",
    4: """
################
#1111      4444#
#1111      4444#
#1111      4444#
#1111      4444#
#              #
#              #
#              #
#              #
#3333      2222#
#3333      2222#
#3333      2222#
#3333      2222#
################""",
    5: """
################
#111   4444 555#
#111   4444 555#
#111   4444 555#
#111        555#
#              #
#              #
#              #
#              #
#333    2222   #
#333    2222   #
#333    2222   #
#333    2222   #
################""",
}

PAD_COLOURS = np.array(
    [
        [192, 48, 48],  # 1 red
        [48, 160, 48],  # 2 green
        [48, 64, 192],  # 3 blue
        [200, 180, 32],  # 4 yellow
        [160, 48, 176],  # 5 purple
    ],
    dtype=np.uint8,
)
FLOOR = np.array([224, 224, 224], np.uint8)
WALL = np.array([96, 96, 96], np.uint8)
AGENT = np.array([0, 0, 0], np.uint8)
TINT = np.array([255, 255, 255], np.float32)

CELL_PX = 4
STRIP_PX = 8
TINT_STEPS = 10
SUCCESS_REWARD = 10.0
# action -> (dy, dx)
MOVES = np.array([[0, 0], [-1, 0], [1, 0], [0, 1], [0, -1]], dtype=np.int64)


def parse_layout(text: str) -> np.ndarray:
    """Layout text -> (H, W) int grid: -1 wall, 0 floor, k pad k."""
    rows = [r for r in text.strip("\n").split("\n")]
    width = max(len(r) for r in rows)
    grid = np.zeros((len(rows), width), np.int64)
    for y, row in enumerate(rows):
        for x, ch in enumerate(row.ljust(width, "#")):
            grid[y, x] = -1 if ch == "#" else (int(ch) if ch.isdigit() else 0)
    return grid


def _brighten(colour: np.ndarray) -> np.ndarray:
    return np.minimum(255, colour.astype(np.int64) + 72).astype(np.uint8)


class PinPadEnv(gym.Env):
    __doc__ = __doc__
    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, n_pads: int = 3, image_size: int = 64, render_mode: str | None = None,
                 action_repeat: int = 1):
        self.action_repeat = repeat_count(action_repeat)
        if n_pads not in LAYOUTS:
            raise ValueError(f"n_pads must be one of {sorted(LAYOUTS)}, got {n_pads!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None")
        self.n_pads = n_pads
        self.image_size = int(image_size)
        self.render_mode = render_mode
        self.observation_space = image_space(self.image_size)
        self.action_space = spaces.Discrete(len(MOVES))
        self.grid = parse_layout(LAYOUTS[n_pads])
        self.target = tuple(range(1, n_pads + 1))
        self.free_cells = np.argwhere(self.grid == 0)  # (F, 2) spawn cells (y, x)
        self._backgrounds = self._draw_backgrounds()
        self.agent = self.free_cells[0].copy()
        self.sequence: list[int] = []
        self.tint_left = 0

    @classmethod
    def raw_backend(cls, **kwargs) -> "PinPadEnv":
        """PinPad has no foreign backend: the bare env, without Gymnasium's wrappers."""
        return cls(**kwargs)

    # ---- drawing -------------------------------------------------------------------
    def _draw_backgrounds(self) -> np.ndarray:
        """(N + 1, H*4, W*4, 3) scene images: index 0 no pad lit, k pad k drawn brighter."""
        h, w = self.grid.shape
        base = np.empty((h, w, 3), np.uint8)
        base[self.grid == 0] = FLOOR
        base[self.grid == -1] = WALL
        for k in range(1, self.n_pads + 1):
            base[self.grid == k] = PAD_COLOURS[k - 1]
        variants = [base]
        for k in range(1, self.n_pads + 1):
            lit = base.copy()
            lit[self.grid == k] = _brighten(PAD_COLOURS[k - 1])
            variants.append(lit)
        cells = np.stack(variants)
        return np.repeat(np.repeat(cells, CELL_PX, axis=1), CELL_PX, axis=2)

    def _frame(self) -> np.ndarray:
        """The native (56 + 8, 64, 3) frame."""
        y, x = self.agent
        pad = int(max(self.grid[y, x], 0))
        scene = self._backgrounds[pad].copy()
        scene[y * CELL_PX : (y + 1) * CELL_PX, x * CELL_PX : (x + 1) * CELL_PX] = AGENT
        width = scene.shape[1]
        strip = np.full((STRIP_PX, width, 3), 255, np.uint8)
        shown = self.sequence[-self.n_pads :]
        slot = width // self.n_pads
        for i, k in enumerate(shown):
            strip[1:-1, i * slot + 1 : (i + 1) * slot - 1] = PAD_COLOURS[k - 1]
        frame = np.concatenate([scene, strip], axis=0)
        if self.tint_left > 0:
            frame = (0.5 * frame + 0.5 * TINT).astype(np.uint8)
        return frame

    def _obs(self) -> np.ndarray:
        frame = self._frame()
        return resize_frame(frame, self.image_size)

    # ---- gym API -------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._respawn()
        return self._obs(), self._info(False)

    def _respawn(self) -> None:
        self.agent = self.free_cells[self.np_random.integers(len(self.free_cells))].copy()
        self.sequence = []
        self.tint_left = 0

    def step(self, action):
        action = validate_action(self.action_space, action)
        reward = 0.0
        for _ in range(self.action_repeat):
            r, success = self._move(action)
            reward += r
            if success:                      # the tint freezes the agent: the rest would be ignored
                break
        return self._obs(), reward, False, False, self._info(success)

    def _move(self, action: int) -> tuple[float, bool]:
        """One move (or one frozen tint step): ``(reward, success)``."""
        reward, success = 0.0, False
        if self.tint_left > 0:
            self.tint_left -= 1
            if self.tint_left == 0:
                self._respawn()
        else:
            target = self.agent + MOVES[action]
            if self.grid[target[0], target[1]] != -1:
                self.agent = target
            pad = int(self.grid[self.agent[0], self.agent[1]])
            if pad > 0 and (not self.sequence or self.sequence[-1] != pad):
                self.sequence.append(pad)
                if tuple(self.sequence[-self.n_pads :]) == self.target:
                    reward, success = SUCCESS_REWARD, True
                    self.tint_left = TINT_STEPS
        return reward, success

    def _info(self, success: bool) -> dict[str, Any]:
        return {"success": success, "is_success": success, "sequence": tuple(self.sequence), "tint_steps_left": self.tint_left}

    def render(self):
        if self.render_mode == "rgb_array":
            return self._frame()
        return None

    # ---- privileged access for scripted policies and tests -------------------------
    def privileged_state(self) -> dict[str, Any]:
        """Agent cell (y, x), the cells of each pad, the sequence so far and the tint counter."""
        return {
            "agent": tuple(int(v) for v in self.agent),
            "pads": {k: [tuple(map(int, c)) for c in np.argwhere(self.grid == k)] for k in self.target},
            "sequence": tuple(self.sequence),
            "tint_steps_left": self.tint_left,
        }
