"""A continuous-action task a CPU run learns: the two-goal corridor (``thick/Corridor-v0``) with one
action in [-1, 1] (> 0 moves right, else left), DreamerV2 and THICK Dreamer with ``cpu-small`` + the
CPU recipe (``actor_grad: auto`` = the dynamics gradient for continuous actions). Issue #43 measures
it on the code before and after the actor's dynamics gradient was fixed: run this file in each
checkout (it uses nothing that only one of them has).

    OMP_NUM_THREADS=1 .venv/bin/python docs/ab_continuous_corridor.py STEPS SEEDS [ALGO ...]

Prints one JSON object: per algorithm and seed the deterministic success rate on 20 evaluation
episodes (seeds 10000 + k) and the training seconds.
"""
from __future__ import annotations

import json
import sys
import time

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces

import thick_agents
from thick_agents.config import CPU_RECIPE


class BoxCorridor(gym.ActionWrapper):
    def __init__(self):
        super().__init__(gym.make("thick/Corridor-v0", image_size=32))
        self.action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)

    def action(self, action):
        return int(np.asarray(action, np.float32).reshape(-1)[0] > 0)


def success(agent, episodes: int = 20) -> float:
    env, wins = BoxCorridor(), 0
    for k in range(episodes):
        obs, _ = env.reset(seed=10000 + k)
        state, start, done, info = None, np.ones(1, bool), False, {}
        while not done:
            action, state = agent.predict(obs[None], state=state, episode_start=start, deterministic=True)
            obs, _, term, trunc, info = env.step(action[0])
            start, done = np.zeros(1, bool), term or trunc
        wins += bool(info.get("success"))
    return wins / episodes


def main(steps: int, seeds: int, algos: list[str]) -> dict:
    torch.set_num_threads(1)
    out = {"steps": steps, "date": time.strftime("%Y-%m-%d"), "runs": {}}
    for algo in algos:
        for seed in range(seeds):
            agent = getattr(thick_agents, algo)(BoxCorridor(), preset="cpu-small", seed=seed, device="cpu", **CPU_RECIPE)
            t0 = time.time()
            agent.learn(steps)
            out["runs"].setdefault(algo, []).append({"seed": seed, "success": success(agent),
                                                     "train_s": round(time.time() - t0, 1)})
            print(json.dumps({algo: out["runs"][algo][-1]}), file=sys.stderr, flush=True)
    out["mean"] = {a: float(np.mean([r["success"] for r in rs])) for a, rs in out["runs"].items()}
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main(int(sys.argv[1]), int(sys.argv[2]), sys.argv[3:] or ["DreamerV2"])
