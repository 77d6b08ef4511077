"""Sequence replay: whole episodes in, fixed-length training windows out.

Step convention (DreamerV2's): step ``t`` of an episode holds the observation ``image_t``,
the action ``a_{t-1}`` that led to it (zeros on the first step), the reward ``r_t`` that
came with it, ``is_first`` (True on step 0) and ``is_terminal`` (the episode ended by
termination at this step, not by truncation).

Windows of ``seq_len`` steps start at a random step of a random episode and, where they
run past its end, continue at the start of another random episode — ``is_first`` marks
the boundary, and the world model resets its state there (Dreamer's way of sampling
across episode boundaries). The random episode is uniform over episodes (``sample_by="episode"``,
DreamerV2's replay) or over steps (``"step"``: an episode's chance is its length, so a replay
that a dataset of short solved episodes started gives the agent's own long episodes their
share of steps; beyond DreamerV2). With ``prioritize_ends`` the start is drawn as in DreamerV2,
``min(randint(len + seq_len), len - seq_len)``, which over-samples episode ends (Table 1:
on for MiniHack, whose rewards come at the end).

Short episodes (fewer steps than ``seq_len``) are kept and sampled like the others: a window
that starts in one runs on into the next episode. The authors' release drops them instead
(DreamerV2's replay with ``minlen = maxlen = 50`` skips every shorter episode); this replay does
not, because at the budgets of this toolkit the short episodes are the successful ones (a
solved KeyRoom or corridor takes 10-30 steps), and dropping them would drop every reward.

Episodes are stored whole, oldest dropped first beyond ``capacity`` steps; ``save`` writes
each episode once as ``<index>-<length>.npz`` (plus the unfinished ones), so a run that
is interrupted and resumed from the folder loses nothing. A replay ``attach``-ed to a
folder writes each episode the moment it finishes, and ``snapshot`` adds the unfinished
ones under a tag (``ongoing-<worker>-<tag>.npz``): a training checkpoint records the
snapshot, and ``load(..., snapshot=...)`` later reads the replay exactly as it was then.
Every file is written atomically (``atomic.py``): a kill leaves no half episode.
"""
from __future__ import annotations

import re
import zipfile
from pathlib import Path
from typing import Iterable, Mapping

import numpy as np

from thick_agents.atomic import is_temporary, remove_stale_temporaries, save_npz

_EPISODE_NAME = re.compile(r"(?P<index>\d+)-(?P<length>\d+)\.npz")
KEYS = ("image", "action", "reward", "is_first", "is_terminal")
DTYPES = {"image": np.uint8, "action": np.float32, "reward": np.float32, "is_first": bool, "is_terminal": bool}
SAMPLE_BY = ("episode", "step")     # how a window's episode is drawn (module docstring)


