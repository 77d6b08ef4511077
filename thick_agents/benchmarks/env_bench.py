"""``thick bench env``: steps/s of each registered task next to its raw backend.

Both are stepped with random actions after a warm-up, in alternating rounds inside one
process (these machines are noisy), and the best round of each is kept. ``overhead`` is
``raw_steps_per_s / steps_per_s``: 1.0 means the registered env (Gymnasium wrappers,
our wrapper logic, image resize) costs nothing over the backend.
"""
from __future__ import annotations

import time
from typing import Iterable

import gymnasium as gym

import thick_envs


def steps_per_second(env: gym.Env, n_steps: int, seed: int = 0) -> float:
    """Random-action steps per second, resets included (they are part of RL's cost)."""
    env.action_space.seed(seed)
    env.reset(seed=seed)
    start = time.perf_counter()
    for _ in range(n_steps):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()
    return n_steps / (time.perf_counter() - start)


def bench_env(env_id: str, steps: int = 300, warmup: int = 30, rounds: int = 3) -> dict:
    raw = thick_envs.make_raw_backend(env_id)
    wrapped = gym.make(env_id)
    try:
        steps_per_second(raw, warmup)
        steps_per_second(wrapped, warmup)
        raw_rates, rates = [], []
        for r in range(rounds):
            raw_rates.append(steps_per_second(raw, steps, seed=r))
            rates.append(steps_per_second(wrapped, steps, seed=r))
    finally:
        raw.close()
        wrapped.close()
    raw_best, best = max(raw_rates), max(rates)
    return {
        "id": env_id,
        "raw_steps_per_s": round(raw_best, 1),
        "steps_per_s": round(best, 1),
        "overhead": round(raw_best / best, 3),
    }


def run(env_ids: Iterable[str] | None = None, steps: int = 300, warmup: int = 30, rounds: int = 3,
        progress: bool = True) -> dict:
    ids = list(env_ids or thick_envs.ENV_IDS)
    unknown = [i for i in ids if i not in thick_envs.TASKS and i not in thick_envs.EXTRA_TASKS]
    if unknown:
        raise ValueError(f"unknown env id(s) {unknown}; registered: {list(thick_envs.ENV_IDS)}")
    results = []
    from tqdm import tqdm

    for env_id in tqdm(ids, desc="bench env", disable=not progress, leave=False):
        results.append(bench_env(env_id, steps=steps, warmup=warmup, rounds=rounds))
    return {"envs": results, "steps": steps, "rounds": rounds}
