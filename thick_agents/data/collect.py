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


def collect(env: gym.Env | str, steps: int, policy: Policy = random_policy, replay: SequenceReplay | None = None,
            seed: int = 0, on_step: Callable[[dict, dict], None] | None = None, progress: bool = False,
            **make_kwargs) -> SequenceReplay:
    """Run ``policy`` for ``steps`` env steps, adding every step to ``replay``.

    ``on_step(step, info)`` sees each stored step (after the first of an episode) with the
    info the env returned with it, e.g. to record events such as item pickups.
    """
    env = gym.make(env, **make_kwargs) if isinstance(env, str) else env
    replay = replay if replay is not None else SequenceReplay(seed=seed)
    env.action_space.seed(seed)
    zero_action = np.zeros(action_dim(env.action_space), np.float32)

    def first_step(obs):
        return {"image": obs, "action": zero_action, "reward": 0.0, "is_first": True, "is_terminal": False}

    obs, info = env.reset(seed=seed)
    replay.add_step(first_step(obs))
    from tqdm import tqdm

    for _ in tqdm(range(steps), desc="collect", disable=not progress, leave=False):
        action = policy(obs, env)
        obs, reward, terminated, truncated, info = env.step(action)
        step = {"image": obs, "action": encode_action(env.action_space, action), "reward": float(reward),
                "is_first": False, "is_terminal": bool(terminated)}
        if on_step is not None:
            on_step(step, info)
        replay.add_step(step, last=terminated or truncated)
        if terminated or truncated:
            obs, info = env.reset()
            replay.add_step(first_step(obs))
    return replay
