"""Two-goal corridor: a small pixel task that world-model agents learn in minutes on a CPU.

Not a task of the paper. It is here for the demo, the learning tests and the CPU learning
comparison (docs/results/compare.md), where the paper's tasks need far more experience than 2 cores allow.

A 1-D corridor of ``length`` cells drawn across the image. The agent (white) starts in the
middle; the goal (green) is at the left or the right end, drawn at random each episode.
Actions: 0 left, 1 right. Reaching the goal gives +1 and ends the episode
(``info["success"] = True``); reaching the other end ends it with 0; otherwise the episode is
truncated after ``max_steps``. A constant action succeeds half of the time and a uniformly
random policy less often; walking towards the goal always succeeds, in ``length // 2``
steps. ``length`` is the task-horizon knob (``thick/Corridor-v0``: 5 cells,
``thick/Corridor-Long-v0``: 13 cells).
"""
from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .common import image_space, validate_action


class TwoGoalCorridorEnv(gym.Env):
    """## Description
    A 1-D corridor of ``length`` cells drawn across the image; the goal (green) is at the
    left or the right end, drawn at random each episode. Not a task of the paper: a pixel
    task world-model agents learn in minutes on a CPU (the demo, the learning tests).

    ## Action Space
    ``Discrete(2)``: 0 left, 1 right.

    ## Observation Space
    ``Box(0, 255, (S, S, 3), uint8)``: the camera image, S = ``image_size`` (default 64).

    ## Rewards
    +1 on reaching the goal end, 0 otherwise.

    ## Starting State
    The agent (white) in the middle cell; the goal side uniformly at random.

    ## Episode End
    Terminates at either end of the corridor (``info["success"]`` / ``info["is_success"]``
    True at the goal end); truncated after ``max_steps`` steps.

    ## Arguments
    ``length`` (cells, odd; 5 for ``thick/Corridor-v0``, 13 for ``thick/Corridor-Long-v0``),
    ``max_steps``, ``image_size``, ``render_mode`` (``"rgb_array"`` or None).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, length: int = 5, max_steps: int = 8, image_size: int = 64, render_mode: str | None = None):
        if length < 3 or length % 2 == 0:
            raise ValueError(f"length must be an odd number >= 3 (the agent starts in the middle), got {length}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.length, self.max_steps, self.size = int(length), int(max_steps), int(image_size)
        self.observation_space = image_space(self.size)
        self.action_space = spaces.Discrete(2)
        self.render_mode = render_mode
        self.pos, self.goal, self.t = self.length // 2, 0, 0

    def _obs(self) -> np.ndarray:
        img = np.zeros((self.size, self.size, 3), np.uint8)
        edges = np.linspace(0, self.size, self.length + 1).round().astype(int)  # cell borders
        top, bottom = self.size // 5, self.size - self.size // 5
        g0, g1 = edges[self.goal], edges[self.goal + 1]
        img[top:bottom, g0:g1, 1] = 220                                        # goal
        a0, a1 = edges[self.pos], edges[self.pos + 1]
        pad = max((a1 - a0) // 6, 0)
        img[top + self.size // 8:bottom - self.size // 8, a0 + pad:max(a1 - pad, a0 + 1)] = 255  # agent
        return img

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.pos, self.t = self.length // 2, 0
        self.goal = 0 if self.np_random.random() < 0.5 else self.length - 1
        return self._obs(), {"success": False, "is_success": False}

    def step(self, action):
        action = validate_action(self.action_space, action)
        self.t += 1
        self.pos = int(np.clip(self.pos + (1 if action == 1 else -1), 0, self.length - 1))
        success = self.pos == self.goal
        at_end = self.pos in (0, self.length - 1)
        truncated = self.t >= self.max_steps and not at_end
        return self._obs(), float(success), at_end, truncated, {"success": bool(success), "is_success": bool(success)}

    def render(self) -> np.ndarray | None:
        return self._obs() if self.render_mode == "rgb_array" else None

    @classmethod
    def raw_backend(cls, **kwargs) -> "TwoGoalCorridorEnv":
        """No backend to wrap: the env itself (for ``thick bench env``)."""
        return cls(**kwargs)
