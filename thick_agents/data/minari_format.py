"""Minari datasets: ``thick collect --format minari`` writes one, and every dataset reader
(``thick train --dataset``, ``learn_offline``, ``load_replay_buffer``, ``thick
train-world-model --dataset``) reads one through ``datasets.read_dataset_into``.

Layout of ``thick collect --format minari --out DIR`` (DIR is a Minari datasets root:
``MINARI_DATASETS_PATH=DIR`` makes ``minari.load_dataset(id)`` and ``minari list local`` see it)::

    DIR/thick/Corridor/sticky-random-v0/data/   the Minari dataset (metadata.json, main_data.hdf5)
    DIR/thick/namespace_metadata.json, DIR/thick/Corridor/namespace_metadata.json
    DIR/.thick-episodes/                        the collection's working copy (hidden: Minari skips it)
        0000000-8.npz ...                       one finished episode per file, in Minari's terms
        ongoing.npz                             the unfinished episode (marked truncated)
        collection.json                         env id, image size, explorer, dataset id

Dataset id: ``thick/<env name>/<explorer>-v<env version>`` (Minari's
``namespace/dataset_name-v<version>`` rule), e.g. ``thick/Corridor-v0`` collected by
sticky-random -> ``thick/Corridor/sticky-random-v0``. A DIR keeps the id it was created with.

Resumable, as the npz format: finished episodes go to the working copy every 20 episodes
(one atomic file each), so a killed collection keeps all but the last few; at the end (or
Ctrl-C) the Minari dataset is rebuilt from the working copy in a hidden folder and swapped
in, so DIR never holds half a Minari dataset. Running the same command again appends: the
old unfinished episode becomes a truncated one, new episodes follow, the dataset is rebuilt
(after a kill, this also brings the Minari dataset up to date with the working copy).
Deleting ``.thick-episodes`` halves the size but ends appending (a DIR without it is refused).

Step conventions. Minari, an episode of T steps: ``observations`` o_0..o_T (T+1),
``actions`` a_0..a_{T-1}, ``rewards[t]``, ``terminations[t]``, ``truncations[t]`` after
a_t, ``infos[k]`` (T+1, the reset's info first). The replay (``replay.py``): step t holds
image o_t, the action a_{t-1} (one-hot for Discrete, [-1, 1] for Box; zeros at t = 0),
r_t, is_first, is_terminal. So image = observations, action[1:] = encode(actions),
reward[1:] = rewards, is_terminal[1:] = terminations.

Images are stored losslessly (``jpeg_encoding=False`` where Minari has it): the world model
trains on the exact pixels. ``infos`` hold ``success`` and, where the env reports it
(MiniHack), ``item_picked_up``, as bools at every step.
"""
from __future__ import annotations

from thick_envs.common import require

import contextlib
import json
import os
import re
import shutil
import warnings
from pathlib import Path
from typing import Any, Iterator

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from thick_agents.atomic import is_temporary, remove_stale_temporaries, save_npz, write_json
from thick_agents.errors import as_disk_full
from thick_agents.data.collect import action_dim, encode_action

WORKING_COPY = ".thick-episodes"
INFO_KEYS = ("success", "item_picked_up")
_STAGED = re.compile(r"(?P<index>\d+)-(?P<length>\d+)\.npz")
_ARRAYS = ("observations", "actions", "rewards", "terminations", "truncations")


def require_minari():
    """``import minari`` (with its HDF5 backend), or an ImportError naming the extra."""
    require("h5py", "minari", "Minari datasets")            # Minari's default storage
    return require("minari", "minari", "Minari datasets")


def dataset_id_for(env_id: str, explorer: str) -> str:
    """``thick/Corridor-v0`` + ``sticky-random`` -> ``thick/Corridor/sticky-random-v0``."""
    match = re.fullmatch(r"(?P<name>.+?)(?:-v(?P<version>\d+))?", env_id)
    name, version = match["name"], int(match["version"] or 0)
    namespace = name if "/" in name else f"thick/{name}"
    namespace = re.sub(r"[^-_\w/]", "_", namespace)
    name = re.sub(r"[^-_\w]", "_", explorer)
    return f"{namespace}/{name}-v{version}"


