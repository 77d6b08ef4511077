"""Wrappers for the THICK tasks.

``ActionRepeat(env, repeat)``: one outer step holds ``repeat`` steps of ``env`` with the same
action; the rewards are summed, the last observation is returned, and the repeat stops at the
first ``terminated`` or ``truncated`` (so a ``TimeLimit`` inside still ends the episode on time).
Every inner step's ``(reward, info)`` is kept in ``info["substeps"]``, so whoever counts per env
step (``thick bench coverage``) can still do so. Gymnasium's and SB3's frame skips
(``MaxAndSkipObservation``, ``MaxAndSkipEnv``) max-pool the last two frames, which is Atari's
flicker fix and would blend two arm poses here; hence this one.

PinPad has its own ``action_repeat`` kwarg (a success ends its repeat inside the env, where the
tint freezes the agent); the Sawyer tasks repeat twice inside the env as the paper does, and this
wrapper repeats those agent steps on top.
"""
from __future__ import annotations

import gymnasium as gym

from .common import repeat_count


class ActionRepeat(gym.Wrapper):
    """Repeat each action ``repeat`` times (module docstring)."""

    def __init__(self, env: gym.Env, repeat: int):
        repeat = repeat_count(repeat, "repeat")
        super().__init__(env)
        self.repeat = repeat

    def step(self, action):
        total, substeps = 0.0, []
        for _ in range(self.repeat):
            obs, reward, terminated, truncated, info = self.env.step(action)
            total += float(reward)
            substeps.append((float(reward), {k: v for k, v in info.items() if k != "substeps"}))
            if terminated or truncated:
                break
        info = dict(info)
        info["substeps"] = substeps
        return obs, total, terminated, truncated, info
