"""Issue #43's release layers, old against new, side by side in one process (docs/results/release-fidelity.md).

    python docs/ab_release_layers.py PRESET ROUNDS [THREADS]

The same agents (DreamerV2 and THICK Dreamer, ``PRESET``, filled as ``thick bench floor`` fills
them) built twice: with today's defaults (``new``: the release's GRU cell, Glorot init, Keras' Adam
epsilon, the window's is_first, the critics' joint clip, DreamerV2's std offset, the pretrain
update; the high level's release heads, Δτ head and loss average) and with those fields at their
values before the change (``old``: ``tests/test_update_equivalence.PRE_RELEASE_LAYERS`` and
``thick_agents.config.SHARED_HIGH_LEVEL`` with the preset's old F trunk, 3 layers at cpu-small,
5 in the paper presets). Their updates alternate, the order flipping
each round; it prints one JSON object: the median seconds per update of each and new / old.
"""
from __future__ import annotations

import json
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from test_update_equivalence import PRE_RELEASE_LAYERS  # noqa: E402

from thick_agents.benchmarks.update_bench import ready_agents  # noqa: E402
from thick_agents.config import SHARED_HIGH_LEVEL  # noqa: E402

ALGOS = ("dreamer", "thick-dreamer")


def main(preset: str = "cpu-small", rounds: int = 10, threads: int = 1) -> dict:
    torch.set_num_threads(threads)
    fill = {"train_every": 1000}      # filling the replay runs no updates (the pretrain one aside)
    old = {**PRE_RELEASE_LAYERS, **SHARED_HIGH_LEVEL, "hl_f_layers": 3 if preset == "cpu-small" else 5}
    variants = {"new": ready_agents(ALGOS, "thick/KeyRoom-Fixed-S5-v0", preset, 0, "cpu", fill),
                "old": ready_agents(ALGOS, "thick/KeyRoom-Fixed-S5-v0", preset, 0, "cpu", {**fill, **old})}
    times = {(v, a): [] for v in variants for a in ALGOS}
    for r in range(rounds):
        order = list(variants) if r % 2 == 0 else list(variants)[::-1]
        for algo in ALGOS:
            for v in order:
                start = time.perf_counter()
                variants[v][algo].train()
                times[v, algo].append(time.perf_counter() - start)
    med = {k: statistics.median(t) for k, t in times.items()}
    out = {"preset": preset, "rounds": rounds, "threads": threads, "date": time.strftime("%Y-%m-%d"),
           "s_per_update": {f"{v}/{a}": round(s, 4) for (v, a), s in med.items()},
           "new_over_old": {a: round(med["new", a] / med["old", a], 3) for a in ALGOS}}
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "cpu-small", int(sys.argv[2]) if len(sys.argv) > 2 else 10,
         int(sys.argv[3]) if len(sys.argv) > 3 else 1)