@contextlib.contextmanager
def datasets_root(path: str | Path) -> Iterator[Path]:
    """Point Minari's ``MINARI_DATASETS_PATH`` at ``path`` for the block, restore it after."""
    old = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(path)
    try:
        yield Path(path)
    finally:
        if old is None:
            os.environ.pop("MINARI_DATASETS_PATH", None)
        else:
            os.environ["MINARI_DATASETS_PATH"] = old


# ---- finding and reading -----------------------------------------------------------------
def find_minari_data(path: str | Path) -> Path | None:
    """The Minari ``data`` folder that ``path`` names: the ``data`` folder itself, a dataset
    folder holding ``data/``, or a datasets root holding exactly one dataset. None if none."""
    path = Path(path)
    if not path.is_dir():
        return None
    if (path / "metadata.json").is_file() and _is_minari_metadata(path / "metadata.json"):
        return path
    if (path / "data" / "metadata.json").is_file():
        return path / "data"
    found = sorted(m.parent for m in path.rglob("data/metadata.json")
                   if not any(part.startswith(".") for part in m.relative_to(path).parts))
    if len(found) > 1:
        names = ", ".join(str(f.parent.relative_to(path)) for f in found[:4])
        raise ValueError(f"{path} holds {len(found)} Minari datasets ({names}{', ...' if len(found) > 4 else ''}): "
                         f"pass the one to use, e.g. {found[0].parent}")
    return found[0] if found else None


def _is_minari_metadata(path: Path) -> bool:
    try:
        meta = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return False
    return isinstance(meta, dict) and "data_format" in meta and "dataset_id" in meta


def minari_metadata(data_path: str | Path) -> dict:
    """``read_metadata`` for a Minari dataset, without importing Minari: env id and image
    size from the recorded env spec (``{"format": "minari", "env_id", "image_size",
    "dataset_id", "data_path"}``)."""
    meta_file = Path(data_path) / "metadata.json"
    try:
        raw = json.loads(meta_file.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"{meta_file} is not readable JSON ({exc}); is {data_path} a Minari dataset?") from exc
    out = {"format": "minari", "dataset_id": raw.get("dataset_id"), "data_path": str(data_path),
           "env_id": None, "image_size": None, "episodes": raw.get("total_episodes"), "steps": raw.get("total_steps")}
    spec = raw.get("env_spec")
    if isinstance(spec, str):
        try:
            spec = json.loads(spec)
        except json.JSONDecodeError:
            spec = None
    if isinstance(spec, dict):
        out["env_id"] = spec.get("id")
        out["image_size"] = (spec.get("kwargs") or {}).get("image_size")
    return out


def read_minari_episodes(data_path: str | Path) -> list[dict[str, np.ndarray]]:
    """Every episode of a Minari dataset, in the replay's step convention (module docstring)."""
    minari = require_minari()
    try:
        dataset = minari.MinariDataset(str(data_path))
    except (ValueError, KeyError, AssertionError, OSError) as exc:
        raise ValueError(f"{data_path} is not a readable Minari dataset: {exc}") from exc
    obs_space, act_space = dataset.observation_space, dataset.action_space
    if not (isinstance(obs_space, spaces.Box) and obs_space.dtype == np.uint8 and len(obs_space.shape) == 3
            and obs_space.shape[-1] == 3):
        raise ValueError(f"{data_path} holds observations of {obs_space}; THICK agents learn from uint8 "
                         f"(S, S, 3) images (datasets collected with format='minari')")
    action_dim(act_space)  # Discrete or 1-D Box, else a ValueError naming the space
    return [minari_to_replay(ep.observations, ep.actions, ep.rewards, ep.terminations, act_space)
            for ep in dataset.iterate_episodes()]


