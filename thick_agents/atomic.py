"""Crash-safe file writes: a file is either its old version or its new one, never half.

Every file the toolkit writes (agent zips, checkpoints, world models, replay episodes,
datasets, JSON results) goes through ``atomic_path``: the content is written to a hidden
temporary file in the same folder, flushed and fsynced, then renamed over the target
(``os.replace`` is atomic on POSIX and Windows), and the folder is fsynced so the rename
itself survives a power cut. A process killed at any moment (``kill -9``) leaves at most a
stray ``.*.tmp*`` file, which readers ignore and ``remove_stale_temporaries`` deletes. A write
that finds no space (ENOSPC, EFBIG, EDQUOT: whatever the writer wraps it in) removes its
temporary file and raises ``errors.DiskFullError`` naming the target: the target is untouched.
"""
from __future__ import annotations

import contextlib
import json
import os
import signal
import threading
from pathlib import Path
from typing import Any, Iterator

from thick_agents.errors import DiskFullError, as_disk_full

TMP_MARK = ".tmp-"


def _fsync_dir(directory: Path) -> None:
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:  # e.g. Windows: folders cannot be opened
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path to write to; on success it replaces ``path`` atomically.

    The temporary name keeps the target's suffix (``x.zip`` -> ``.x.zip.tmp-<pid>.zip``), so
    writers that append or check a suffix (SB3's ``save``, ``np.savez``) write exactly there.
    On an exception the temporary file is removed and ``path`` is untouched; one that says
    the disk is full comes out as ``DiskFullError`` naming ``path``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}{TMP_MARK}{os.getpid()}-{threading.get_ident()}{path.suffix}")
    try:
        yield tmp
        commit(tmp, path)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        full = None if isinstance(exc, DiskFullError) else as_disk_full(exc, path)
        if full is not None:
            raise full from None    # one line; the writer's chain of wrapped errors says no more
        raise


def commit(tmp: str | Path, path: str | Path) -> None:
    """Make the finished file ``tmp`` durable and rename it over ``path`` (same folder)."""
    with open(tmp, "rb+") as f:
        os.fsync(f.fileno())
    os.replace(tmp, path)
    _fsync_dir(Path(path).parent)


def write_bytes(path: str | Path, data: bytes) -> Path:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def write_text(path: str | Path, text: str) -> Path:
    return write_bytes(path, text.encode())


def write_json(path: str | Path, obj: Any, indent: int | None = 2) -> Path:
    return write_text(path, json.dumps(obj, indent=indent))


def save_npz(path: str | Path, **arrays) -> Path:
    """``np.savez_compressed``, atomically."""
    import numpy as np

    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            np.savez_compressed(f, **arrays)
    return Path(path)


def torch_save(obj: Any, path: str | Path) -> Path:
    """``torch.save``, atomically."""
    import torch

    # a Python file, not the path: torch's own C++ writer reports a failed write as a bare
    # "unexpected pos" RuntimeError, a Python file's as the OSError it is (a full disk's errno)
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        torch.save(obj, f)
    return Path(path)


def save_figure(fig, path: str | Path, **kwargs) -> Path:
    """``matplotlib`` ``fig.savefig``, atomically (the format follows the suffix)."""
    with atomic_path(path) as tmp:
        fig.savefig(tmp, **kwargs)
    return Path(path)


def file_sha256(path: str | Path) -> str:
    """The hex sha256 of the file at ``path`` (read in blocks: ``hashlib.file_digest``)."""
    import hashlib

    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


def is_temporary(path: Path) -> bool:
    return path.name.startswith(".") and TMP_MARK in path.name


def remove_stale_temporaries(directory: str | Path) -> int:
    """Delete the leftovers of writes that a killed process never finished."""
    directory = Path(directory)
    if not directory.is_dir():
        return 0
    stale = [p for p in directory.iterdir() if p.is_file() and is_temporary(p)]
    for p in stale:
        with contextlib.suppress(OSError):
            p.unlink()
    return len(stale)


@contextlib.contextmanager
def deferred_interrupt(message: str = "saving: Ctrl-C takes effect once the save is done") -> Iterator[list]:
    """Hold back Ctrl-C (SIGINT) while the block runs: a second Ctrl-C during the final save
    must not cut the save short. Yields a list that holds the signals that came meanwhile,
    so the caller can stop afterwards. Only in the main thread (signals live there)."""
    pending: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield pending
        return

    def hold(signum, frame):
        pending.append(signum)
        print(f"\n{message}", flush=True)

    previous = signal.signal(signal.SIGINT, hold)
    try:
        yield pending
    finally:
        signal.signal(signal.SIGINT, previous)



@contextlib.contextmanager
def uninterrupted(what: str) -> Iterator[None]:
    """A block that Ctrl-C cannot cut in half (an update and its counting-off; an env step, its
    storing and its counting): a SIGINT meanwhile is held until the block is done, then raised
    as KeyboardInterrupt. Cut inside an update, some optimisers would have stepped and others
    not (or one only for part of its parameters), and the save that follows would keep that mix
    (Adam's step counts disagreeing with the update count); cut after an env step, the step
    would be counted but not stored or not counted towards the next update."""
    with deferred_interrupt(f"Ctrl-C: finishing the {what} under way, then stopping") as pending:
        yield
    if pending:
        raise KeyboardInterrupt

# ---- safe reads -------------------------------------------------------------------------
def read_error(path: str | Path, what: str, exc: BaseException) -> ValueError:
    """One line saying why ``path`` could not be read as ``what``. A refused pickle payload
    (``weights_only=True`` met a Python object) is named as such; its text is not passed
    on, since torch's advice there (``weights_only=False``) would run the payload."""
    import pickle

    if isinstance(exc, pickle.UnpicklingError):
        if "unsupported global" in str(exc).lower():
            return ValueError(f"{path}: refused to load: it holds pickled Python objects, not plain tensors "
                              f"(a foreign or tampered {what}); nothing in it was run")
        return ValueError(f"{path} is not a readable {what} (truncated, corrupt or not a torch file)")
    first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    return ValueError(f"{path} is not a readable {what} (truncated, corrupt or of another kind): {first}")


def torch_load(path: str | Path, what: str, map_location="cpu"):
    """``torch.load(weights_only=True)`` with one-line errors (``read_error``)."""
    import pickle
    import zipfile

    import torch

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no {what} at {path}")
    try:
        return torch.load(str(path), map_location=map_location, weights_only=True)
    except (RuntimeError, pickle.UnpicklingError, EOFError, zipfile.BadZipFile, ValueError, OSError) as exc:
        raise read_error(path, what, exc) from exc
