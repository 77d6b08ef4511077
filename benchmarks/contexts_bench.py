"""``thick bench contexts``: context quality as in the paper's Table 2.

1. Collect a dataset with the task's scripted policy plus epsilon-noise
   (``envs/minihack/scripted.py``), recording the steps at which an item was picked up
   (``info["item_picked_up"]``).
2. Train a THICK world model on it for ``updates`` updates (both levels).
3. Filter every episode with the trained C-RSSM (deterministic gates) and report
   ``pickup_change_pct``: the percentage of pickups with a context change within ±1 step,
   and ``change_rate``: the fraction of steps with a context change (Λ_t > 0 in any unit),
   the first step of each episode (where the context is initialised) left out.

The paper's fully trained models reach 91.4 % (KeyRoom) and 97.1 % (WaterCrossing).
"""
from __future__ import annotations

import time

import gymnasium as gym
import numpy as np
import torch

from thick_agents.config import load_preset
from stable_baselines3.common.utils import get_device


class RecordPickups(gym.Wrapper):
    """Marks, per episode and step, whether an item was picked up; resets the policy."""

    def __init__(self, env: gym.Env, policy):
        super().__init__(env)
        self.policy, self.pickups = policy, []

    def reset(self, **kwargs):
        self.policy.reset()
        self.pickups.append([False])
        return self.env.reset(**kwargs)

    def step(self, action):
        out = self.env.step(action)
        self.pickups[-1].append(bool(out[4].get("item_picked_up", False)))
        return out


def collect_scripted(env_id: str, steps: int, noise: float, seed: int, image_size: int):
    """-> (SequenceReplay, per finished episode a bool array marking its pickup steps)."""
    from envs.minihack.scripted import make_scripted_policy
    from thick_agents.collect import collect

    policy = make_scripted_policy(env_id, noise=noise, seed=seed)
    env = RecordPickups(gym.make(env_id, image_size=image_size), policy)
    replay = collect(env, steps, policy=policy, seed=seed)
    env.close()
    return replay, [np.array(p, bool) for p in env.pickups[: replay.num_episodes]]


def context_changes(model, episode: dict) -> np.ndarray:
    """Bool ``(T,)``: Λ_t > 0 in any unit, deterministic gates, for one whole episode."""
    from thick_agents.world_model.gatel0rd import context_changed

    model.eval()
    batch = {k: v[None] for k, v in episode.items()}
    with torch.no_grad():
        posts, _ = model.observe(batch, sample=False, noise=False)
    return context_changed(posts["gate"])[0].cpu().numpy()


def score(changes: list[np.ndarray], pickups: list[np.ndarray], window: int = 1) -> dict:
    hits, total, n_changes, n_steps = 0, 0, 0, 0
    for ch, pk in zip(changes, pickups):
        ch = ch.copy()
        ch[0] = False  # the context is initialised at the first step, not changed
        n_changes += int(ch[1:].sum())
        n_steps += len(ch) - 1
        for t in np.flatnonzero(pk):
            total += 1
            hits += bool(ch[max(t - window, 1): t + window + 1].any())
    return {"pickup_change_pct": round(100.0 * hits / max(total, 1), 1), "pickups": total,
            "change_rate": round(n_changes / max(n_steps, 1), 4)}


def run(env_id: str = "thick/KeyRoom-Fixed-S5-v0", steps: int = 3000, updates: int = 300, noise: float = 0.2,
        preset: str = "cpu-small", seed: int = 0, device: str = "auto", progress: bool = False, **overrides) -> dict:
    from tqdm import tqdm

    from thick_agents.world_model.thick_world_model import ThickWorldModel

    torch.manual_seed(seed)
    cfg = load_preset(preset, **overrides)
    start = time.perf_counter()
    replay, pickups = collect_scripted(env_id, steps, noise, seed, cfg.image_size)
    replay.seq_len, replay.batch_size, replay.prioritize_ends = cfg.seq_len, cfg.batch_size, cfg.prioritize_ends
    n_actions = replay.episodes[0]["action"].shape[-1]
    model = ThickWorldModel(cfg, n_actions, True, get_device(device))
    for _ in tqdm(range(updates), desc="world model", disable=not progress):
        model.train_step(replay.sample())
    changes = [context_changes(model, ep) for ep in replay.episodes]
    return {"env": env_id, **score(changes, pickups), "updates": updates, "dataset_steps": len(replay),
            "episodes": replay.num_episodes, "noise": noise, "preset": preset,
            "seconds": round(time.perf_counter() - start, 1)}