def minari_to_replay(observations, actions, rewards, terminations, action_space: spaces.Space) -> dict[str, np.ndarray]:
    """One Minari episode (T steps) -> one replay episode (T + 1 frames)."""
    obs = np.asarray(observations, np.uint8)
    T = len(rewards)
    if len(obs) != T + 1:
        raise ValueError(f"a Minari episode has {len(obs)} observations for {T} steps (expected {T + 1})")
    action = np.zeros((T + 1, action_dim(action_space)), np.float32)
    for t in range(T):
        action[t + 1] = encode_action(action_space, actions[t])
    reward = np.zeros(T + 1, np.float32)
    reward[1:] = np.asarray(rewards, np.float32)
    is_terminal = np.zeros(T + 1, bool)
    is_terminal[1:] = np.asarray(terminations, bool)
    is_first = np.zeros(T + 1, bool)
    is_first[0] = True
    return {"image": obs, "action": action, "reward": reward, "is_first": is_first, "is_terminal": is_terminal}


# ---- writing -----------------------------------------------------------------------------
class EpisodeRecorder(gym.Wrapper):
    """Records what the env gives, in Minari's terms, whatever policy steps it (any explorer).

    ``finished`` collects the episodes that ended (terminated or truncated); ``current`` is the
    one under way. ``info_keys`` are the ``INFO_KEYS`` the env reports (seen at the first reset).
    """

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.finished: list[dict[str, np.ndarray]] = []
        self.current: dict | None = None
        self.info_keys: tuple[str, ...] | None = None

    def _infos(self, info: dict) -> dict[str, bool]:
        if self.info_keys is None:
            self.info_keys = tuple(k for k in INFO_KEYS if k in info)
        return {k: bool(info.get(k, False)) for k in self.info_keys}

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._close_current()
        self.current = {"observations": [obs], "actions": [], "rewards": [], "terminations": [], "truncations": [],
                        "infos": [self._infos(info)]}
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        cur = self.current
        cur["observations"].append(obs)
        cur["actions"].append(action)
        cur["rewards"].append(float(reward))
        cur["terminations"].append(bool(terminated))
        cur["truncations"].append(bool(truncated))
        cur["infos"].append(self._infos(info))
        if terminated or truncated:
            self._close_current()
        return obs, reward, terminated, truncated, info

    def _close_current(self) -> None:
        """An episode with at least one step is finished; one ended by neither flag (a reset
        mid-episode, or the collection's end) counts as truncated, as in Minari's DataCollector."""
        if self.current is not None and self.current["rewards"]:
            ep = self.snapshot_current()
            self.finished.append(ep)
        self.current = None

    def snapshot_current(self) -> dict[str, np.ndarray] | None:
        """The episode under way as arrays, its last step marked truncated; None if it has no step."""
        cur = self.current
        if cur is None or not cur["rewards"]:
            return None
        ep = {"observations": np.stack(cur["observations"]).astype(np.uint8),
              "actions": np.stack([np.asarray(a) for a in cur["actions"]]),
              "rewards": np.asarray(cur["rewards"], np.float64),
              "terminations": np.asarray(cur["terminations"], bool),
              "truncations": np.asarray(cur["truncations"], bool)}
        if not ep["terminations"][-1]:
            ep["truncations"][-1] = True
        for k in self.info_keys or ():
            ep[f"info_{k}"] = np.asarray([i[k] for i in cur["infos"]], bool)
        return ep


def _load_staged(path: Path) -> dict[str, np.ndarray]:
    try:
        with np.load(path, allow_pickle=False) as data:
            ep = {k: data[k] for k in data.files}
    except (OSError, ValueError, EOFError) as exc:
        raise ValueError(f"{path} is not a readable episode of a Minari collection: {exc}") from exc
    missing = [k for k in _ARRAYS if k not in ep]
    if missing:
        raise ValueError(f"{path} lacks {missing}: not an episode of a collection with format='minari'")
    return ep


