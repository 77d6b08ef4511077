"""Offline datasets for zero-shot planning (``thick collect``; paper Sec. 3.3).

The paper trains its MPC models on 1M steps collected by Plan2Explore. This toolkit ships
cheaper exploring policies (Plan2Explore itself is not implemented yet):

- ``sticky-random`` (default): a uniformly random action, repeated with probability
  ``repeat_prob`` at each step (mean run length 1 / (1 - p) = 5 steps at p = 0.8). Persistent
  actions carry a Sawyer arm or a NetHack hero much further from the start than i.i.d. noise,
  so the data covers pushes, door touches and grasps that a random walk almost never reaches.
- ``random``: i.i.d. uniform actions.
- ``scripted``: MiniHack only; the task's scripted solver with ``noise`` random actions
  (``envs/minihack/scripted.py``) -- near-expert data, for debugging models, not for claims
  about zero-shot planning from exploration.

A dataset is a folder of ``.npz`` episodes in the replay's format (``replay.py``) plus
``dataset.json`` (env id, explorer, steps, image size, seed, returns). Episodes are written
as they finish, so an interrupted collection keeps what it had; running the same command
again appends to the folder.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

EXPLORERS = ("sticky-random", "random", "scripted")


class StickyRandomPolicy:
    """Uniform random actions, each kept with probability ``repeat_prob`` at the next step."""

    def __init__(self, repeat_prob: float = 0.8, seed: int | None = None):
        if not 0.0 <= repeat_prob < 1.0:
            raise ValueError(f"repeat_prob must be in [0, 1), got {repeat_prob}")
        self.repeat_prob = float(repeat_prob)
        self.rng = np.random.default_rng(seed)
        self._last: Any = None

    def __call__(self, obs: np.ndarray, env) -> Any:
        if self._last is None or self.rng.random() >= self.repeat_prob:
            self._last = env.action_space.sample()
        return self._last


def make_explorer(name: str, env_id: str, seed: int = 0, repeat_prob: float = 0.8, noise: float = 0.2):
    if name == "sticky-random":
        return StickyRandomPolicy(repeat_prob, seed)
    if name == "random":
        from thick_agents.collect import random_policy

        return random_policy
    if name == "scripted":
        from envs.minihack.scripted import make_scripted_policy

        return make_scripted_policy(env_id, noise=noise, seed=seed)
    raise ValueError(f"unknown explorer {name!r}; choose one of {', '.join(EXPLORERS)}")


def collect_dataset(env_id: str, steps: int, out: str | Path, explorer: str = "sticky-random", image_size: int = 64,
                    seed: int = 0, repeat_prob: float = 0.8, noise: float = 0.2, progress: bool = True) -> dict:
    """Collect ``steps`` env steps of ``env_id`` with an exploring policy into the folder ``out``."""
    import gymnasium as gym

    import envs  # noqa: F401
    from thick_agents.collect import collect
    from thick_agents.replay import SequenceReplay

    if steps < 1:
        raise ValueError(f"steps must be positive, got {steps}")
    out = Path(out)
    policy = make_explorer(explorer, env_id, seed, repeat_prob, noise)
    env = gym.make(env_id, image_size=image_size)
    replay = SequenceReplay(capacity=10 ** 12, seed=seed)
    if out.is_dir() and any(out.glob("*.npz")):
        replay.load(out)                     # appending: keep the numbering of what is there
    before = replay.num_episodes
    interrupted = False
    try:
        collect(env, steps, policy=policy, replay=replay, seed=seed + before, progress=progress,
                on_step=lambda step, info: _flush(replay, out))
    except KeyboardInterrupt:
        interrupted = True
    finally:
        env.close()
        replay.save(out)                     # the unfinished episode too (ongoing-*.npz)
    new = replay.episodes[before:]
    returns = [float(e["reward"].sum()) for e in new]
    meta = {"env_id": env_id, "explorer": explorer, "image_size": image_size, "seed": seed,
            "repeat_prob": repeat_prob if explorer == "sticky-random" else None,
            "noise": noise if explorer == "scripted" else None,
            "episodes": replay.num_episodes, "frames": replay.num_steps,
            "steps": replay.num_steps - replay.num_episodes,     # env transitions (a frame per reset too)
            "new_episodes": len(new), "mean_return": float(np.mean(returns)) if returns else None,
            "interrupted": interrupted}
    (out / "dataset.json").write_text(json.dumps(meta, indent=2))
    return {**meta, "path": str(out)}


def _flush(replay, out: Path, every: int = 20) -> None:
    """Write finished episodes every ``every`` of them (nothing lost on a crash or Ctrl-C)."""
    if replay.num_episodes - replay._saved_upto + replay._first_index >= every:
        replay.save(out)


def read_metadata(path: str | Path) -> dict:
    meta = Path(path) / "dataset.json"
    return json.loads(meta.read_text()) if meta.is_file() else {}
