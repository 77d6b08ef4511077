"""``thick train-world-model``: train both levels of a THICK world model from replay.

Data flows one way: dataset folder (or a fresh random collection) -> ``SequenceReplay``
-> ``ThickWorldModel.train_step``. Everything a resumed run needs lives in ``logdir``:

    logdir/replay/            with --collect: the collected episodes (npz), written once each
    logdir/world_model.pt     weights + optimiser states (``torch.load(weights_only=True)``)
    logdir/progress.json      updates done so far, and the task, preset and dataset they used
    logdir/ (tfevents, progress.csv)   SB3 logger output: every loss term, change rate; a resumed
                              run continues progress.csv from its checkpoint's update

A ``--dataset`` is read where it lies, at every start. A run interrupted (Ctrl-C, or
kill -9 between checkpoints) keeps its last checkpoint (written atomically); starting the
same command again resumes from it. A run of another task, preset or dataset in the same
logdir is refused unless ``--overwrite``.
"""
from __future__ import annotations

import json
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from stable_baselines3.common.utils import get_device  # 'auto': CUDA when present
from thick_envs import check_env_id

from thick_agents.atomic import deferred_interrupt, uninterrupted, write_json
from thick_agents.errors import as_disk_full, finish_after
from thick_agents.config import ThickConfig, load_preset, parse_overrides  # noqa: F401 (re-exported)
from thick_agents.data.replay import SequenceReplay
from thick_agents.resumed_csv import ResumedCSVOutputFormat


