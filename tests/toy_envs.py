"""Tiny pixel tasks that an agent can learn in a minute or two on CPU (learning tests)."""
import gymnasium as gym
import numpy as np
from gymnasium import spaces

from envs.common import validate_action


class TwoGoalCorridor(gym.Env):
    """A 1-D corridor of ``length`` cells drawn as a 32x32 image. The agent (white) starts
    in the middle; the goal (green) is at the left or the right end, drawn each episode.
    Actions: 0 left, 1 right. Reward +1 and termination on reaching the goal, termination
    with 0 at the other end; truncation after ``max_steps``.

    A constant action succeeds half of the time and a uniformly random policy about a
    third; going towards the goal succeeds always. Learning it needs the image.
    """

    metadata = {"render_modes": ["rgb_array"]}

    def __init__(self, length: int = 5, max_steps: int = 8, image_size: int = 32, render_mode=None):
        self.length, self.max_steps, self.size = length, max_steps, image_size
        self.observation_space = spaces.Box(0, 255, (image_size, image_size, 3), np.uint8)
        self.action_space = spaces.Discrete(2)
        self.render_mode = render_mode
        self.pos, self.goal, self.t = length // 2, 0, 0

    def _obs(self):
        img = np.zeros((self.size, self.size, 3), np.uint8)
        w = self.size // self.length
        img[6:26, self.goal * w:(self.goal + 1) * w, 1] = 220
        img[10:22, self.pos * w + 1:(self.pos + 1) * w - 1] = 255
        return img

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.pos, self.t = self.length // 2, 0
        self.goal = 0 if self.np_random.random() < 0.5 else self.length - 1
        return self._obs(), {"success": False}

    def step(self, action):
        action = validate_action(self.action_space, action)
        self.t += 1
        self.pos = int(np.clip(self.pos + (1 if action == 1 else -1), 0, self.length - 1))
        success = self.pos == self.goal
        at_end = self.pos in (0, self.length - 1)
        truncated = self.t >= self.max_steps and not at_end
        return self._obs(), float(success), at_end, truncated, {"success": success}

    def render(self):
        return self._obs()
