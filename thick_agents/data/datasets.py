"""Offline datasets for zero-shot planning (``thick collect``; paper Sec. 3.3).

The paper trains its MPC models on 1M steps collected by Plan2Explore. This toolkit ships
it (``plan2explore``: the agent learns while it collects) and cheaper exploring policies.
``collect_dataset``'s ``explorer`` is one of them by name (``POLICIES``), any policy
``(obs, env) -> action``, or an explorer that learns while it collects (a
``learned_explorer.LearningExplorer``, such as
``thick_agents.algorithms.plan2explore.Plan2ExploreExplorer``; ``thick collect --explorer
plan2explore`` makes that one). The named policies:

- ``sticky-random`` (default): a uniformly random action, repeated with probability
  ``repeat_prob`` at each step (mean run length 1 / (1 - p) = 5 steps at p = 0.8). Persistent
  actions carry a Sawyer arm or a NetHack hero much further from the start than i.i.d. noise,
  so the data covers pushes, door touches and grasps that a random walk almost never reaches.
- ``random``: i.i.d. uniform actions.
- ``scripted``: MiniHack only; the task's scripted solver with ``noise`` random actions
  (``envs/minihack/scripted.py``) -- near-expert data, for debugging models, not for claims
  about zero-shot planning from exploration.

Formats (``FORMATS``; the explorer and the format are independent choices):

- ``npz`` (default): a folder of ``.npz`` episodes in the replay's format (``replay.py``) plus
  ``dataset.json`` (env id, explorer, steps, image size, seed, returns). Episodes are written
  as they finish, so an interrupted collection keeps what it had; running the same command
  again appends to the folder.
- ``minari``: a Minari dataset (``minari_format.py``: layout, dataset id, how it resumes).

``read_dataset_into`` / ``open_dataset`` read either (``dataset_format`` tells which), and
``read_metadata`` gives either's env id and image size.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from thick_envs import check_env_id

from thick_agents.atomic import write_json
from thick_agents.errors import finish_after
from thick_agents.data.collect import action_dim, collect, random_policy
from thick_agents.data.minari_format import (MinariCollection, find_minari_data, minari_metadata,
                                             read_minari_episodes)
from thick_agents.data.replay import SequenceReplay, load_episode

POLICIES = ("sticky-random", "random", "scripted")     # the fixed policies make_explorer builds by name
EXPLORERS = (*POLICIES, "plan2explore")                 # every explorer's name (``thick collect --explorer``)
FORMATS = ("npz", "minari")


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
    """The fixed exploring policy ``name`` (one of ``POLICIES``) as a policy ``(obs, env) -> action``."""
    if name == "sticky-random":
        return StickyRandomPolicy(repeat_prob, seed)
    if name == "random":
        return random_policy
    if name == "scripted":
        from thick_envs.minihack.scripted import make_scripted_policy

        return make_scripted_policy(env_id, noise=noise, seed=seed)
    if name == "plan2explore":
        raise ValueError("explorer 'plan2explore' learns while it collects: pass it as an object, a "
                         "Plan2ExploreExplorer (thick_agents.algorithms.plan2explore) with its agent's settings")
    raise ValueError(f"unknown explorer {name!r}; choose one of {', '.join(POLICIES)}, or pass a policy or an "
                     f"explorer object")


def explorer_name(explorer) -> str:
    """What a dataset records as its ``explorer``: the name, or the explorer object's ``name``
    attribute, or its function or class name."""
    if isinstance(explorer, str):
        return explorer
    return getattr(explorer, "name", None) or getattr(explorer, "__name__", None) or type(explorer).__name__


def collect_dataset(env_id: str, steps: int, out: str | Path, explorer="sticky-random", image_size: int = 64,
                    seed: int = 0, repeat_prob: float = 0.8, noise: float = 0.2, progress: bool = True,
                    format: str = "npz", detour_fraction: float = 0.0, detour: str | None = None) -> dict:
    """Collect ``steps`` env steps of ``env_id`` with an explorer into the folder ``out``, as
    ``format`` (``npz`` or ``minari``, module docstring). ``explorer``: a name of ``POLICIES``
    (``repeat_prob``: sticky-random's, ``noise``: scripted's), a policy ``(obs, env) -> action``,
    or an explorer that learns while it collects (an object with ``collect_into``, such as a
    ``learned_explorer.LearningExplorer``, to which the collection is handed). ``detour_fraction``
    (``scripted`` only): the share of episodes in which the scripted policy first tries the
    item's use without the item (``thick_envs.minihack.scripted.DetourMix``); ``detour``: which of
    the policy's detours (its ``DETOURS``; default its ``DETOUR``), kept in the metadata."""
    if hasattr(explorer, "collect_into"):
        if detour_fraction or detour:
            raise ValueError(f"detour_fraction and detour apply to the scripted explorer only, not "
                             f"{explorer_name(explorer)!r}")
        return explorer.collect_into(env_id, steps, out, image_size=image_size, seed=seed, progress=progress,
                                     format=format)
    if steps < 1:
        raise ValueError(f"steps must be positive, got {steps}")
    if format not in FORMATS:
        raise ValueError(f"unknown dataset format {format!r}; choose one of {', '.join(FORMATS)}")
    out = Path(out)
    check_env_id(env_id)
    policy = make_explorer(explorer, env_id, seed, repeat_prob, noise) if isinstance(explorer, str) else explorer
    if not callable(policy):
        raise TypeError(f"explorer must be a name ({', '.join(POLICIES)}), a policy (obs, env) -> action or an "
                        f"object with collect_into; got {type(explorer).__name__}")
    name = explorer_name(explorer)
    env = gym.make(env_id, image_size=image_size)
    if explorer == "scripted":
        from thick_envs.minihack.scripted import DetourMix

        try:
            env = DetourMix(env, policy, detour_fraction, seed, detour)
        except BaseException:
            env.close()
            raise
    elif detour_fraction or detour:
        env.close()
        raise ValueError(f"detour_fraction and detour apply to the scripted explorer only, not {name!r}")
    replay = SequenceReplay(capacity=10 ** 12, seed=seed)
    minari_out, stepped = None, env
    try:
        if format == "minari":               # the env is recorded; the episodes are staged in out
            minari_out = MinariCollection(out, env_id, image_size, name, env.action_space)
            stepped = minari_out.wrap(env)
            replay.add_episodes(minari_out.replay_episodes())   # appending: the explorer sees them too
        elif out.is_dir() and any(out.glob("*.npz")):
            check_appendable(out, env_id, image_size, action_dim(env.action_space))
            replay.load(out)                 # appending: keep the numbering of what is there
        else:
            check_not_minari(out)
    except BaseException:
        env.close()
        raise
    before = replay.num_episodes
    interrupted = False
    if minari_out is not None:
        def flush(step, info):
            minari_out.flush(every=20)
    else:
        def flush(step, info):
            _flush(replay, out)
    written: dict = {}
    failure = None
    try:
        collect(stepped, steps, policy=policy, replay=replay, seed=seed + before, progress=progress, on_step=flush)
    except KeyboardInterrupt:
        interrupted = True
    except BaseException as exc:
        failure = exc
    def save():
        nonlocal written
        if minari_out is not None:           # the unfinished episode too, then the Minari dataset
            written = minari_out.finish(env)
        else:
            replay.save(out)                 # the unfinished episode too (ongoing-*.npz)

    try:
        finish_after(failure, save, lambda full: _collect_disk_full(full, out, minari_out))
    finally:
        env.close()
    new = replay.episodes[before:]
    returns = [float(e["reward"].sum()) for e in new]
    meta = {"env_id": env_id, "explorer": name, "image_size": image_size, "seed": seed,
            "repeat_prob": repeat_prob if explorer == "sticky-random" else None,
            "noise": noise if explorer == "scripted" else None,
            "detour_fraction": detour_fraction if explorer == "scripted" else None,
            "detour": env.detour_name if explorer == "scripted" else None,
            "episodes": replay.num_episodes, "frames": replay.num_steps,
            "steps": replay.num_steps - replay.num_episodes,     # env transitions (a frame per reset too)
            "new_episodes": len(new), "mean_return": float(np.mean(returns)) if returns else None,
            "interrupted": interrupted, "format": format, **written}
    write_json(out / "dataset.json" if minari_out is None else minari_out.work / "collection.json", meta)
    return {**meta, "path": str(out)}


