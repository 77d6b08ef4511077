"""Run folders for ``thick train``: consistent checkpoints, resume after any kill, no mixing.

A run folder (``logdir``) holds::

    run.json             what the run is (algo, env, preset, overrides, seed, steps asked for)
                         and its newest consistent checkpoint; rewritten atomically
    model.zip            the agent at the end of the run (or at Ctrl-C)
    checkpoints/         <algo>_<steps>_steps.zip, every --checkpoint-every env steps
    replay/              every finished episode, written when it ends, plus the unfinished
                         ones of the newest checkpoint (ongoing-<worker>-<steps>.npz)
    evaluations.npz      SB3 EvalCallback history (kept across resumes)
    .lock                the pid of the process that runs in the folder (``RunDir.locked``)

A checkpoint is a pair: the agent at env step N and the replay as it was at step N. It is
written in an order that a kill at any instant cannot break: (1) the replay's unfinished
episodes under the tag N, (2) the agent zip, (3) ``run.json`` naming both, (4) the older
snapshot's files removed. Until (3) lands, ``run.json`` still names the previous pair,
whose files are all still there. ``resume`` reads ``run.json``, drops whatever was recorded
after its checkpoint (episodes finished later, interrupted writes) and continues from N.

One process at a time: ``RunDir.locked`` takes an exclusive ``flock`` on ``.lock`` before
anything is read or written, and holds it for the run's life; the kernel drops it when the
process ends, however it ends, so a ``kill -9`` leaves no lock behind, only its pid in the
file (the next run takes over, and says so). A second run into the folder is refused with one
line naming the holder's pid. A disk that fills mid-run stops it with one line
(``RunDir.disk_full``): the newest checkpoint in ``run.json`` is whole, and ``resume`` goes on
from it.
"""
from __future__ import annotations

import contextlib
import json
import os
import shutil
import time
import warnings
from pathlib import Path

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback, EvalCallback

from thick_agents.atomic import commit, remove_stale_temporaries, write_json
from thick_agents.data.replay import SequenceReplay
from thick_agents.errors import DiskFullError, RunWarning, as_disk_full

try:
    import fcntl
except ImportError:  # Windows: no flock; a run folder is not locked there
    fcntl = None

RUN_FORMAT = "thick-run"
RUN_VERSION = 1
# What a resumed run must agree on (refused otherwise) and what it only warns about.
_MUST_MATCH = ("algo", "env_id")
_WARN_IF_DIFFERENT = ("preset", "overrides", "seed")


LOCK_NAME = ".lock"
_HELD_LOCKS: set[int] = set()  # the lock fds this process holds (closed in forked children)


def _close_inherited_locks() -> None:
    """In a forked child (SubprocVecEnv's workers, a fork-started Ray or multiprocessing
    worker): drop its copies of the parent's lock fds. The lock stays the parent's (flock
    belongs to the open file, which the parent still has open), but a child that outlives a
    killed parent no longer keeps the folder locked."""
    for fd in list(_HELD_LOCKS):
        with contextlib.suppress(OSError):
            os.close(fd)
    _HELD_LOCKS.clear()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_close_inherited_locks)


class RunInUse(ValueError):
    """Another process runs in this run folder (it holds its ``.lock``)."""


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, another user's
        return True
    return True


def warn(message: str) -> None:
    """A ``RunWarning`` (Python's warnings: filter or record it as any other; ``thick`` prints it
    as one line)."""
    warnings.warn(message, RunWarning, stacklevel=3)