@dataclass
class WorldModelRun:
    env_id: str
    cfg: ThickConfig
    logdir: Path
    updates: int
    dataset: str | None = None
    collect_steps: int = 0
    seed: int = 0
    device: str = "auto"
    log_every: int = 25
    checkpoint_every: int = 500
    progress: bool = True

    overwrite: bool = False

    @property
    def settings(self) -> dict:
        """What a resumed run must share with the run it continues."""
        return {"env": self.env_id, "preset": self.cfg.name,
                "dataset": str(Path(self.dataset).resolve()) if self.dataset else None,
                "collect": self.collect_steps if not self.dataset else 0}

    def check_logdir(self) -> int:
        """Updates already done in ``logdir`` (0 for a new run). The same command resumes;
        a run of another task, preset or dataset is refused unless ``overwrite``."""
        ckpt, progress_file = self.logdir / "world_model.pt", self.logdir / "progress.json"
        if not (ckpt.exists() or progress_file.exists()):
            return 0
        try:
            saved = json.loads(progress_file.read_text()) if progress_file.exists() else {}
        except (OSError, json.JSONDecodeError):
            saved = {}
        differs = [f"{key} {saved.get(key)!r} (now {value!r})" for key, value in self.settings.items()
                   if key in saved and saved[key] != value]
        if differs and not self.overwrite:
            raise ValueError(f"{self.logdir} holds a world-model run with another " + ", ".join(differs) +
                             "; rerun that command to resume it, or pass overwrite=True to start afresh here")
        if self.overwrite:   # the old run's logs too, as `thick train --overwrite` removes its TensorBoard folders
            logs = [self.logdir / "progress.csv", *self.logdir.glob("events.out.tfevents*")]
            for path in (ckpt, progress_file, self.logdir / "replay", *logs):
                shutil.rmtree(path) if path.is_dir() else path.unlink(missing_ok=True)
            return 0
        return int(saved.get("updates", 0))

    def disk_full(self, exc, updates: int | None):
        """``exc`` (a ``DiskFullError``) with the checkpoint that was kept and how to go on."""
        if updates is None:
            return exc.with_context(kept=f"no world-model checkpoint yet in {self.logdir}",
                                    then="free some space, then the same command again starts the run")
        return exc.with_context(kept=f"{self.logdir / 'world_model.pt'} at update {updates}, whole (progress.json "
                                     f"says so)", then=f"free some space, then the same command again goes on "
                                                       f"from update {updates}")

    def build_replay(self, env, resuming: bool) -> SequenceReplay:
        """A dataset is read where it lies (a resumed run reads it again); a random
        collection is stored in ``logdir/replay`` once and read from there on resume."""
        replay_dir = self.logdir / "replay"
        replay = SequenceReplay(**self.cfg.data.replay_kwargs(), seed=self.seed)
        if self.dataset:
            from thick_agents.data.datasets import read_dataset_into

            read_dataset_into(replay, self.dataset)     # npz or Minari
        elif resuming and replay_dir.is_dir() and any(replay_dir.glob("*.npz")):
            replay.load(replay_dir)
        elif self.collect_steps:
            from thick_agents.data.collect import collect

            collect(env, self.collect_steps, replay=replay, seed=self.seed, progress=self.progress)
            replay.save(replay_dir)
        if len(replay) == 0:
            raise ValueError(f"no data: {self.dataset or replay_dir} holds no episodes; pass dataset=PATH "
                             f"(a dataset from `thick collect`, npz or Minari) or collect=N")
        S = self.cfg.data.image_size
        shape = replay.all_episodes()[0]["image"].shape[1:3]
        if shape != (S, S):
            raise ValueError(f"{self.dataset or replay_dir} holds {shape[0]} px images; preset {self.cfg.name} "
                             f"uses {S} px (collect with image_size={S} or pass overrides={{'image_size': {shape[0]}}})")
        return replay

    def run(self) -> dict:
        import gymnasium as gym
        from stable_baselines3.common.logger import Logger, make_output_format
        from tqdm import tqdm

        import thick_envs  # noqa: F401
        from thick_agents.data.collect import action_dim
        from thick_agents.world_model.thick_world_model import ThickWorldModel

        torch.manual_seed(self.seed)
        self.logdir.mkdir(parents=True, exist_ok=True)
        check_env_id(self.env_id)
        done = self.check_logdir()
        ckpt, progress_file = self.logdir / "world_model.pt", self.logdir / "progress.json"
        resuming = ckpt.exists()
        env = gym.make(self.env_id, image_size=self.cfg.data.image_size)
        replay = self.build_replay(env, resuming)
        discrete = isinstance(env.action_space, gym.spaces.Discrete)
        if replay.all_episodes()[0]["action"].shape[1] != action_dim(env.action_space):
            raise ValueError(f"{self.dataset} holds actions of width {replay.all_episodes()[0]['action'].shape[1]}; "
                             f"{self.env_id} needs {action_dim(env.action_space)}: was it collected on another task?")
        model = ThickWorldModel(self.cfg, action_dim(env.action_space), discrete, get_device(self.device))
        if resuming:
            model.load_checkpoint(ckpt)
            print(f"resume: {self.logdir} from update {done} (data: {self.dataset or self.logdir / 'replay'}, "
                  f"{len(replay)} frames)", file=sys.stderr)   # stdout stays a bench's one JSON object
        else:
            done = 0
        # a finished run started again logs nothing; a resumed one continues progress.csv up to its
        # checkpoint (SB3's own csv output would start it afresh)
        logger = None if done >= self.updates else Logger(str(self.logdir), [
            *([make_output_format("stdout", str(self.logdir))] if self.progress else []),
            ResumedCSVOutputFormat(self.logdir / "progress.csv", "time/updates", done),
            make_output_format("tensorboard", str(self.logdir))])

        saved = {"updates": done if resuming else None}        # the newest checkpoint on disk

        def checkpoint():
            model.save(ckpt)                                        # atomic, then the count that matches it
            write_json(progress_file, {"updates": done, **self.settings})
            saved["updates"] = done

        start, metrics = time.perf_counter(), {}
        bar = tqdm(total=self.updates, initial=min(done, self.updates), desc="world model",
                   disable=not self.progress)
        failure = None
        try:
            while done < self.updates:
                with uninterrupted("update"):       # stepped and counted, or neither: the checkpoint matches
                    metrics = model.train_step(replay.sample())
                    done += 1
                bar.update(1)
                if done % self.log_every == 0 or done == self.updates:
                    for key, value in metrics.items():
                        logger.record(key, value)
                    logger.record("time/updates", done)
                    logger.record("time/s_per_update", (time.perf_counter() - start) / max(done, 1))
                    logger.dump(done)
                if done % self.checkpoint_every == 0:
                    checkpoint()
        except KeyboardInterrupt:
            print(f"\ninterrupted after {done} updates; checkpoint written to {ckpt}")
        except BaseException as exc:
            failure = exc
        def final_checkpoint():
            if done == saved["updates"]:    # nothing new (a finished run started again): the file stays byte
                return                      # for byte, so what was trained on it still matches its sha256
            with deferred_interrupt():
                checkpoint()

        try:
            bar.close()
            # a full disk: the newest checkpoint stays
            finish_after(failure, final_checkpoint, lambda full: self.disk_full(full, saved["updates"]))
        finally:
            try:
                if logger is not None:
                    logger.close()
            except Exception as exc:   # a full disk: only log lines are lost, the checkpoint is whole
                if as_disk_full(exc) is None:
                    raise
            env.close()
        return {"updates": done, "checkpoint": str(ckpt), "logdir": str(self.logdir),
                "replay_steps": len(replay), **{k: float(v) for k, v in metrics.items()}}


def train_world_model(env_id: str, preset: str = "cpu-small", updates: int = 1000, logdir: str = "runs/world_model",
                      dataset: str | None = None, collect: int = 0, seed: int = 0, device: str = "auto",
                      overrides: dict | None = None, **kwargs) -> dict:
    """Programmatic entry behind ``thick train-world-model`` (see the module docstring)."""
    cfg = load_preset(preset, **(overrides or {}))
    return WorldModelRun(env_id, cfg, Path(logdir), updates, dataset, collect, seed, device, **kwargs).run()


def synthetic_batch(cfg: ThickConfig, action_dim: int, seed: int = 0) -> dict[str, np.ndarray]:
    """A random batch of the preset's shapes (for speed measurements)."""
    rng = np.random.default_rng(seed)
    B, T, S = cfg.data.batch_size, cfg.data.seq_len, cfg.data.image_size
    is_first = np.zeros((B, T), bool)
    is_first[:, 0] = True
    return {
        "image": rng.integers(0, 256, (B, T, S, S, 3), dtype=np.uint8),
        "action": np.eye(action_dim, dtype=np.float32)[rng.integers(0, action_dim, (B, T))],
        "reward": rng.normal(size=(B, T)).astype(np.float32),
        "is_first": is_first,
        "is_terminal": np.zeros((B, T), bool),
    }
