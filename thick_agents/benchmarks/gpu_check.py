"""``make bench-gpu``: the GPU check in one call, one JSON summary on stdout.

On a machine with a CUDA device it runs the CUDA tests (``pytest -m cuda``: one update equal to
the CPU's, every agent learning, acting and saving there) and ``thick bench floor --device cuda``
at ``cpu-small`` and ``minihack`` (2 timed updates each), within ``budget_s`` (default 600 s)
altogether. Without one it says so and exits 0: nothing here depends on a GPU being present.

Summary: ``{"gpu": name | null, "torch", "cuda", "tests": {"passed", "failed", "skipped", "rc",
"seconds"}, "floor": {...thick bench floor's JSON...} | {"error": ...}, "seconds"}``. The paper's
figures for comparison: ≈ 0.3 s / 0.7 s per update for DreamerV2 / THICK Dreamer at its sizes.
"""
from __future__ import annotations

import json
import re
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _pytest_counts(output: str) -> dict:
    counts = {k: 0 for k in ("passed", "failed", "skipped", "errors")}
    for n, word in re.findall(r"(\d+) (passed|failed|skipped|errors?)", output):
        counts["errors" if word.startswith("error") else word] = int(n)
    return counts


def run_tests(timeout_s: float) -> dict:
    """``pytest -m cuda tests`` in a subprocess; its counts, return code and seconds."""
    tic = time.perf_counter()
    try:
        proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-m", "cuda", "tests"], cwd=ROOT,
                              capture_output=True, text=True, timeout=timeout_s)
        out = {**_pytest_counts(proc.stdout[-4000:]), "rc": proc.returncode}
        if proc.returncode:
            out["tail"] = proc.stdout[-2000:]
    except subprocess.TimeoutExpired:
        out = {"rc": None, "error": f"the CUDA tests ran past {timeout_s:.0f} s"}
    out["seconds"] = round(time.perf_counter() - tic, 1)
    return out


def run_floor(presets=("cpu-small", "minihack"), updates: int = 2) -> dict:
    from thick_agents.benchmarks.floor_bench import run

    try:
        return run(presets, ("dreamer", "thick-dreamer"), "cuda", updates)
    except Exception as exc:  # noqa: BLE001 - reported in the summary, the check goes on
        return {"error": f"{type(exc).__name__}: {exc}"}


def check(budget_s: float = 600.0) -> dict:
    import torch

    summary = {"gpu": None, "torch": torch.__version__, "cuda": torch.version.cuda}
    if not torch.cuda.is_available():
        summary["note"] = "no CUDA device here: nothing to check (run this on a machine with a GPU)"
        return summary
    tic = time.perf_counter()
    summary["gpu"] = torch.cuda.get_device_name(0)
    summary["tests"] = run_tests(timeout_s=budget_s * 0.5)
    summary["floor"] = run_floor()
    summary["seconds"] = round(time.perf_counter() - tic, 1)
    return summary


def main(argv=None) -> int:
    summary = check()
    print(json.dumps(summary))
    tests = summary.get("tests")
    return 0 if tests is None or tests.get("rc") == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
