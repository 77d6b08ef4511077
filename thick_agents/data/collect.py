"""Collect episodes from an environment into the replay's step convention.

env -> (image_t, a_{t-1}, r_t, is_first, is_terminal) steps -> ``SequenceReplay``.
Discrete actions are stored one-hot, Box actions as float32 vectors.
"""
from __future__ import annotations

from typing import Any, Callable

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from thick_agents.data.replay import SequenceReplay

Policy = Callable[[np.ndarray, gym.Env], Any]


def action_dim(space: spaces.Space) -> int:
    if isinstance(space, spaces.Discrete):
        return int(space.n)
    if isinstance(space, spaces.Box) and len(space.shape) == 1:
        return int(space.shape[0])
    raise ValueError(f"unsupported action space {space}: THICK agents take Discrete or 1-D Box actions")


def encode_action(space: spaces.Space, action: Any) -> np.ndarray:
    """Env action -> the model's float32 vector: one-hot for Discrete, the Box's bounds mapped
    to [-1, 1] (the range the actor and the planners act in) for Box."""
    if isinstance(space, spaces.Discrete):
        vec = np.zeros(space.n, np.float32)
        vec[int(np.asarray(action).reshape(())) - space.start] = 1.0
        return vec
    a = np.asarray(action, np.float32).reshape(space.shape)
    low, high = space.low.astype(np.float32), space.high.astype(np.float32)
    return (2.0 * (a - low) / (high - low) - 1.0).astype(np.float32)


def random_policy(obs: np.ndarray, env: gym.Env) -> Any:
    return env.action_space.sample()


class RecordSteps(gym.Wrapper):
    """Adds every step ``env`` takes to ``replay`` in the replay's convention (the reset's frame
    as the episode's first step; an episode closed at ``terminated`` or ``truncated``), whoever
    steps it: ``collect``'s fixed policies, or an agent that acts through an ``ActionRepeat`` above
    it (a learning explorer that acts every R steps, its dataset still one step per env step).
    ``on_step(step, info)`` sees each stored step after the first of an episode."""

    def __init__(self, env: gym.Env, replay: SequenceReplay, on_step: Callable[[dict, dict], None] | None = None):
        super().__init__(env)
        self.replay, self.on_step = replay, on_step
        self._zero_action = np.zeros(action_dim(env.action_space), np.float32)

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self.replay.add_step({"image": obs, "action": self._zero_action, "reward": 0.0, "is_first": True,
                              "is_terminal": False})
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        step = {"image": obs, "action": encode_action(self.env.action_space, action), "reward": float(reward),
                "is_first": False, "is_terminal": bool(terminated)}
        if self.on_step is not None:
            self.on_step(step, info)
        self.replay.add_step(step, last=terminated or truncated)
        return obs, reward, terminated, truncated, info


def collect(env: gym.Env | str, steps: int, policy: Policy = random_policy, replay: SequenceReplay | None = None,
            seed: int = 0, on_step: Callable[[dict, dict], None] | None = None, progress: bool = False,
            **make_kwargs) -> SequenceReplay:
    """Run ``policy`` for ``steps`` env steps, adding every step to ``replay`` (``RecordSteps``).

    ``on_step(step, info)`` sees each stored step (after the first of an episode) with the
    info the env returned with it, e.g. to record events such as item pickups.
    """
    env = gym.make(env, **make_kwargs) if isinstance(env, str) else env
    replay = replay if replay is not None else SequenceReplay(seed=seed)
    env.action_space.seed(seed)
    recorded = RecordSteps(env, replay, on_step)
    obs, info = recorded.reset(seed=seed)
    from tqdm import tqdm

    for _ in tqdm(range(steps), desc="collect", disable=not progress, leave=False):
        obs, reward, terminated, truncated, info = recorded.step(policy(obs, env))
        if terminated or truncated:
            obs, info = recorded.reset()
    return replay
