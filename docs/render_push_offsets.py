"""Render docs/img/escape_room_push_offsets.png: where EscapeRoom's context changes fall around
Table 2's event t* (the first step in front of the boulder), for seeds 0 and 1 of
`thick bench contexts --env thick/EscapeRoom-v0` with the defaults.

Each seed's model is trained exactly as the benchmark trains it (`contexts_bench.train_and_score`,
3000 steps, 2000 updates, ≈ 25 min on one thread) and cached under runs/push_offsets/, so a
second run only draws. Run from the repository root:

    OMP_NUM_THREADS=1 python docs/render_push_offsets.py
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from thick_agents.benchmarks import contexts_bench as cb
from thick_agents.config import load_preset
from thick_agents.world_model.thick_world_model import ThickWorldModel

ENV, SEEDS, OFFSETS = "thick/EscapeRoom-v0", (0, 1), np.arange(-6, 7)
CACHE, OUT = Path("runs/push_offsets"), Path("docs/img/escape_room_push_offsets.png")


def changes_around_tstar(seed: int) -> tuple[np.ndarray, dict]:
    """% of the boulder events with a context change at each offset from t*, and the benchmark's score."""
    cfg = load_preset("cpu-small")
    weights, score_file = CACHE / f"seed{seed}.pt", CACHE / f"seed{seed}.json"
    if weights.exists():   # the benchmark's data are drawn from the seed alone: the same episodes again
        data = cb.collect_scripted(ENV, 3000, 0.2, seed, cfg.data.image_size, 0.5)
        model = ThickWorldModel(cfg, data.replay.episodes[0]["action"].shape[-1], True, "cpu")
        model.load_state_dict(torch.load(weights))
        score = json.loads(score_file.read_text())
    else:
        model, data, score = cb.train_and_score(ENV, cfg, 3000, 2000, 0.2, seed, "cpu", True, 0.5)
        CACHE.mkdir(parents=True, exist_ok=True)
        torch.save(model.state_dict(), weights)
        score_file.write_text(json.dumps({k: score[k] for k in ("table2_pct", "chance_pct", "change_rate")}))
    counts, n = np.zeros(len(OFFSETS)), 0
    for ep, marks in zip(data.replay.episodes, data.events["boulder"], strict=True):
        ch = np.asarray(cb.context_changes(model, ep)).astype(bool)
        for t in np.flatnonzero(marks):
            n += 1
            for i, o in enumerate(OFFSETS):
                counts[i] += bool(0 < t + o < len(ch) and ch[t + o])
    return 100 * counts / max(n, 1), score


def main() -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(SEEDS), figsize=(8, 2.6), sharey=True)
    for ax, seed in zip(axes, SEEDS, strict=True):
        pct, score = changes_around_tstar(seed)
        ax.axvspan(-1.5, 1.5, color="tab:green", alpha=0.15, lw=0)
        ax.bar(OFFSETS, pct, color="tab:blue")
        ax.axvline(2, color="tab:red", ls=":", lw=1)
        ax.set_title(f"seed {seed}: table2_pct {score['table2_pct']} (chance {score['chance_pct']})", fontsize=9)
        ax.set_xlabel("step of the change − t* (in front of the boulder)", fontsize=8)
        ax.set_xticks(OFFSETS)
        print(seed, score, dict(zip(OFFSETS.tolist(), pct.round(1).tolist())))
    axes[0].set_ylabel("% of boulder events", fontsize=8)
    axes[-1].text(-1.45, 70, "Table 2's\n±1 window", fontsize=7, color="tab:green")
    axes[-1].text(2.6, 55, "first step whose gate\nsees the filled pool\n(t* + 2 if pushed at once)",
                  fontsize=7, color="tab:red")
    fig.tight_layout()
    OUT.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(OUT, dpi=110)
    print("wrote", OUT)


if __name__ == "__main__":
    main()