def _collect_disk_full(exc, out: Path, minari_out):
    """``exc`` (a ``DiskFullError``) with what the collection kept and how to go on."""
    if minari_out is not None:
        staged = len(list(minari_out.work.glob("[0-9]*.npz")))
        return exc.with_context(kept=f"{staged} finished episodes staged in {minari_out.work}, each whole; the "
                                     f"Minari dataset in {out} as it was",
                                then="free some space, then the same command again adds to them and builds it")
    episodes = len([p for p in out.glob("[0-9]*.npz")])
    return exc.with_context(kept=f"{episodes} finished episodes in {out}, each whole",
                            then="free some space, then the same command again appends to them")


def check_not_minari(out: Path) -> None:
    """An npz collection is refused where ``out`` holds a Minari dataset (it would be mixed in)."""
    if find_minari_data(out) is not None:
        raise ValueError(f"{out} holds a Minari dataset; collect with format='minari' to append to it, or "
                         f"with format='npz' into another folder (out=...)")


def check_appendable(out: Path, env_id: str, image_size: int, n_actions: int) -> None:
    """A dataset holds one task at one image size: appending anything else is refused."""
    meta = read_metadata(out)
    if meta.get("env_id") not in (None, env_id):
        raise ValueError(f"{out} holds episodes of {meta['env_id']}, not {env_id}: collect into another folder "
                         f"(out=...)")
    if meta.get("image_size") not in (None, image_size):
        raise ValueError(f"{out} holds {meta['image_size']} px episodes; collect with "
                         f"image_size={meta['image_size']} to append, or into another folder (out=...)")
    first = next((p for p in sorted(out.glob("*.npz")) if not p.name.startswith(".")), None)
    if first is not None:
        ep = load_episode(first)
        if ep["image"].shape[1:3] != (image_size, image_size):
            raise ValueError(f"{out} holds {ep['image'].shape[1]} px episodes; collect with "
                             f"image_size={ep['image'].shape[1]} to append, or into another folder (out=...)")
        if ep["action"].shape[1] != n_actions:
            raise ValueError(f"{out} holds episodes with {ep['action'].shape[1]}-wide actions, but {env_id} "
                             f"needs {n_actions}: were they collected on another task?")


