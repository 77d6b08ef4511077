"""Checkpoints for SB3 on-policy runs, so that a stopped PPO run goes on where it stopped.

SB3 saves a model (``model.save``) but a run stopped half-way through ``learn`` starts again
from nothing. :class:`Checkpoint` is an SB3 callback that writes ``ppo_checkpoint.zip``
atomically every ``every`` env steps, with ``ppo_checkpoint.json`` beside it: the env steps and
the training seconds it holds. :func:`resume` loads it onto a fresh VecEnv, so that
``learn(remaining, reset_num_timesteps=False)`` continues the same step count. What a resumed
run loses: the rollout collected since the checkpoint (at most ``every`` env steps of work) and
the random streams' state (the env and the policy's sampling are re-seeded with ``seed +
num_timesteps``), so a resumed run is not bit-identical to an uninterrupted one.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

from stable_baselines3.common.callbacks import BaseCallback

from thick_agents.atomic import atomic_path, write_json

CHECKPOINT = "ppo_checkpoint.zip"
CHECKPOINT_INFO = "ppo_checkpoint.json"


class Checkpoint(BaseCallback):
    """Save the model to ``logdir/ppo_checkpoint.zip`` whenever ``num_timesteps`` is a multiple
    of ``every`` (put it after an evaluation callback of the same period, so that the checkpoint
    holds that evaluation). ``seconds_before``: training seconds of earlier processes of the run;
    ``ppo_checkpoint.json`` records ``{"num_timesteps", "seconds"}`` with them included."""

    def __init__(self, logdir: str | Path, every: int, seconds_before: float = 0.0):
        super().__init__()
        if every < 1:
            raise ValueError(f"every={every}: a checkpoint period is a positive number of env steps")
        self.logdir, self.every, self.seconds_before = Path(logdir), int(every), float(seconds_before)

    def _on_training_start(self) -> None:
        self.t0 = time.perf_counter()

    def seconds(self) -> float:
        """Training seconds of the run so far, earlier processes included."""
        return self.seconds_before + time.perf_counter() - self.t0

    def _on_step(self) -> bool:
        if self.num_timesteps % self.every == 0:
            self.save()
        return True

    def save(self) -> None:
        with atomic_path(self.logdir / CHECKPOINT) as tmp:
            self.model.save(tmp)
        write_json(self.logdir / CHECKPOINT_INFO, {"num_timesteps": int(self.num_timesteps),
                                                    "seconds": round(self.seconds(), 3)})


def checkpoint_info(logdir: str | Path) -> dict | None:
    """``{"num_timesteps", "seconds"}`` of ``logdir``'s checkpoint, or None where it has none
    (or only half of one: a model without its record, from a stop between the two writes)."""
    logdir = Path(logdir)
    if not (logdir / CHECKPOINT).is_file() or not (logdir / CHECKPOINT_INFO).is_file():
        return None
    try:
        info = json.loads((logdir / CHECKPOINT_INFO).read_text())
        return {"num_timesteps": int(info["num_timesteps"]), "seconds": float(info["seconds"])}
    except (ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{logdir / CHECKPOINT_INFO} is unreadable ({exc}); delete it and "
                         f"{logdir / CHECKPOINT} to train this run again from the start") from None


def resume(algo_class, logdir: str | Path, venv, seed: int | None):
    """The checkpointed model of ``logdir`` (one that :func:`checkpoint_info` finds) on ``venv``,
    re-seeded with ``seed + num_timesteps``."""
    path = Path(logdir) / CHECKPOINT
    try:
        model = algo_class.load(path, env=venv, device="cpu")
    except Exception as exc:   # SB3 raises zipfile / pickle / KeyError errors for a damaged zip
        raise ValueError(f"{path} is not a readable SB3 checkpoint ({type(exc).__name__}: {exc}); delete it to "
                         "train this run again from the start") from None
    if seed is not None:
        model.set_random_seed(seed + model.num_timesteps)
    return model


def remove(logdir: str | Path) -> None:
    """Drop a finished run's checkpoint (its ``model.zip`` has superseded it)."""
    for name in (CHECKPOINT, CHECKPOINT_INFO):
        (Path(logdir) / name).unlink(missing_ok=True)
