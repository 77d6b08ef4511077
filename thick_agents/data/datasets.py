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

from thick_agents.atomic import write_json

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
        from thick_agents.data.collect import random_policy

        return random_policy
    if name == "scripted":
        from thick_envs.minihack.scripted import make_scripted_policy

        return make_scripted_policy(env_id, noise=noise, seed=seed)
    raise ValueError(f"unknown explorer {name!r}; choose one of {', '.join(EXPLORERS)}")


def collect_dataset(env_id: str, steps: int, out: str | Path, explorer: str = "sticky-random", image_size: int = 64,
                    seed: int = 0, repeat_prob: float = 0.8, noise: float = 0.2, progress: bool = True) -> dict:
    """Collect ``steps`` env steps of ``env_id`` with an exploring policy into the folder ``out``."""
    import gymnasium as gym

    import thick_envs  # noqa: F401
    from thick_agents.data.collect import collect
    from thick_agents.data.replay import SequenceReplay

    if steps < 1:
        raise ValueError(f"steps must be positive, got {steps}")
    out = Path(out)
    from thick_agents.data.collect import action_dim
    from thick_agents.train import check_env_id

    check_env_id(env_id)
    policy = make_explorer(explorer, env_id, seed, repeat_prob, noise)
    env = gym.make(env_id, image_size=image_size)
    replay = SequenceReplay(capacity=10 ** 12, seed=seed)
    if out.is_dir() and any(out.glob("*.npz")):
        try:
            _check_appendable(out, env_id, image_size, action_dim(env.action_space))
            replay.load(out)                 # appending: keep the numbering of what is there
        except BaseException:
            env.close()
            raise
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
    write_json(out / "dataset.json", meta)
    return {**meta, "path": str(out)}


def _check_appendable(out: Path, env_id: str, image_size: int, n_actions: int) -> None:
    """A dataset holds one task at one image size: appending anything else is refused."""
    meta = read_metadata(out)
    if meta.get("env_id") not in (None, env_id):
        raise ValueError(f"{out} holds episodes of {meta['env_id']}, not {env_id}: collect into another --out")
    if meta.get("image_size") not in (None, image_size):
        raise ValueError(f"{out} holds {meta['image_size']} px episodes; collect with --image-size "
                         f"{meta['image_size']} to append, or into another --out")
    from thick_agents.data.replay import load_episode

    first = next((p for p in sorted(out.glob("*.npz")) if not p.name.startswith(".")), None)
    if first is not None:
        ep = load_episode(first)
        if ep["image"].shape[1:3] != (image_size, image_size):
            raise ValueError(f"{out} holds {ep['image'].shape[1]} px episodes; collect with --image-size "
                             f"{ep['image'].shape[1]} to append, or into another --out")
        if ep["action"].shape[1] != n_actions:
            raise ValueError(f"{out} holds episodes with {ep['action'].shape[1]}-wide actions, but {env_id} "
                             f"needs {n_actions}: were they collected on another task?")


def _flush(replay, out: Path, every: int = 20) -> None:
    """Write finished episodes every ``every`` of them (nothing lost on a crash or Ctrl-C)."""
    if replay.unsaved_episodes >= every:
        replay.save(out)


def read_metadata(path: str | Path) -> dict:
    meta = Path(path) / "dataset.json"
    if not meta.is_file():
        return {}
    try:
        data = json.loads(meta.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"{meta} is not readable JSON ({exc}); is {path} a dataset from `thick collect`?") from exc
    if not isinstance(data, dict):
        raise ValueError(f"{meta} does not describe a dataset (expected a JSON object)")
    return data