def _as_episode(episode: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    missing = [k for k in KEYS if k not in episode]
    if missing:
        raise ValueError(f"episode is missing key(s) {missing}; an episode needs {list(KEYS)}")
    ep = {k: np.asarray(episode[k], dtype=DTYPES[k]) for k in KEYS}
    length = len(ep["image"])
    if length == 0:
        raise ValueError("episode has no steps")
    bad = {k: len(v) for k, v in ep.items() if len(v) != length}
    if bad:
        raise ValueError(f"episode arrays differ in length: image has {length} steps, but {bad}")
    if ep["image"].ndim != 4 or ep["image"].shape[-1] != 3:
        raise ValueError(f"episode images must be (T, H, W, 3) uint8, got shape {ep['image'].shape}")
    if ep["action"].ndim != 2:
        raise ValueError(f"episode actions must be (T, action_dim), got shape {ep['action'].shape}")
    ep["is_first"] = ep["is_first"].copy()
    ep["is_first"][0] = True
    return ep


def load_episode(path: str | Path) -> dict[str, np.ndarray]:
    """Read one ``.npz`` episode, with a clear error for a truncated or foreign file."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            episode = {k: data[k] for k in data.files}
    except FileNotFoundError:
        raise
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise ValueError(f"{path} is not a readable episode file (truncated or not an .npz): {exc}") from exc
    try:
        return _as_episode(episode)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from exc


class SequenceReplay:
    """Episode store with Dreamer-style window sampling. See the module docstring."""

    def __init__(self, capacity: int = 1_000_000, seq_len: int = 50, batch_size: int = 16,
                 prioritize_ends: bool = False, seed: int | None = None, sample_by: str = "episode",
                 window_is_first: bool = False):
        if seq_len < 1 or batch_size < 1 or capacity < 1:
            raise ValueError("capacity, seq_len and batch_size must be positive")
        if sample_by not in SAMPLE_BY:
            raise ValueError(f"sample_by must be one of {', '.join(SAMPLE_BY)}, got {sample_by!r}")
        self.sample_by = sample_by
        self.capacity = int(capacity)
        self.seq_len = int(seq_len)
        self.batch_size = int(batch_size)
        self.prioritize_ends = bool(prioritize_ends)
        self.window_is_first = bool(window_is_first)
        self.rng = np.random.default_rng(seed)
        self.episodes: list[dict[str, np.ndarray]] = []
        self._first_index = 0  # running index of self.episodes[0] (for file names)
        self._saved_upto = 0  # running index below which episodes are on disk
        self._ongoing: dict[int, dict[str, list]] = {}
        self.directory: Path | None = None  # set by attach: episodes are written as they finish
        self._numbered_by: Path | None = None  # the folder whose file numbering this replay continues

    # ---- filling ---------------------------------------------------------------------
    def add_episode(self, episode: Mapping[str, np.ndarray]) -> None:
        ep = _as_episode(episode)
        self._check_matches(ep)
        self.episodes.append(ep)
        if self.directory is not None:
            self.flush()
        self._enforce_capacity()

    def _check_matches(self, ep: dict[str, np.ndarray], source: str = "the episode") -> None:
        """One replay holds one kind of data: the same image size and action size throughout."""
        ref = self.episodes[0] if self.episodes else None
        if ref is None:
            return
        for key, what in (("image", "image shape (H, W, 3)"), ("action", "action size")):
            if ep[key].shape[1:] != ref[key].shape[1:]:
                raise ValueError(f"{source} has {what} {ep[key].shape[1:]}, but the replay holds "
                                 f"{ref[key].shape[1:]}: episodes of another image size, task or action "
                                 f"space cannot be mixed into one replay or dataset")

    def add_step(self, step: Mapping[str, np.ndarray], worker: int = 0, last: bool = False) -> None:
        """Stream one step of worker ``worker``; a step with ``is_first`` starts a new
        episode, ``last=True`` (termination or truncation) completes it."""
        if step["is_first"] and self._ongoing.get(worker):
            self._finish(worker)
        buf = self._ongoing.setdefault(worker, {k: [] for k in KEYS})
        for k in KEYS:
            buf[k].append(np.asarray(step[k], dtype=DTYPES[k]))
        if last or step["is_terminal"]:
            self._finish(worker)

    def _finish(self, worker: int) -> None:
        buf = self._ongoing.pop(worker, None)
        if buf and buf["image"]:
            self.add_episode({k: np.stack(v) for k, v in buf.items()})

    def _ongoing_episodes(self) -> list[dict[str, np.ndarray]]:
        return [{k: np.stack(v) for k, v in buf.items()} for buf in self._ongoing.values() if buf["image"]]

    def all_episodes(self) -> list[dict[str, np.ndarray]]:
        """The finished episodes, then the unfinished ones as they stand."""
        return self.episodes + self._ongoing_episodes()

    def finish_ongoing(self) -> int:
        """Close every unfinished episode as it stands (truncated), e.g. when a resumed run
        resets its envs; an episode of a single frame has no transition and is dropped.
        Returns the number of transitions kept."""
        kept = 0
        for worker in list(self._ongoing):
            buf = self._ongoing[worker]
            if len(buf["image"]) < 2:
                self._ongoing.pop(worker)
                continue
            kept += len(buf["image"]) - 1
            self._finish(worker)
        return kept

    def _enforce_capacity(self) -> None:
        while len(self.episodes) > 1 and self.num_steps > self.capacity:
            self.episodes.pop(0)
            self._first_index += 1

    @property
    def num_steps(self) -> int:
        return sum(len(e["image"]) for e in self.episodes)

    @property
    def unsaved_episodes(self) -> int:
        """Finished episodes held but not yet written by ``flush``/``save``."""
        return self._first_index + len(self.episodes) - self._saved_upto

    @property
    def num_episodes(self) -> int:
        return len(self.episodes)

    def __len__(self) -> int:
        return self.num_steps + sum(len(b["image"]) for b in self._ongoing.values())

    # ---- sampling --------------------------------------------------------------------
    def _start(self, length: int) -> int:
        """A window's first step in an episode of ``length`` steps. Prioritised ends (DreamerV2's
        replay): ``min(randint(length - T + 1 + T), length - T)`` for windows of T steps, so the window
        that ends with the episode takes the T + 1 top draws as well as its own."""
        if self.prioritize_ends:
            return int(min(self.rng.integers(length + 1), max(length - self.seq_len, 0)))
        return int(self.rng.integers(length))

    def _pick(self, pool: list[dict[str, np.ndarray]], ends: np.ndarray | None) -> dict[str, np.ndarray]:
        """A random episode of ``pool``: uniform (``sample_by`` episode), or with probability
        proportional to its length (step; ``ends``: the cumulative lengths)."""
        if ends is None:
            return pool[self.rng.integers(len(pool))]
        return pool[int(np.searchsorted(ends, self.rng.integers(ends[-1]), side="right"))]

    def _ends(self, pool: list[dict[str, np.ndarray]]) -> np.ndarray | None:
        return np.cumsum([len(ep["image"]) for ep in pool]) if self.sample_by == "step" else None

    def sample_window(self, pool: list[dict[str, np.ndarray]] | None = None,
                      _ends: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """One ``seq_len`` window, ``{key: (T, ...)}``, crossing episodes where needed."""
        pool = pool if pool is not None else self.episodes + self._ongoing_episodes()
        if not pool:
            raise ValueError("the replay is empty: add episodes (or steps) before sampling")
        ends = _ends if _ends is not None else self._ends(pool)
        pieces = {k: [] for k in KEYS}
        need = self.seq_len
        ep = self._pick(pool, ends)
        start = self._start(len(ep["image"]))
        while need > 0:
            stop = min(len(ep["image"]), start + need)
            for k in KEYS:
                pieces[k].append(ep[k][start:stop])
            need -= stop - start
            ep, start = self._pick(pool, ends), 0
        window = {k: np.concatenate(v) for k, v in pieces.items()}
        if self.window_is_first:      # the release's replay: every sequence starts as an episode does
            window["is_first"][0] = True
        return window

    def sample(self, batch_size: int | None = None) -> dict[str, np.ndarray]:
        """A batch ``{key: (B, T, ...)}``: image uint8 (B,T,H,W,3), action (B,T,A),
        reward (B,T), is_first (B,T), is_terminal (B,T)."""
        pool = self.episodes + self._ongoing_episodes()
        ends = self._ends(pool) if pool else None
        windows = [self.sample_window(pool, ends) for _ in range(batch_size or self.batch_size)]
        return {k: np.stack([w[k] for w in windows]) for k in KEYS}

    # ---- disk ------------------------------------------------------------------------
    def attach(self, directory: str | Path) -> "SequenceReplay":
        """Write every finished episode to ``directory`` the moment it finishes (and those
        already held but not yet on disk, now)."""
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        if self._numbered_by != self.directory.resolve():  # e.g. loaded from a dataset: copy it all
            self._saved_upto = self._first_index
            self._numbered_by = self.directory.resolve()
        self.flush()
        return self

    def flush(self, directory: str | Path | None = None) -> None:
        """Write the finished episodes not yet on disk, each once, as ``<index>-<length>.npz``."""
        directory = Path(directory) if directory is not None else self.directory
        if directory is None:
            raise ValueError("flush needs a folder: pass one or attach the replay first")
        directory.mkdir(parents=True, exist_ok=True)
        for offset, ep in enumerate(self.episodes):
            index = self._first_index + offset
            if index >= self._saved_upto:
                save_npz(directory / f"{index:07d}-{len(ep['image'])}.npz", **ep)
        self._saved_upto = self._first_index + len(self.episodes)

    def save(self, directory: str | Path) -> Path:
        """Write episodes not yet on disk (and the unfinished ones) to ``directory``."""
        directory = Path(directory)
        self.flush(directory)
        names = [f"ongoing-{worker}.npz" for worker in self._ongoing if self._ongoing[worker]["image"]]
        for name, ep in zip(names, self._ongoing_episodes()):
            save_npz(directory / name, **ep)
        for old in directory.glob("ongoing-*.npz"):
            if old.name not in names:
                old.unlink()
        return directory

    def snapshot(self, tag: int | str) -> dict:
        """Make the attached folder hold this replay as it is now, under ``tag`` (the env
        step of a checkpoint): finished episodes are on disk already; the unfinished ones
        are written as ``ongoing-<worker>-<tag>.npz``. Returns what ``load(snapshot=...)``
        needs to read exactly this state back. Older snapshots' files stay until
        ``discard_other_snapshots`` (call it once the checkpoint that records this one is
        safely written)."""
        if self.directory is None:
            raise ValueError("snapshot needs an attached folder (replay.attach(directory))")
        self.flush()
        names = []
        for worker, buf in self._ongoing.items():
            if buf["image"]:
                name = f"ongoing-{worker}-{tag}.npz"
                save_npz(self.directory / name, **{k: np.stack(v) for k, v in buf.items()})
                names.append(name)
        return {"episodes": self._saved_upto, "ongoing": names, "steps": len(self)}

    @staticmethod
    def discard_other_snapshots(directory: str | Path, snapshot: dict) -> dict:
        """Bring ``directory`` back to ``snapshot``: delete the episodes written after it, the
        unfinished episodes of other snapshots and the leftovers of interrupted writes.
        Returns what was removed: ``{"episodes": n, "steps": transitions}``."""
        directory = Path(directory)
        removed = {"episodes": 0, "steps": 0}
        if not directory.is_dir():
            return removed
        remove_stale_temporaries(directory)
        for path in directory.glob("*.npz"):
            match = _EPISODE_NAME.fullmatch(path.name)
            if match and int(match["index"]) >= snapshot["episodes"]:
                removed["episodes"] += 1
                removed["steps"] += int(match["length"]) - 1
                path.unlink()
            elif path.name.startswith("ongoing-") and path.name not in snapshot["ongoing"]:
                path.unlink()
        return removed

    def load(self, directory: str | Path, snapshot: dict | None = None) -> "SequenceReplay":
        """Add every episode of a folder saved by ``save`` (or any folder of ``.npz``
        episodes with the keys in ``KEYS``); unfinished ones continue streaming. With
        ``snapshot`` (from ``snapshot``), only what the folder held at that snapshot."""
        directory = Path(directory)
        if not directory.is_dir():
            raise FileNotFoundError(f"no replay/dataset folder at {directory}")
        files = sorted(p for p in directory.glob("*.npz")
                       if not p.name.startswith(("ongoing-", ".")) and not is_temporary(p))
        if snapshot is not None:
            files = [p for p in files if (m := _EPISODE_NAME.fullmatch(p.name)) and int(m["index"]) < snapshot["episodes"]]
        was_empty = not self.episodes
        for path in files:
            ep = load_episode(path)
            self._check_matches(ep, str(path))
            self.episodes.append(ep)
        self._enforce_capacity()
        saved = [int(m["index"]) for p in files if (m := _EPISODE_NAME.fullmatch(p.name))]
        if was_empty and saved and len(saved) == len(files):  # our own folder: resume its numbering
            self._first_index = max(saved) + 1 - len(self.episodes)
            self._saved_upto = max(saved) + 1
            self._numbered_by = directory.resolve()
        ongoing = (sorted(directory.glob("ongoing-*.npz")) if snapshot is None
                   else [directory / name for name in snapshot["ongoing"]])
        for path in ongoing:
            worker = int(path.stem.split("-")[1])
            ep = load_episode(path)
            self._check_matches(ep, str(path))
            self._ongoing[worker] = {k: list(ep[k]) for k in KEYS}
        return self

    @classmethod
    def from_directory(cls, directory: str | Path, snapshot: dict | None = None, **kwargs) -> "SequenceReplay":
        return cls(**kwargs).load(directory, snapshot=snapshot)

    def add_episodes(self, episodes: Iterable[Mapping[str, np.ndarray]]) -> None:
        for ep in episodes:
            self.add_episode(ep)
