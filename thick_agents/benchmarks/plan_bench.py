"""``thick bench plan``: seconds per executed action of PlaNet and THICK PlaNet, side by side.

Both agents act in the same task for ``steps`` steps (one action each, alternating, so machine
noise hits both) at the planner settings of the preset (Table 1: CEM horizon 12, 1000
candidates, top 100, 10 iterations; MCTS 100 simulations). THICK PlaNet pays for an MCTS only
when it replans (episode start, context change, at most every I = 3 steps); the figure is the
mean over all executed actions, and ``high_level_plans`` says how many there were. Untrained
models are used unless ``models`` names saved agents (a trained THICK model changes context
more rarely than an untrained one, so untrained timings are an upper bound for THICK PlaNet).
``ratio`` = THICK / flat s_per_action.
"""
from __future__ import annotations

import time

import numpy as np

from thick_agents.registry import algo_names

PLANNERS = tuple(reversed(algo_names("planner")))  # flat first: ("planet", "thick-planet")


def bench(algos: list[str] | None = None, preset: str = "cpu-small", env_id: str = "thick/Door-v0", steps: int = 50,
          device: str = "auto", seed: int = 0, models: dict | None = None, overrides: dict | None = None) -> dict:
    import gymnasium as gym

    from thick_agents.train import algo_class, load_agent

    algos = list(algos or PLANNERS)
    unknown = [a for a in algos if a not in PLANNERS]
    if unknown:
        raise ValueError(f"unknown algos={unknown}; choose from {list(PLANNERS)}")
    agents, envs_, obs, state, start, times = {}, {}, {}, {}, {}, {}
    for algo in algos:
        path = (models or {}).get(algo)
        agent = (load_agent(path, device=device) if path else
                 algo_class(algo)(env_id, preset=preset, seed=seed, device=device, **(overrides or {})))
        agent.policy.record_subgoals = True
        agents[algo], envs_[algo] = agent, gym.make(env_id)
        obs[algo], _ = envs_[algo].reset(seed=seed)
        state[algo], start[algo], times[algo] = None, np.ones(1, bool), []
    for _ in range(steps):
        for algo, agent in agents.items():
            tic = time.perf_counter()
            action, state[algo] = agent.predict(obs[algo][None], state=state[algo], episode_start=start[algo],
                                                deterministic=True)
            times[algo].append(time.perf_counter() - tic)
            obs[algo], _, terminated, truncated, _ = envs_[algo].step(action[0])
            start[algo] = np.array([terminated or truncated])
            if terminated or truncated:
                obs[algo], _ = envs_[algo].reset()
    results = []
    for algo, agent in agents.items():
        cfg = agent.cfg
        row = {"algo": algo, "s_per_action": round(float(np.mean(times[algo])), 4),
               "episode_50_steps_s": round(float(np.mean(times[algo])) * 50, 1), "actions": steps,
               "preset": cfg.name, "env": env_id, "trained": bool((models or {}).get(algo)),
               "cem": {"horizon": cfg.planner.cem_horizon, "candidates": cfg.planner.cem_candidates,
                       "top_k": cfg.planner.cem_top_k, "iterations": cfg.planner.cem_iterations}}
        if agent.THICK:
            row["high_level_plans"] = len(agent.policy.subgoal_log)
            row["mcts_simulations"] = cfg.planner.mcts_simulations
        results.append(row)
        envs_[algo].close()
        if agent.env is not None:                       # a loaded agent holds no env
            agent.env.close()
    out = {"results": results}
    by = {r["algo"]: r["s_per_action"] for r in results}
    if "planet" in by and "thick-planet" in by:
        out["ratio"] = round(by["thick-planet"] / by["planet"], 3)
    return out
