"""Gymnasium spaces <-> plain JSON, so checkpoints never need pickle to restore them."""
from __future__ import annotations

import numpy as np
from gymnasium import spaces


def space_to_json(space: spaces.Space) -> dict:
    if isinstance(space, spaces.Discrete):
        return {"type": "Discrete", "n": int(space.n), "start": int(space.start)}
    if isinstance(space, spaces.Box):
        return {"type": "Box", "shape": list(space.shape), "dtype": str(space.dtype),
                "low": np.asarray(space.low).tolist(), "high": np.asarray(space.high).tolist()}
    raise ValueError(f"unsupported space {space}: THICK agents take Box images and Discrete / 1-D Box actions")


def space_from_json(d: dict) -> spaces.Space:
    try:
        if d["type"] == "Discrete":
            return spaces.Discrete(d["n"], start=d.get("start", 0))
        if d["type"] == "Box":
            dtype = np.dtype(d["dtype"])
            return spaces.Box(np.asarray(d["low"], dtype), np.asarray(d["high"], dtype), tuple(d["shape"]), dtype)
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"malformed space description {d!r}: {exc}") from exc
    raise ValueError(f"unknown space type in {d!r}")
