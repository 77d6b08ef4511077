"""``thick bench update``: seconds per full agent update and env steps/s of ``learn``.

A full update = world model (both levels for THICK) + actor-critic (THICK: with the
long-horizon critic and an abstract prediction per imagined state), on a replay batch of
the preset's shape. ``env_steps_per_s`` is ``learn`` end to end (acting, env, replay,
updates every ``train_every`` steps) after the prefill. Agents alternate in one process
so machine noise hits both; medians are kept; ``ratio`` = THICK / flat s_per_update.
"""
from __future__ import annotations

import statistics
import time

from thick_agents.registry import ALGORITHMS, algo_class, algo_names

ALGO_CLASSES = {name: ALGORITHMS[name].class_name for name in algo_names("dreamer")}


def _agent(algo: str, env_id: str, preset: str, seed: int, device: str, overrides: dict):
    return algo_class(algo)(env_id, preset=preset, seed=seed, device=device, **overrides)


def ready_agents(algos, env_id: str, preset: str, seed: int, device: str, overrides: dict | None) -> dict:
    """One agent per algorithm with a filled replay, ready to ``train()``: a prefill of one
    step, then ``learn(seq_len + 1)`` (which also runs the first updates)."""
    unknown = [a for a in algos if a not in ALGO_CLASSES]
    if unknown:
        raise ValueError(f"unknown algos={unknown}; choose from {list(ALGO_CLASSES)}")
    agents = {}
    for algo in algos:
        agent = _agent(algo, env_id, preset, seed, device, {**(overrides or {}), "prefill": 1})
        agent.learn(agent.cfg.data.seq_len + 1)
        agents[algo] = agent
    return agents


def bench(algos: list[str], presets: list[str], env_id: str = "thick/KeyRoom-Fixed-S5-v0", updates: int = 3,
          learn_steps: int = 50, device: str = "auto", seed: int = 0, overrides: dict | None = None) -> dict:
    results = []
    for preset in presets:
        agents = ready_agents(algos, env_id, preset, seed, device, overrides)
        times = {a: [] for a in algos}
        for _ in range(updates):
            for algo, agent in agents.items():
                start = time.perf_counter()
                agent.train()
                times[algo].append(time.perf_counter() - start)
        for algo, agent in agents.items():
            start, steps0 = time.perf_counter(), agent.num_timesteps
            agent.learn(learn_steps, reset_num_timesteps=False)
            rate = (agent.num_timesteps - steps0) / (time.perf_counter() - start)
            results.append({"preset": preset, "algo": algo, "env": env_id,
                            "s_per_update": round(statistics.median(times[algo]), 4),
                            "env_steps_per_s": round(rate, 2), "train_every": agent.cfg.loop.train_every})
            agent.env.close()
    out = {"results": results}
    by = {(r["preset"], r["algo"]): r["s_per_update"] for r in results}
    ratios = {p: round(by[(p, "thick-dreamer")] / by[(p, "dreamer")], 3) for p in presets
              if (p, "thick-dreamer") in by and (p, "dreamer") in by}
    if ratios:
        out["ratio"] = ratios[presets[0]] if len(ratios) == 1 else ratios
    return out