class MinariCollection:
    """The working copy of a ``format="minari"`` collection in ``out`` and the Minari dataset
    built from it (module docstring). Constructing one checks that ``out`` may be appended to."""

    def __init__(self, out: str | Path, env_id: str, image_size: int, explorer: str, action_space: spaces.Space):
        require_minari()
        self.out = Path(out)
        self.work = self.out / WORKING_COPY
        self.env_id, self.image_size, self.explorer = env_id, int(image_size), explorer
        self.action_space = action_space
        self.info = self._check_appendable()
        self.dataset_id = self.info.get("dataset_id") or dataset_id_for(env_id, explorer)
        remove_stale_temporaries(self.work)
        self.staged = sorted((p for p in self.work.glob("*.npz") if _STAGED.fullmatch(p.name)),
                             key=lambda p: int(_STAGED.fullmatch(p.name)["index"]))
        self.next_index = int(_STAGED.fullmatch(self.staged[-1].name)["index"]) + 1 if self.staged else 0
        self.recorder: EpisodeRecorder | None = None

    def _check_appendable(self) -> dict:
        """One DIR holds one task at one image size, in one format; the same messages as npz."""
        out = self.out
        if (out / "dataset.json").is_file() or any(p for p in out.glob("*.npz") if not is_temporary(p)):
            raise ValueError(f"{out} holds an npz dataset; collect with format='npz' to append to it, or "
                             f"with format='minari' into another folder (out=...)")
        info: dict = {}
        if (self.work / "collection.json").is_file():
            try:
                info = json.loads((self.work / "collection.json").read_text())
            except (OSError, json.JSONDecodeError) as exc:
                raise ValueError(f"{self.work / 'collection.json'} is not readable JSON ({exc})") from exc
        elif find_minari_data(out) is not None:
            raise ValueError(f"{out} holds a Minari dataset without its working copy ({WORKING_COPY}/), so it cannot "
                             f"be appended to: collect into another folder (out=...)")
        if info.get("env_id") not in (None, self.env_id):
            raise ValueError(f"{out} holds episodes of {info['env_id']}, not {self.env_id}: collect into another "
                             f"folder (out=...)")
        if info.get("image_size") not in (None, self.image_size):
            raise ValueError(f"{out} holds {info['image_size']} px episodes; collect with "
                             f"image_size={info['image_size']} to append, or into another folder (out=...)")
        first = next((p for p in sorted(self.work.glob("*.npz")) if not is_temporary(p)), None) \
            if self.work.is_dir() else None
        if first is not None:
            ep = _load_staged(first)
            size = ep["observations"].shape[1]
            if ep["observations"].shape[1:] != (self.image_size, self.image_size, 3):
                raise ValueError(f"{out} holds {size} px episodes; collect with image_size={size} to append, "
                                 f"or into another folder (out=...)")
            if not all(self._fits(a) for a in ep["actions"]):
                raise ValueError(f"{out} holds episodes whose actions do not fit {self.env_id}'s action space "
                                 f"{self.action_space}: were they collected on another task?")
        return info

    def _fits(self, action) -> bool:
        space = self.action_space
        try:
            a = np.asarray(action)
            return a.shape == space.shape and bool(space.contains(a.astype(space.dtype)))
        except (ValueError, TypeError):
            return False

    def wrap(self, env: gym.Env) -> EpisodeRecorder:
        """The env, recorded. An unfinished episode of an earlier run was staged already marked
        truncated: it becomes the next finished file (one atomic rename, so never twice)."""
        self.work.mkdir(parents=True, exist_ok=True)
        ongoing = self.work / "ongoing.npz"
        if ongoing.is_file():
            path = self.work / f"{self.next_index:07d}-{len(_load_staged(ongoing)['rewards'])}.npz"
            os.replace(ongoing, path)
            self.staged.append(path)
            self.next_index += 1
        self._write_info()
        self.recorder = EpisodeRecorder(env)
        return self.recorder

    def replay_episodes(self) -> Iterator[dict[str, np.ndarray]]:
        """The staged episodes in the replay's convention (an explorer that learns from the
        replay continues with them); the unfinished one continues in the recorder."""
        for path in self.staged:
            ep = _load_staged(path)
            yield minari_to_replay(ep["observations"], ep["actions"], ep["rewards"], ep["terminations"],
                                   self.action_space)

    def flush(self, every: int = 1) -> None:
        """Write the episodes finished since the last flush, each once, atomically, once there
        are ``every`` of them (``collect_dataset`` passes 20, as for npz: few fsyncs, little lost)."""
        rec = self.recorder
        if len(rec.finished) < every:
            return
        for ep in rec.finished:
            path = self.work / f"{self.next_index:07d}-{len(ep['rewards'])}.npz"
            save_npz(path, **ep)
            self.staged.append(path)
            self.next_index += 1
        rec.finished.clear()

    def _write_info(self) -> None:
        """What a later run checks before appending (``collect_dataset`` adds its summary at the end)."""
        info = {**self.info, "env_id": self.env_id, "image_size": self.image_size, "dataset_id": self.dataset_id,
                "format": "minari"}
        info.setdefault("explorer", self.explorer)
        write_json(self.work / "collection.json", info)

    def finish(self, env: gym.Env) -> dict:
        """Stage the unfinished episode, then (re)build the Minari dataset from the working
        copy and swap it in. ``env``: the (unwrapped-by-us) env whose spec is recorded."""
        self.flush()
        ongoing = self.recorder.snapshot_current() if self.recorder is not None else None
        if ongoing is not None:
            save_npz(self.work / "ongoing.npz", **ongoing)
        paths = list(self.staged) + ([self.work / "ongoing.npz"] if ongoing is not None else [])
        stats = self._build(env, paths)
        return {"dataset_id": self.dataset_id, "minari_path": str(self.out / self.dataset_id), **stats}

    def _build(self, env: gym.Env, paths: list[Path], chunk: int = 32) -> dict:
        minari = require_minari()
        from minari.data_collector import EpisodeBuffer

        build_root = self.out / f".thick-build-{os.getpid()}"
        shutil.rmtree(build_root, ignore_errors=True)
        kwargs: dict[str, Any] = {}
        import inspect

        if "jpeg_encoding" in inspect.signature(minari.create_dataset_from_buffers).parameters:
            kwargs["jpeg_encoding"] = False      # lossless pixels
        keys = self.recorder.info_keys if self.recorder is not None and self.recorder.info_keys else ()
        description = (f"{self.explorer} exploration of {self.env_id} at {self.image_size}x{self.image_size} px "
                       f"(uint8 RGB observations), written by `thick collect --format minari` (THICK toolkit). "
                       f"infos: {', '.join(keys) or 'none'}.")
        steps = 0
        try:
            with datasets_root(build_root), warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)   # Minari's advice to name an author, permalink...
                dataset = minari.create_dataset_from_buffers(
                    self.dataset_id, [], env=env, algorithm_name=self.explorer, description=description,
                    observation_space=env.observation_space, action_space=env.action_space, data_format="hdf5",
                    **kwargs)
                for start in range(0, len(paths), chunk):
                    buffers = []
                    for path in paths[start:start + chunk]:
                        ep = _load_staged(path)
                        infos = {k[5:]: ep[k] for k in ep if k.startswith("info_")}
                        buffers.append(EpisodeBuffer(observations=ep["observations"], actions=ep["actions"],
                                                     rewards=ep["rewards"], terminations=ep["terminations"],
                                                     truncations=ep["truncations"], infos=infos))
                        steps += len(ep["rewards"])
                    dataset.update_dataset_from_buffer(buffers)
            self._swap_in(build_root)
        except Exception as exc:     # h5py names no file: name the dataset that could not be built
            full = as_disk_full(exc, self.out / self.dataset_id)
            if full is None:
                raise
            raise full from None
        finally:
            shutil.rmtree(build_root, ignore_errors=True)
        return {"minari_episodes": len(paths), "minari_steps": steps}

    def _swap_in(self, build_root: Path) -> None:
        """Move the built dataset (and its namespace files) into ``out``: the old dataset is
        renamed away first, so ``out`` holds the old or the new one, never a mix."""
        for meta in build_root.rglob("namespace_metadata.json"):
            target = self.out / meta.relative_to(build_root)
            if not target.exists():
                target.parent.mkdir(parents=True, exist_ok=True)
                os.replace(meta, target)
        target = self.out / self.dataset_id
        old = self.out / f".thick-old-{os.getpid()}"
        shutil.rmtree(old, ignore_errors=True)
        if target.exists():
            os.replace(target, old)
        target.parent.mkdir(parents=True, exist_ok=True)
        os.replace(build_root / self.dataset_id, target)
        shutil.rmtree(old, ignore_errors=True)
