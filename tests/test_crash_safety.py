"""kill -9 at random instants and in the middle of saves, then --resume: the run ends at exactly
the requested steps with nothing lost, and its model kept its optimiser state.

The driver (tests/crash_driver.py) forks real ``thick train`` runs and kills them with
SIGKILL (or a double Ctrl-C); see its docstring for what each trial checks."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

TRIALS = 20
MIN_PASSED = 16  # of 20: the driver kills only after the first checkpoint, so nearly every trial counts


def test_runs_killed_anywhere_resume_with_nothing_lost_and_the_exact_step_count(tmp_path):
    root = Path(__file__).resolve().parents[1]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(root)}
    proc = subprocess.run([sys.executable, str(root / "tests" / "crash_driver.py"), "--trials", str(TRIALS),
                           "--out", str(tmp_path)], capture_output=True, text=True, timeout=600, env=env, cwd=root)
    assert proc.returncode == 0, proc.stderr[-3000:]
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    trials = report["trials"]
    assert len(trials) == TRIALS
    failed = [t for t in trials if t["ok"] is False]
    assert not failed, json.dumps(failed, indent=1)
    # a pass resumed from a checkpoint and checked the models: trials killed before the first
    # checkpoint (ok None) do not count
    assert sum(t["ok"] is True for t in trials) >= MIN_PASSED, json.dumps(trials, indent=1)
    # and enough of them resumed after an update (from step 18 on), where a lost Adam state shows
    # as fewer Adam steps than updates in the final model
    assert sum(t["ok"] is True and t["checkpoint_step"] >= 18 for t in trials) >= 4
    # the kills really landed in writes, and between checkpoints in mid-run (the in-save kills
    # wait for a write, so these hold however slow the machine is)
    assert sum(t["hit_write"] for t in trials) >= 4
    assert sum(1 for t in trials if 0 < t.get("checkpoint_step", 0) < 40) >= 4
    for t in trials:
        if "resume_status" in t:
            assert t["final_step"] == 40 and t["final_transitions"] == 40 and t["stale_temporaries"] == 0
    tracebacks = [p.name for p in tmp_path.glob("*-resume.stderr") if "Traceback" in p.read_text()]
    assert not tracebacks
