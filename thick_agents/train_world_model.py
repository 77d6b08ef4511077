"""``thick train-world-model``: train both levels of a THICK world model from replay.

Data flows one way: dataset folder (or a fresh random collection) -> ``SequenceReplay``
-> ``ThickWorldModel.train_step``. Everything a resumed run needs lives in ``logdir``:

    logdir/replay/            the episodes (npz), written once each
    logdir/world_model.pt     weights + optimiser states (``torch.load(weights_only=True)``)
    logdir/progress.json      updates done so far
    logdir/ (tfevents, progress.csv)   SB3 logger output: every loss term, change rate

A run interrupted (Ctrl-C) writes its checkpoint before it stops; starting the same
command again resumes from it.
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from stable_baselines3.common.utils import get_device  # 'auto': CUDA when present

from thick_agents.config import ThickConfig, load_preset
from thick_agents.replay import SequenceReplay


def parse_overrides(pairs: list[str] | None) -> dict:
    """``["key=value", ...]`` -> dict, values parsed as YAML scalars (``1e-4``, ``true``)."""
    import yaml

    out = {}
    for pair in pairs or []:
        if "=" not in pair:
            raise ValueError(f"--set expects key=value, got {pair!r}")
        key, value = pair.split("=", 1)
        parsed = yaml.safe_load(value)
        if isinstance(parsed, str):  # YAML 1.1 reads "1e-3" as a string: take numbers as numbers
            try:
                parsed = int(parsed) if parsed.lstrip("+-").isdigit() else float(parsed)
            except ValueError:
                pass
        out[key.strip()] = parsed
    return out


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

    def build_replay(self, env) -> SequenceReplay:
        replay_dir = self.logdir / "replay"
        replay = SequenceReplay(seq_len=self.cfg.seq_len, batch_size=self.cfg.batch_size,
                                prioritize_ends=self.cfg.prioritize_ends, seed=self.seed)
        if replay_dir.is_dir() and any(replay_dir.glob("*.npz")):
            return replay.load(replay_dir)  # resuming: the data of the interrupted run
        if self.dataset:
            replay.load(self.dataset)
        if self.collect_steps:
            from thick_agents.collect import collect

            collect(env, self.collect_steps, replay=replay, seed=self.seed, progress=self.progress)
        if len(replay) == 0:
            raise ValueError("no data: pass --dataset PATH (a folder of .npz episodes) or --collect N")
        replay.save(replay_dir)
        return replay

    def run(self) -> dict:
        import gymnasium as gym
        from stable_baselines3.common.logger import configure
        from tqdm import tqdm

        import envs  # noqa: F401
        from thick_agents.collect import action_dim
        from thick_agents.world_model.thick_world_model import ThickWorldModel

        torch.manual_seed(self.seed)
        self.logdir.mkdir(parents=True, exist_ok=True)
        env = gym.make(self.env_id, image_size=self.cfg.image_size)
        replay = self.build_replay(env)
        discrete = isinstance(env.action_space, gym.spaces.Discrete)
        ckpt, progress_file = self.logdir / "world_model.pt", self.logdir / "progress.json"
        model = ThickWorldModel(self.cfg, action_dim(env.action_space), discrete, get_device(self.device))
        done = 0
        if ckpt.exists():
            model.load_checkpoint(ckpt)
            done = json.loads(progress_file.read_text())["updates"] if progress_file.exists() else 0
        logger = configure(str(self.logdir), ["stdout", "csv", "tensorboard"] if self.progress else ["csv", "tensorboard"])

        def checkpoint():
            model.save(ckpt)
            progress_file.write_text(json.dumps({"updates": done, "env": self.env_id, "preset": self.cfg.name}))

        start, metrics = time.perf_counter(), {}
        bar = tqdm(total=self.updates, initial=min(done, self.updates), desc="world model",
                   disable=not self.progress)
        try:
            while done < self.updates:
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
        finally:
            bar.close()
            checkpoint()
            logger.close()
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
    B, T, S = cfg.batch_size, cfg.seq_len, cfg.image_size
    is_first = np.zeros((B, T), bool)
    is_first[:, 0] = True
    return {
        "image": rng.integers(0, 256, (B, T, S, S, 3), dtype=np.uint8),
        "action": np.eye(action_dim, dtype=np.float32)[rng.integers(0, action_dim, (B, T))],
        "reward": rng.normal(size=(B, T)).astype(np.float32),
        "is_first": is_first,
        "is_terminal": np.zeros((B, T), bool),
    }
