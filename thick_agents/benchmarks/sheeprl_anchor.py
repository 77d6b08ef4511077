"""The side-by-side anchor: this toolkit's DreamerV2 update against SheepRL 0.8.4's at the same
sizes, in alternating processes (``make bench-sheeprl``; not part of the test suite).

Each round starts one process per side, ours (``--side ours``, this interpreter) and SheepRL's
(``sheeprl_side.py`` with ``--sheeprl-python``, the interpreter of SheepRL's own virtual
environment, so that neither package's dependencies reach the other's), with the same thread
count; each times ``--updates`` updates after a warm-up and reports its median. Rounds alternate
the order, so drift on a noisy machine hits both sides. The sizes are the ``minihack`` preset's
flat DreamerV2 (``sheeprl_side.py`` lists them); ours is ``agent.train()`` on a replay batch,
SheepRL's its ``dreamer_v2.train`` on a random batch of the same shape.

Output (``--json``): ``{"rounds": [{"ours_s", "sheeprl_s"}, ...], "ours_s", "sheeprl_s" (medians
over rounds), "ratio" (ours / SheepRL), "setup": {...}}``.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

SIDE = Path(__file__).with_name("sheeprl_side.py")
DEFAULT_SHEEPRL_PYTHON = ".venv-sheeprl/bin/python"


def ours(updates: int, threads: int, preset: str = "minihack", env_id: str = "thick/KeyRoom-Fixed-S5-v0") -> dict:
    """Median seconds of this toolkit's DreamerV2 ``agent.train()`` at ``preset``."""
    import time

    import torch

    from thick_agents.benchmarks.update_bench import ready_agents

    torch.set_num_threads(threads)
    agent = ready_agents(["dreamer"], env_id, preset, 0, "cpu", None)["dreamer"]
    cfg = agent.cfg
    times = []
    for i in range(updates + 1):
        start = time.perf_counter()
        agent.train()
        if i:
            times.append(time.perf_counter() - start)
    agent.env.close()
    wm, data, beh = cfg.world_model, cfg.data, cfg.behavior
    sizes = {"deter": wm.deter_dim, "hidden": wm.hidden_dim, "stoch": wm.stoch_categoricals,
             "classes": wm.stoch_classes, "cnn_depth": wm.cnn_depth, "units": wm.head_units,
             "layers": wm.head_layers, "batch": data.batch_size, "seq_len": data.seq_len,
             "horizon": beh.imag_horizon, "image_size": data.image_size, "actions": agent.world_model.action_dim}
    return {"s_per_update": statistics.median(times), "times": times, "threads": threads, "sizes": sizes}


def _run(cmd: list[str], threads: int) -> dict:
    env = {**os.environ, "OMP_NUM_THREADS": str(threads), "MKL_NUM_THREADS": str(threads)}
    out = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if out.returncode:
        raise RuntimeError(f"{' '.join(cmd)} failed (exit {out.returncode}):\n{out.stderr[-3000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def bench(rounds: int = 3, updates: int = 5, threads: int = 2, sheeprl_python: str = DEFAULT_SHEEPRL_PYTHON,
          progress: bool = True) -> dict:
    if not Path(sheeprl_python).exists():
        raise FileNotFoundError(f"no SheepRL interpreter at {sheeprl_python}: run `make bench-sheeprl` (it builds "
                                "SheepRL 0.8.4's own virtual environment in .venv-sheeprl), or give sheeprl_python "
                                "the Python of an environment that has sheeprl==0.8.4")
    mine = [sys.executable, "-m", "thick_agents.benchmarks.sheeprl_anchor", "--side", "ours",
            "--updates", str(updates), "--threads", str(threads)]
    rows, sizes, version = [], None, None
    for r in range(rounds):
        side = {}
        ours_first = r % 2 == 0
        for which in (("ours", "sheeprl") if ours_first else ("sheeprl", "ours")):
            if which == "ours":
                res = _run(mine, threads)
                sizes = res["sizes"]
            else:
                args = [f"--{k.replace('_', '-')}={v}" for k, v in (sizes or {}).items()]
                res = _run([sheeprl_python, str(SIDE), "--updates", str(updates), "--threads", str(threads), *args],
                           threads)
                version = res["sheeprl"]
            side[which] = res["s_per_update"]
        rows.append({"ours_s": round(side["ours"], 4), "sheeprl_s": round(side["sheeprl"], 4)})
        if progress:
            print(f"round {r + 1}/{rounds}: ours {side['ours']:.3f} s, SheepRL {side['sheeprl']:.3f} s",
                  file=sys.stderr, flush=True)
    o = statistics.median(x["ours_s"] for x in rows)
    s = statistics.median(x["sheeprl_s"] for x in rows)
    return {"rounds": rows, "ours_s": round(o, 4), "sheeprl_s": round(s, 4), "ratio": round(o / s, 3),
            "setup": {"sizes": sizes, "updates": updates, "threads": threads, "sheeprl": version,
                      "order": "alternating, ours first in odd rounds"}}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--side", choices=("ours",), help=argparse.SUPPRESS)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--updates", type=int, default=5)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--sheeprl-python", default=DEFAULT_SHEEPRL_PYTHON)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    if args.side == "ours":
        print(json.dumps(ours(args.updates, args.threads)))
        return
    result = bench(args.rounds, args.updates, args.threads, args.sheeprl_python)
    print(json.dumps(result, indent=None if args.json else 1))


if __name__ == "__main__":
    main()
