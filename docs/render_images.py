"""Render the environment pictures of the documentation (docs/img/*.png) from the envs themselves.

No training: each task is reset with seed 0 and stepped with seeded random actions; a few frames of
that episode make one row of a contact sheet per task. Run from the repository root:

    python docs/render_images.py            # all suites (MiniHack and Sawyer need their extras)
    python docs/render_images.py pinpad     # one suite
"""
from __future__ import annotations

import sys
from pathlib import Path

import gymnasium as gym
import numpy as np

import thick_agents  # noqa: F401  (registers the thick/* ids)
from thick_agents.viz.images import contact_sheet, save_png

SUITES = {
    "minihack": ["thick/EscapeRoom-v0", "thick/WandOfDeath-Advanced-v0", "thick/WaterCrossing-Ring-v0",
                 "thick/KeyRoom-Fixed-S5-v0", "thick/River-v0"],
    "pinpad": ["thick/PinPadThree-v0", "thick/PinPadFour-v0", "thick/PinPadFive-v0"],
    "sawyer": ["thick/Pusher-Dense-v0", "thick/Door-v0", "thick/PickUp-v0"],
    "corridor": ["thick/Corridor-v0", "thick/Corridor-Long-v0"],
}
FRAMES, EVERY = 5, 4


def episode_frames(env_id: str) -> list[np.ndarray]:
    env = gym.make(env_id)
    env.action_space.seed(0)
    obs, _ = env.reset(seed=0)
    frames = [obs]
    for t in range(1, FRAMES * EVERY):
        obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if t % EVERY == 0:
            frames.append(obs)
        if terminated or truncated:
            break
    env.close()
    return frames[:FRAMES]


def main(names: list[str]) -> None:
    out = Path(__file__).with_name("img")
    for name in names or list(SUITES):
        rows = [(env_id.removeprefix("thick/"), episode_frames(env_id)) for env_id in SUITES[name]]
        print(save_png(out / f"{name}.png", contact_sheet(rows, tile=80)))


if __name__ == "__main__":
    main(sys.argv[1:])
