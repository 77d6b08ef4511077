"""The toolkit's warning classes and its error for a full disk, importable without torch (the
command line formats them).

``MissingExtra``, the error of an optional dependency that is not installed, lives with the
optional imports in ``thick_envs.common``.
"""
from __future__ import annotations

import errno as _errno
import os


class RunWarning(UserWarning):
    """Something about a run folder worth knowing; the run goes on: settings that differ from the
    run being resumed (it keeps its own), a run folder from before ``run.json``, an unreadable
    evaluation history. ``thick`` prints each as one ``warning:`` line."""


# ---- a full disk ----------------------------------------------------------------------------
# ENOSPC: no space left; EFBIG: the file-size limit (``ulimit -f``) or the filesystem's largest
# file; EDQUOT: the user's quota. Each means "this write cannot land", whichever file it is.
DISK_FULL_ERRNOS = frozenset(code for code in (_errno.ENOSPC, _errno.EFBIG, getattr(_errno, "EDQUOT", None))
                             if code is not None)
_DISK_FULL_WORDS = ("no space left", "file too large", "disk quota exceeded")


def disk_full_cause(exc: BaseException | None) -> BaseException | None:
    """The exception in ``exc``'s chain (itself, its cause, its context) that says a write found
    no space, or None. The chain matters: torch and zipfile wrap the ``OSError`` of a failed
    ``write()`` in a ``RuntimeError`` of their own; h5py puts the errno into its message."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        if isinstance(exc, DiskFullError):
            return exc
        if isinstance(exc, OSError) and exc.errno in DISK_FULL_ERRNOS:
            return exc
        if isinstance(exc, (OSError, RuntimeError)) and any(w in str(exc).lower() for w in _DISK_FULL_WORDS):
            return exc
        exc = exc.__cause__ or exc.__context__
    return None


class DiskFullError(OSError):
    """A write that found no space (ENOSPC, EFBIG, EDQUOT): one line naming the file that could
    not be written, what was kept and how to go on. Nothing partial is left under the file's
    name (every write is atomic, ``thick_agents.atomic``): the file is its previous version or
    absent. ``thick`` prints it as one line, exit code 2."""

    def __init__(self, path, cause: BaseException | None = None, kept: str | None = None,
                 then: str | None = None):
        code = getattr(cause, "errno", None)
        code = code if code in DISK_FULL_ERRNOS else _errno.ENOSPC
        super().__init__(code, _errno.errorcode.get(code, "ENOSPC"), str(path) if path is not None else None)
        self.path, self.kept, self.then = path, kept, then
        self.reason = f"{_errno.errorcode.get(code, 'ENOSPC')}: {os.strerror(code)}"

    def with_context(self, kept: str | None = None, then: str | None = None) -> "DiskFullError":
        """The same failure with what the caller knows was kept and how to go on."""
        return DiskFullError(self.path, self, kept or self.kept, then or self.then)

    def __str__(self) -> str:
        where = str(self.path) if self.path is not None else "a file"
        kept = self.kept or "that file as it was before this write (or absent), nothing partial under its name"
        then = self.then or "free some space, then run the same command again"
        return f"no space left on the device: {where} could not be written ({self.reason}); kept: {kept}; {then}"

    def __reduce__(self):  # picklable (Ray sends a trial's error to the driver), errno and all
        return _disk_full_error, (self.path, self.errno, self.kept, self.then)


def _disk_full_error(path, code: int, kept: str | None, then: str | None) -> DiskFullError:
    return DiskFullError(path, OSError(code, os.strerror(code)), kept, then)


def finish_after(failure: BaseException | None, save, on_disk_full) -> None:
    """The end of a run whose body raised ``failure`` (None: it did not): the final ``save()``,
    except after a full disk (another save would only fail again, and what is on disk stays as it
    is); then ``failure`` again. A full disk, in the body or in the save, becomes
    ``on_disk_full(DiskFullError)``'s error (one line naming what was kept), raised from None."""
    try:
        if failure is None or as_disk_full(failure) is None:
            save()
        if failure is not None:
            raise failure
    except Exception as exc:
        full = as_disk_full(exc)
        if full is None:
            raise
        raise on_disk_full(full) from None


def as_disk_full(exc: BaseException, path=None) -> DiskFullError | None:
    """``exc`` as a ``DiskFullError`` (naming ``path``, or the file the OSError names) if it
    is one, else None."""
    cause = disk_full_cause(exc)
    if cause is None:
        return None
    if isinstance(cause, DiskFullError):
        return cause
    return DiskFullError(path if path is not None else getattr(cause, "filename", None), cause)
