"""``make demo`` / ``thick demo``: play every registered task with a random policy.

For each ``thick/`` id one episode is played with uniformly random actions; the demo
writes a contact sheet (evenly spaced frames of each episode, one row per task) and a
table of step rates, and prints where they are.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import envs
from thick_agents.viz import contact_sheet, pick_frames, save_png


def play_random_episode(env_id: str, seed: int = 0, max_steps: int | None = None) -> dict:
    """One random episode: its frames, return, length, success and steps/s."""
    env = gym.make(env_id)
    env.action_space.seed(seed)
    obs, _ = env.reset(seed=seed)
    frames, ret, success = [obs], 0.0, False
    limit = max_steps or env.spec.max_episode_steps
    start = time.perf_counter()
    for _ in range(limit):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        frames.append(obs)
        ret += float(reward)
        success = success or bool(info["success"])
        if terminated or truncated:
            break
    elapsed = time.perf_counter() - start
    env.close()
    steps = len(frames) - 1
    return {"id": env_id, "frames": frames, "return": ret, "length": steps, "success": success,
            "steps_per_s": steps / elapsed}


def run_demo(out: str | Path = "runs/demo", env_ids=None, seed: int = 0, frames_per_row: int = 10,
             max_steps: int | None = None) -> dict:
    from rich.console import Console
    from rich.table import Table
    from tqdm import tqdm

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    ids = list(env_ids or envs.ENV_IDS)
    episodes = []
    for env_id in tqdm(ids, desc="random episodes"):
        episodes.append(play_random_episode(env_id, seed=seed, max_steps=max_steps))

    rows = [(f"{e['id']}  return {e['return']:+.2f}  {e['length']} steps", pick_frames(e["frames"], frames_per_row))
            for e in episodes]
    sheet = save_png(out / "contact_sheet.png", contact_sheet(rows))
    summary = [{k: (round(v, 3) if isinstance(v, float) else v) for k, v in e.items() if k != "frames"}
               for e in episodes]
    table_path = out / "step_rates.json"
    table_path.write_text(json.dumps({"random_episodes": summary}, indent=2))

    table = Table(title="Random policy, one episode per task")
    for col in ("id", "steps", "return", "success", "steps/s"):
        table.add_column(col, justify="right" if col != "id" else "left")
    for e in summary:
        table.add_row(e["id"], str(e["length"]), f"{e['return']:+.2f}", str(e["success"]), f"{e['steps_per_s']:.0f}")
    console = Console()
    console.print(table)
    console.print(f"contact sheet: {sheet}\nstep rates:    {table_path}")
    return {"contact_sheet": str(sheet), "table": str(table_path), "episodes": summary}
