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
    "keycorridor": [f"thick/KeyCorridor-L{n}-v0" for n in (2, 4, 6, 8, 10, 12)],   # whole levels, see below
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


def level_picture(env_id: str) -> np.ndarray:
    """The whole level at reset, drawn with MiniHack's 16 px tiles (the agent sees a 5x5 crop of it)."""
    env = gym.make(env_id)
    env.reset(seed=0)
    u = env.unwrapped
    glyphs, (ox, oy) = u._o(u._i_glyphs), u.privileged_state()["origin"]
    rows = u.privileged_state()["map"]
    tiles = u._tiles[glyphs[oy:oy + len(rows), ox:ox + max(map(len, rows))]]          # (h, w, 16, 16, 3)
    env.close()
    h, w = tiles.shape[:2]
    return tiles.transpose(0, 2, 1, 3, 4).reshape(h * 16, w * 16, 3)


def keycorridor_sheet() -> np.ndarray:
    """One labelled whole-level picture per KeyCorridor length, padded white to the longest."""
    from thick_agents.viz.images import label_strip
    from thick_envs.minihack.key_corridor import shortest_solution

    pictures = [(env_id, level_picture(env_id)) for env_id in SUITES["keycorridor"]]
    width = max(p.shape[1] for _, p in pictures) * 2
    blocks = []
    for env_id, p in pictures:
        n = gym.spec(env_id).kwargs["length"]
        big = np.repeat(np.repeat(p, 2, 0), 2, 1)
        pad = np.full((big.shape[0], width - big.shape[1], 3), 255, np.uint8)
        blocks += [label_strip(width, f"{env_id.removeprefix('thick/')}: N = {n}, shortest solution "
                                      f"{shortest_solution(n)} steps"), np.concatenate([big, pad], 1),
                   np.full((4, width, 3), 255, np.uint8)]
    return np.concatenate(blocks, 0)


def main(names: list[str]) -> None:
    out = Path(__file__).with_name("img")
    for name in names or list(SUITES):
        if name == "keycorridor":
            print(save_png(out / "keycorridor.png", keycorridor_sheet()))
            continue
        rows = [(env_id.removeprefix("thick/"), episode_frames(env_id)) for env_id in SUITES[name]]
        print(save_png(out / f"{name}.png", contact_sheet(rows, tile=80)))


if __name__ == "__main__":
    main(sys.argv[1:])
