"""Director's worker reaches a shown goal: success of the goal-conditioned
worker vs uniformly random actions, one JSON object.

The task (``ShownGoalCorridor``, not a registered env): a 1-D corridor of 7 cells drawn as a
32x32 image, actions left / right, no reward, no termination. A Director agent (a tiny model) is
trained on random-policy data only (``learn`` with the whole budget as prefill, then ``updates``
calls of ``train``: world model, goal autoencoder, manager and worker in imagination). Then for
every (start, target) pair at least 3 cells apart the target is *shown*: the worker's goal is set
to the world model's state h of the target image (filtered along the straight path from the start)
instead of a manager goal, and the worker gets ``budget`` = 8 steps to reach the target cell.
The random baseline is the exact probability that a uniform random walk (clipped at the walls)
visits the target within the budget (``random_walk_success``).

``thick bench director-goal [--updates 300] [--seed 0] --json`` (or ``python -m
thick_agents.benchmarks.director_goal_bench [--updates 300] [--seed 0]``)
"""
from __future__ import annotations

import argparse
import json
import time

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces

LENGTH, BUDGET, MIN_DISTANCE = 7, 8, 3
# A tiny model that learns the corridor in a few hundred updates on a CPU (not a paper preset).
TINY = dict(deter_dim=64, stoch_categoricals=8, stoch_classes=8, hidden_dim=64, cnn_depth=8, head_units=64,
            actor_units=64, critic_units=64, goal_vae_units=64, batch_size=8, seq_len=16, lr=1e-3, actor_lr=1e-3,
            critic_lr=1e-3, goal_vae_lr=1e-3, slow_target_update=20, actor_ent=0.01, predict_discount=False)


class ShownGoalCorridor(gym.Env):
    """7 cells, the agent drawn as a white block; actions 0 left, 1 right (clipped at the walls);
    reward 0, never terminates, truncated after ``max_steps``. The start cell is uniform at random,
    or ``options={"start": s}``; ``info["pos"]`` is the agent's cell."""

    metadata = {"render_modes": []}

    def __init__(self, length: int = LENGTH, max_steps: int = 12, image_size: int = 32):
        self.length, self.max_steps, self.size = length, max_steps, image_size
        self.observation_space = spaces.Box(0, 255, (image_size, image_size, 3), np.uint8)
        self.action_space = spaces.Discrete(2)
        self.pos, self.t = 0, 0

    def frame(self, pos: int) -> np.ndarray:
        img = np.zeros((self.size, self.size, 3), np.uint8)
        edges = np.linspace(0, self.size, self.length + 1).round().astype(int)
        img[self.size // 4:3 * self.size // 4, edges[pos]:edges[pos + 1]] = 255
        return img

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        start = (options or {}).get("start")
        self.pos = int(self.np_random.integers(self.length)) if start is None else int(start)
        return self.frame(self.pos), {"pos": self.pos, "is_success": False}

    def step(self, action):
        self.t += 1
        self.pos = int(np.clip(self.pos + (1 if int(action) == 1 else -1), 0, self.length - 1))
        return self.frame(self.pos), 0.0, False, self.t >= self.max_steps, {"pos": self.pos, "is_success": False}


def random_walk_success(start: int, target: int, budget: int = BUDGET, length: int = LENGTH) -> float:
    """Exact P(a uniform left/right walk from ``start``, clipped to [0, length-1], visits ``target``
    within ``budget`` steps), by dynamic programming over the not-yet-absorbed positions."""
    p = np.zeros(length)
    p[start] = 1.0
    hit = 0.0
    for _ in range(budget):
        q = np.zeros(length)
        for pos in range(length):
            for step in (-1, 1):
                q[int(np.clip(pos + step, 0, length - 1))] += 0.5 * p[pos]
        hit += q[target]
        q[target] = 0.0
        p = q
    return float(hit)


def goal_state(policy, env: ShownGoalCorridor, start: int, target: int) -> np.ndarray:
    """The world model's h ``(1, H)`` when it observes the target image, filtered along the
    straight path from ``start``: "the encoded state of a target image" that the worker is shown."""
    obs, info = env.reset(options={"start": start})
    step = 1 if target > start else 0
    state, first = None, True
    while True:
        post = policy.filter(obs[None], state, np.array([first]), deterministic=True)
        if info["pos"] == target:
            return post["h"].cpu().numpy()
        state = policy.pack_state(post, policy.to_model_action(np.array([step])), state)
        obs, _, _, _, info = env.step(step)
        first = False


def reaches(agent, env: ShownGoalCorridor, start: int, target: int, goal: np.ndarray, budget: int = BUDGET) -> bool:
    """Whether the worker, shown ``goal`` (``set_goal`` before each step), reaches ``target`` within ``budget``."""
    obs, _ = env.reset(options={"start": start})
    state, first = None, np.array([True])
    for _ in range(budget):
        if state is not None:
            state = agent.policy.set_goal(state, goal)
        else:  # the first step: a goal-holding state to start from
            state = agent.policy.set_goal(agent.policy.initial_state(1), goal)
            first = np.array([False])  # set_goal's goal would be replaced at an episode start
        action, state = agent.predict(obs[None], state=state, episode_start=first, deterministic=True)
        obs, _, _, _, info = env.step(int(action[0]))
        if info["pos"] == target:
            return True
    return False


def train_agent(updates: int = 300, seed: int = 0, data_steps: int = 600, device: str = "cpu", **overrides):
    """A Director agent trained for ``updates`` on ``data_steps`` random-policy steps."""
    from thick_agents.algorithms.director import Director

    agent = Director(ShownGoalCorridor(), seed=seed, device=device, **{**TINY, "prefill": 10 ** 9, **overrides})
    agent.learn(data_steps)            # all prefill: random actions into the replay
    for _ in range(updates):
        agent.train()
    return agent


def run(updates: int = 300, seed: int = 0, device: str = "cpu", **overrides) -> dict:
    torch.manual_seed(seed)
    start_time = time.perf_counter()
    agent = train_agent(updates, seed, device=device, **overrides)
    train_s = time.perf_counter() - start_time
    env = ShownGoalCorridor()
    pairs = [(s, g) for s in range(LENGTH) for g in range(LENGTH) if abs(s - g) >= MIN_DISTANCE]
    worker = [reaches(agent, env, s, g, goal_state(agent.policy, env, s, g)) for s, g in pairs]
    rand = [random_walk_success(s, g) for s, g in pairs]
    return {"bench": "director_goal", "updates": updates, "seed": seed, "pairs": len(pairs), "budget": BUDGET,
            "worker_success": float(np.mean(worker)), "random_success": float(np.mean(rand)),
            "train_s": round(train_s, 1), "failed_pairs": [list(p) for p, ok in zip(pairs, worker) if not ok]}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--updates", type=int, default=300)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    print(json.dumps(run(args.updates, args.seed)))


if __name__ == "__main__":
    main()
