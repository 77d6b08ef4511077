"""How often a replay window shows the KeyCorridor exit's reward with no sign that the key was taken
(docs/results/horizon-series.md, "Why N >= 6 fails").

The observation is a 5x5 crop around the hero, and no inventory: a taken key shows only as its
cell without the key glyph, and only while the hero is within 2 cells of it. A world model learns
that the exit needs the key only from windows that show both; the replay's windows
(``SequenceReplay.sample_window``) start anywhere, with a zero state (a window that starts in the
episode before holds this one's start). For each solved episode of a dataset (its first
``--episodes``, as the learning diagnosis reads them) with exactly one pickup, this counts, of the
``L`` windows of length ``L`` that hold the exit's reward, those that start after the last step at
which the key's cell is still in view: "blind" windows. Prints one JSON object, the blind share
per dataset and window length.

    .venv/bin/python docs/window_blindness.py runs/horizon_series/thick_KeyCorridor-L{2,4,6,8}-v0/datasets/seed0
"""
from __future__ import annotations

import argparse
import json

import gymnasium as gym
import numpy as np

import thick_envs  # noqa: F401
from thick_agents.benchmarks import learning_diagnosis as ld
from thick_agents.data.datasets import read_metadata

VIEW = 2  # the 5x5 crop's reach from the hero


def hero_path(env, actions: np.ndarray) -> list[tuple[int, int]]:
    """The hero's cell at every state of an episode replayed from ``env.reset(seed=0)``."""
    env.reset(seed=0)
    u = env.unwrapped
    path = [tuple(u.privileged_state()["agent"])]
    for a in actions[1:]:
        env.step(int(a))
        path.append(tuple(u.privileged_state()["agent"]))
    return path


def blind_share(dataset: str, lengths=(16, 50), episodes: int = 40) -> dict:
    env_id = read_metadata(dataset)["env_id"]
    eps, notes, _ = ld.annotated_episodes(dataset, episodes, env_id)
    env = gym.make(env_id, image_size=int(np.asarray(eps[0]["image"]).shape[1]))
    blind, total, used = {n: 0 for n in lengths}, {n: 0 for n in lengths}, 0
    for ep, note in zip(eps, notes, strict=True):
        if note is None or int(note["pickup"].sum()) != 1:
            continue
        used += 1
        path = hero_path(env, ld._episode_actions(ep))
        t_pick = int(np.flatnonzero(note["pickup"])[0])
        key = path[t_pick]
        last_seen = max(t for t in range(t_pick, len(path))
                        if abs(path[t][0] - key[0]) <= VIEW and abs(path[t][1] - key[1]) <= VIEW)
        t_exit = int(np.flatnonzero(np.asarray(ep["reward"]) > 0.5)[0])
        for n in lengths:
            starts = range(t_exit - n + 1, t_exit + 1)       # windows [s, s + n) that hold the reward
            blind[n] += sum(s > last_seen for s in starts)
            total[n] += len(starts)
    env.close()
    return {"env_id": env_id, "episodes": used, "blind_share": {str(n): round(blind[n] / total[n], 3) for n in lengths}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("datasets", nargs="+", help="dataset folders of KeyCorridor tasks")
    parser.add_argument("--lengths", type=int, nargs="+", default=[16, 50], help="window lengths (seq_len)")
    parser.add_argument("--episodes", type=int, default=40, help="solved episodes read per dataset")
    args = parser.parse_args()
    print(json.dumps([blind_share(d, tuple(args.lengths), args.episodes) for d in args.datasets]))


if __name__ == "__main__":
    main()
