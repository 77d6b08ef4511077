"""``thick bench world-model``: seconds per training update, THICK vs flat, per preset.

One update = ``ThickWorldModel.train_step`` on a batch of the preset's shape (16 x 50):
the low level (Eq. 9) and, for THICK, the high level (Eq. 18). The flat model is the
same module with ``use_context=False`` (DreamerV2's RSSM, no high level). Both are timed
in the same process, alternating, after one warm-up update each; the median is kept.
"""
from __future__ import annotations

import statistics
import time

import torch

from thick_agents.config import load_preset
from stable_baselines3.common.utils import get_device

from thick_agents.benchmarks.timing import sync
from thick_agents.train_world_model import synthetic_batch

ACTION_DIM = 6  # MiniHack's EscapeRoom action count; the cost hardly depends on it


def _time_updates(model, batch, n: int) -> list[float]:
    times = []
    for _ in range(n):
        start = time.perf_counter()
        model.train_step(batch)
        sync(model.device)
        times.append(time.perf_counter() - start)
    return times


def bench_preset(preset: str, updates: int = 3, device: str = "auto", overrides: dict | None = None) -> dict:
    from thick_agents.world_model.thick_world_model import ThickWorldModel

    dev = get_device(device)
    torch.manual_seed(0)
    cfg = load_preset(preset, **(overrides or {}))
    thick = ThickWorldModel(cfg, ACTION_DIM, True, dev)
    flat = ThickWorldModel(cfg.replace(use_context=False), ACTION_DIM, True, dev)
    batch = synthetic_batch(cfg, ACTION_DIM)
    _time_updates(thick, batch, 1)
    _time_updates(flat, batch, 1)
    thick_times, flat_times = [], []
    for _ in range(updates):  # alternate, so machine noise hits both alike
        thick_times += _time_updates(thick, batch, 1)
        flat_times += _time_updates(flat, batch, 1)
    t, f = statistics.median(thick_times), statistics.median(flat_times)
    return {"preset": preset, "device": str(dev), "batch": [cfg.data.batch_size, cfg.data.seq_len],
            "image_size": cfg.data.image_size, "updates": updates, "thick_s_per_update": round(t, 4),
            "flat_s_per_update": round(f, 4), "ratio": round(t / f, 3),
            "torch_threads": torch.get_num_threads()}


def run(presets: list[str] | None = None, updates: int = 3, device: str = "auto") -> dict:
    presets = presets or ["cpu-small", "minihack"]
    return {"results": [bench_preset(p, updates, device) for p in presets]}
