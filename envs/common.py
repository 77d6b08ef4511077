"""Small pieces every ``thick/`` environment shares: action checks, frame resizing,
optional-dependency imports and the off-screen rendering default.

Each function has one job; env modules import them rather than re-implementing.
"""
from __future__ import annotations

import importlib
import os
from types import ModuleType
from typing import Any

import numpy as np
from gymnasium import spaces


def set_headless_rendering_default() -> None:
    """Pick MuJoCo's EGL (Mesa) off-screen backend unless the user chose one.

    Must run before ``mujoco`` is first imported; ``envs/__init__`` calls it.
    """
    os.environ.setdefault("MUJOCO_GL", "egl")
    if os.environ["MUJOCO_GL"] == "egl":
        os.environ.setdefault("PYOPENGL_PLATFORM", "egl")


class MissingExtra(ImportError):
    """An optional dependency is not installed; the message names the extra that installs it.
    The command line reports it in one line (a plain ImportError, a bug, keeps its traceback)."""


def install_hint(extra: str, what: str) -> str:
    """One line: what needs the extra, and the command that installs it."""
    return f"{what} needs the {extra} extra: pip install thick-toolkit[{extra}] (or `make install` in a checkout)"


def require(module: str, extra: str, what: str = "This environment") -> ModuleType:
    """Import an optional dependency, or raise ``MissingExtra`` saying what needs it and which
    extra installs it (the one place every optional import of the toolkit goes through).

    >>> require("numpy", "minihack").__name__
    'numpy'
    """
    try:
        return importlib.import_module(module)
    except ImportError as exc:  # ModuleNotFoundError included
        raise MissingExtra(f"{install_hint(extra, what)}; '{module}' could not be imported ({exc})") from exc


def repeat_count(value: Any, name: str = "action_repeat") -> int:
    """An action repeat as an ``int`` (Python or NumPy integer >= 1, not a bool), else a ValueError."""
    if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < 1:
        raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
    return int(value)


def validate_action(space: spaces.Space, action: Any) -> Any:
    """Return ``action`` in the space's canonical form, or raise ValueError naming the space.

    Discrete: any integer scalar (Python/NumPy int, 0-d or 1-element array) is accepted.
    Box: any array-like of the right shape with finite values inside the bounds; it is
    cast to the space's dtype (float64 input is fine for a float32 space).
    """
    if isinstance(space, spaces.Discrete):
        arr = np.asarray(action)
        if arr.size == 1 and np.issubdtype(arr.dtype, np.integer):
            value = int(arr.reshape(()))
            if space.start <= value < space.start + space.n:
                return value
        elif arr.size == 1 and np.issubdtype(arr.dtype, np.floating) and float(arr) == int(arr):
            value = int(arr.reshape(()))
            if space.start <= value < space.start + space.n:
                return value
        raise ValueError(f"Action {action!r} is outside the action space {space}.")
    if isinstance(space, spaces.Box):
        try:
            arr = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"Action {action!r} is outside the action space {space}.") from None
        if arr.shape != space.shape:
            raise ValueError(
                f"Action of shape {arr.shape} does not fit the action space {space} "
                f"(expected shape {space.shape})."
            )
        tol = 1e-6
        if not np.all(np.isfinite(arr)) or np.any(arr < space.low - tol) or np.any(arr > space.high + tol):
            raise ValueError(f"Action {action!r} is outside the action space {space}.")
        return np.clip(arr, space.low, space.high).astype(space.dtype)
    if not space.contains(action):
        raise ValueError(f"Action {action!r} is outside the action space {space}.")
    return action


def image_space(size: int) -> spaces.Box:
    """The observation space of every ``thick/`` task: ``Box(0, 255, (S, S, 3), uint8)``."""
    if not isinstance(size, (int, np.integer)) or size < 8:
        raise ValueError(f"image_size must be an integer >= 8, got {size!r}")
    return spaces.Box(0, 255, (int(size), int(size), 3), np.uint8)


def resize_frame(frame: np.ndarray, size: int) -> np.ndarray:
    """Resize an (H, W, 3) uint8 frame to (size, size, 3) with OpenCV's INTER_AREA.

    INTER_AREA averages source pixels (the right filter for shrinking); for enlarging
    it behaves like bilinear. A frame already of the target size is returned as is.
    """
    import cv2

    if frame.shape[0] == size and frame.shape[1] == size:
        return np.ascontiguousarray(frame, dtype=np.uint8)
    return cv2.resize(frame, (size, size), interpolation=cv2.INTER_AREA)