def _flush(replay, out: Path, every: int = 20) -> None:
    """Write finished episodes every ``every`` of them (nothing lost on a crash or Ctrl-C)."""
    if replay.unsaved_episodes >= every:
        replay.save(out)


def dataset_format(path: str | Path) -> str:
    """``npz`` for a folder with ``dataset.json`` or ``.npz`` episodes (a ``thick collect``
    dataset, a run's ``replay/``, ``save_replay_buffer``), ``minari`` for Minari's layout
    (``metadata.json`` + episode data, or a datasets root holding one); ``npz`` otherwise, so
    a missing or empty folder gets the npz reader's message."""
    path = Path(path)
    if (path / "dataset.json").is_file() or any(path.glob("*.npz")):
        return "npz"
    return "minari" if find_minari_data(path) is not None else "npz"


def read_dataset_into(replay, path: str | Path, snapshot: dict | None = None):
    """Add every episode of the dataset at ``path`` (either format) to ``replay``; returns it.
    The one reader behind ``thick train --dataset``, ``learn_offline``, ``load_replay_buffer``
    and ``thick train-world-model --dataset``. ``snapshot`` (a run's checkpoint) is npz only."""
    if dataset_format(path) == "npz":
        return replay.load(path, snapshot=snapshot)
    if snapshot is not None:
        raise ValueError(f"{path} is a Minari dataset: a replay snapshot (a run checkpoint) names npz files")
    data = find_minari_data(path)
    replay.add_episodes(read_minari_episodes(data))
    return replay


def open_dataset(path: str | Path, snapshot: dict | None = None, **replay_kwargs):
    """A ``SequenceReplay(**replay_kwargs)`` holding the dataset at ``path`` (either format)."""
    path = Path(path)
    if not path.is_dir():
        raise FileNotFoundError(f"no replay/dataset folder at {path}")
    return read_dataset_into(SequenceReplay(**replay_kwargs), path, snapshot=snapshot)


def read_metadata(path: str | Path) -> dict:
    """What a dataset says about itself: ``env_id``, ``image_size``, ... (``dataset.json`` of
    the npz format, the env spec of a Minari dataset); ``{}`` where it says nothing."""
    if dataset_format(path) == "minari":
        return minari_metadata(find_minari_data(path))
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