class RunDir:
    """The files of one training run (see the module docstring)."""

    def __init__(self, logdir: str | Path):
        self.logdir = Path(logdir)
        self.manifest_path = self.logdir / "run.json"
        self.model_path = self.logdir / "model.zip"
        self.replay_dir = self.logdir / "replay"
        self.checkpoint_dir = self.logdir / "checkpoints"
        self.evaluations = self.logdir / "evaluations.npz"

    # ---- what is there ------------------------------------------------------------------
    def artifacts(self) -> list[Path]:
        """The files and folders a training run writes (what ``overwrite`` removes)."""
        found = [p for p in (self.manifest_path, self.model_path, self.replay_dir, self.checkpoint_dir,
                             self.evaluations, self.logdir / "learning_curve.png") if p.exists()]
        if self.logdir.is_dir():  # TensorBoard folders of SB3's logger: <tb_log_name>_<n>
            found += [p for p in self.logdir.iterdir()
                      if p.is_dir() and p.name.rsplit("_", 1)[-1].isdigit() and any(p.glob("events.out.tfevents*"))]
        return found

    def read_manifest(self) -> dict | None:
        if not self.manifest_path.is_file():
            return None
        try:
            manifest = json.loads(self.manifest_path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise ValueError(f"{self.manifest_path} is not a readable run file ({exc}); start afresh with "
                             f"overwrite=True") from exc
        if not isinstance(manifest, dict) or manifest.get("format") != RUN_FORMAT:
            raise ValueError(f"{self.manifest_path} was not written by a training run; use another logdir=...")
        return manifest

    # ---- one process at a time ----------------------------------------------------------
    @contextlib.contextmanager
    def locked(self):
        """Hold the folder's lock for the block (see the module docstring): ``RunInUse``, one
        line naming the holder's pid, if another process holds it; a lock left by a process
        that is gone is taken over with a ``RunWarning`` saying so. A folder this call had to
        create and that holds nothing else afterwards is removed again."""
        if fcntl is None:
            yield
            return
        created = not self.logdir.exists()
        self.logdir.mkdir(parents=True, exist_ok=True)
        path = self.logdir / LOCK_NAME
        fd = os.open(path, os.O_RDWR | os.O_CREAT | getattr(os, "O_CLOEXEC", 0), 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder, deadline = "", time.monotonic() + 1.0
            while not holder and time.monotonic() < deadline:   # the holder writes its pid just after locking
                holder = os.pread(fd, 32, 0).decode(errors="replace").strip()
                if not holder:
                    time.sleep(0.01)
            holder = holder or "unknown"
            os.close(fd)
            raise RunInUse(f"{self.logdir} is in use: another run (pid {holder}) is writing to it and holds "
                           f"{path}; wait for it to end, or choose another logdir=...") from None
        try:
            left = os.pread(fd, 32, 0).decode(errors="replace").strip()
            if left.isdigit() and int(left) != os.getpid():
                gone = "which is gone" if not _pid_alive(int(left)) else "which no longer holds it"
                warn(f"{self.logdir}: took over the lock left by pid {left}, {gone} (a run that was killed); "
                     f"this run (pid {os.getpid()}) holds it now")
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        except BaseException:
            os.close(fd)
            raise
        _HELD_LOCKS.add(fd)
        try:
            yield
        finally:
            _HELD_LOCKS.discard(fd)
            with contextlib.suppress(OSError):
                os.ftruncate(fd, 0)        # released: the next run finds no pid, takes over nothing
            if created and [p.name for p in self.logdir.iterdir()] == [LOCK_NAME]:
                with contextlib.suppress(OSError):
                    path.unlink()
                    self.logdir.rmdir()
            os.close(fd)                   # closing it releases the flock

    # ---- a full disk -----------------------------------------------------------------------
    @contextlib.contextmanager
    def on_full_disk(self):
        """Within it, a write that finds no space (wherever: restoring, training, saving) comes
        out as one ``DiskFullError`` that says what the run kept (``disk_full``)."""
        try:
            yield
        except Exception as exc:
            full = as_disk_full(exc)
            if full is None:
                raise
            raise self.disk_full(full) from None

    def disk_full(self, exc: DiskFullError) -> DiskFullError:
        """``exc`` with what the run kept (its newest checkpoint, which ``run.json`` names) and
        how to go on."""
        try:
            manifest = self.read_manifest()
        except ValueError:
            manifest = None
        if manifest is None:    # the run had not written run.json yet
            return exc.with_context(kept=f"nothing of this run yet in {self.logdir}",
                                    then="free some space, then run the same command again")
        checkpoint = manifest.get("checkpoint")
        if checkpoint:
            return exc.with_context(
                kept=f"the run's checkpoint at step {checkpoint['step']} ({self.logdir / checkpoint['model']} and "
                     f"its replay), whole",
                then=f"free some space, then resume=True goes on from step {checkpoint['step']}")
        return exc.with_context(kept="no checkpoint yet (the run had not reached its first)",
                                then="free some space, then resume=True starts the run again from step 0")

    # ---- starting -----------------------------------------------------------------------
    def start(self, settings: dict, overwrite: bool = False) -> dict:
        """A new run: refuse a folder that holds another run unless ``overwrite``."""
        existing = self.artifacts()
        if existing and not overwrite:
            names = ", ".join(sorted(p.name for p in existing))
            raise ValueError(f"{self.logdir} already holds a run ({names}); pass resume=True to continue it, "
                             f"overwrite=True to replace it, or choose another logdir=...")
        for path in existing:
            shutil.rmtree(path) if path.is_dir() else path.unlink()
        manifest = {"format": RUN_FORMAT, "version": RUN_VERSION, **settings, "checkpoint": None,
                    "started": time.strftime("%Y-%m-%dT%H:%M:%S")}
        write_json(self.manifest_path, manifest)
        return manifest

    def check_resume(self, manifest: dict, settings: dict) -> None:
        for key in _MUST_MATCH:
            if manifest.get(key) != settings.get(key):
                raise ValueError(f"{self.logdir} is a run of {key} {manifest.get(key)!r}, not {settings.get(key)!r}; "
                                 f"resume it with the same {key}, or start a new run in another logdir=...")
        for key in _WARN_IF_DIFFERENT:
            if key in settings and manifest.get(key) != settings.get(key):
                warn(f"{key}={settings.get(key)!r} differs from the run's {manifest.get(key)!r}: the resumed run "
                     f"keeps its own ({manifest.get(key)!r})")

    # ---- checkpoints --------------------------------------------------------------------
    def save_checkpoint(self, agent, model_path: Path) -> dict:
        """Write the pair (agent, replay) at the agent's current step; see the module docstring."""
        remove_stale_temporaries(self.replay_dir)
        snapshot = agent.replay.snapshot(agent.num_timesteps)                        # (1)
        agent.save(model_path)                                                        # (2) atomic
        manifest = self.read_manifest() or {}
        manifest["checkpoint"] = {"step": int(agent.num_timesteps), "updates": int(agent._n_updates),
                                  "model": str(Path(model_path).relative_to(self.logdir)), "replay": snapshot,
                                  "time": time.strftime("%Y-%m-%dT%H:%M:%S")}
        write_json(self.manifest_path, manifest)                                      # (3) atomic
        SequenceReplay.discard_other_snapshots(self.replay_dir, snapshot)               # (4)
        return manifest["checkpoint"]

    def remove_temporaries(self) -> int:
        """Delete what interrupted writes left behind (a resumed run starts with this)."""
        return sum(remove_stale_temporaries(folder) for folder in (self.logdir, self.checkpoint_dir, self.replay_dir))

    def restore(self, cls, manifest: dict, make_env, device: str):
        """The agent (on ``make_env()``) and replay of the newest checkpoint; ``None`` if the run
        never reached one. Returns ``(agent, checkpoint, dropped)`` where ``dropped`` counts
        what was recorded after the checkpoint and is thrown away now."""
        checkpoint = manifest.get("checkpoint")
        if not checkpoint:
            return None, None, None
        model = self.logdir / checkpoint["model"]
        dropped = SequenceReplay.discard_other_snapshots(self.replay_dir, checkpoint["replay"])
        agent = cls.load(model, env=make_env(), device=device)
        agent.load_replay_buffer(self.replay_dir, snapshot=checkpoint["replay"])
        return agent, checkpoint, dropped


class RunCheckpoint(BaseCallback):
    """SB3 callback: a consistent checkpoint every ``save_freq`` calls (VecEnv steps), named as
    SB3's ``CheckpointCallback`` names its files (``<prefix>_<steps>_steps.zip``)."""

    def __init__(self, run: RunDir, save_freq: int, name_prefix: str, verbose: int = 0):
        super().__init__(verbose)
        if save_freq < 1:
            raise ValueError(f"checkpoint frequency must be at least 1, got {save_freq}")
        self.run, self.save_freq, self.name_prefix = run, int(save_freq), name_prefix

    def _on_step(self) -> bool:
        if self.n_calls % self.save_freq == 0:
            path = self.run.checkpoint_dir / f"{self.name_prefix}_{self.num_timesteps}_steps.zip"
            self.run.save_checkpoint(self.model, path)
            if self.verbose:
                print(f"checkpoint at {self.num_timesteps} steps: {path}")
        return True


class ResumableEvalCallback(EvalCallback):
    """SB3's ``EvalCallback`` whose ``evaluations.npz`` is written atomically and, in a resumed
    run, continues the history recorded up to the checkpoint (``history_upto`` env steps)."""

    def __init__(self, eval_env, log_dir: str | Path, history_upto: int | None = None, **kwargs):
        super().__init__(eval_env, log_path=str(log_dir), **kwargs)
        self._final = Path(log_dir) / "evaluations.npz"
        self.log_path = str(Path(log_dir) / ".evaluations.npz.tmp-eval")  # np.savez adds .npz
        if history_upto is not None and self._final.is_file():
            self._load_history(history_upto, kwargs.get("n_eval_episodes", 5))

    def _load_history(self, upto: int, n_episodes: int) -> None:
        try:
            with np.load(self._final, allow_pickle=False) as data:
                keep = data["timesteps"] <= upto
                history = {k: data[k][keep] for k in data.files}
        except (OSError, ValueError, KeyError) as exc:
            warn(f"{self._final} is unreadable ({exc}); the evaluation history starts again")
            return
        if len(history["timesteps"]) and history["results"].shape[1] != n_episodes:
            raise ValueError(f"the run evaluated {history['results'].shape[1]} episodes each time; resume with "
                             f"eval_episodes={history['results'].shape[1]} to keep one history")
        self.evaluations_timesteps = [int(t) for t in history["timesteps"]]
        self.evaluations_results = [list(r) for r in history["results"]]
        self.evaluations_length = [list(r) for r in history["ep_lengths"]]
        if "successes" in history:
            self.evaluations_successes = [list(r) for r in history["successes"]]

    def _on_step(self) -> bool:
        before = len(self.evaluations_timesteps)
        try:
            keep_going = super()._on_step()
            if len(self.evaluations_timesteps) != before and os.path.exists(self.log_path + ".npz"):
                commit(self.log_path + ".npz", self._final)
        except Exception as exc:   # SB3's np.savez found no space: name our file, leave no temporary
            full = as_disk_full(exc, self._final)
            if full is None:
                raise
            with contextlib.suppress(OSError):
                os.unlink(self.log_path + ".npz")
            raise full from None
        return keep_going
