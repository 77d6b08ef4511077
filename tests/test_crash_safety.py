"""kill -9 at random instants and in the middle of saves, a disk that fills, runs started at the
same instant into one folder, then --resume: the run ends at exactly the requested steps with
nothing lost, its model kept its optimiser state, and each fault is at most one line on stderr.

The driver (tests/crash_driver.py) forks real ``thick train`` runs and kills them with
SIGKILL (or a double Ctrl-C); see its docstring for what each trial checks."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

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
    # a SIGKILLed run leaves its pid in the folder's lock; its resume takes the lock over and says so
    killed = [(k, t["lock_left"]) for k, t in enumerate(trials) if t["lock_left"] and "resume_status" in t]
    assert len(killed) >= 4 and all(
        f"took over the lock left by pid {pid}, which is gone" in (tmp_path / f"trial{k:02d}-resume.stderr").read_text()
        for k, pid in killed), killed
    assert not any(t["lock_left"] for t in trials if t["mode"] == "double-sigint")   # a Ctrl-C'd run releases it


# ---- a full disk, same-instant starts, a killed lock holder ----------------------------------
# tests/fault_driver.py runs each case in forked children (see its docstring); a full disk is a
# file-size limit with SIGXFSZ ignored, so that write() fails with EFBIG as on a full disk.
FAULT_DRIVER = Path(__file__).resolve().parent / "fault_driver.py"


def _fault(case: str, out: Path) -> dict:
    root = FAULT_DRIVER.parents[1]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(root), "PYTHONDONTWRITEBYTECODE": "1"}
    proc = subprocess.run([sys.executable, str(FAULT_DRIVER), case, str(out)], capture_output=True, text=True,
                          timeout=300, env=env, cwd=root)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _lines(stderr: str) -> list[str]:
    """stderr's lines, less the progress bars' (tqdm redraws them with \\r) and the run's own
    status lines (``resume: continuing ...``)."""
    lines = [line.rsplit("\r", 1)[-1] for line in stderr.splitlines()]
    return [line for line in lines if line.strip() and "it/s]" not in line and not line.startswith("resume: ")]


FULL_DISK_CASES = ["checkpoint", "replay-episode", "world-model", "collect", "minari", "compare-json",
                   "compare-figure"]


@pytest.mark.parametrize("case", FULL_DISK_CASES)
def test_a_full_disk_is_one_line_loses_nothing_and_the_same_command_then_goes_on(tmp_path, case):
    if case == "minari":
        pytest.importorskip("minari")
        pytest.importorskip("h5py")
    r = _fault(case, tmp_path)
    assert r.get("prepare", {"rc": 0})["rc"] == 0, r
    full = r["full"]
    assert "Traceback" not in full["stderr"] and "Exception ignored" not in full["stderr"], full["stderr"][-3000:]
    lines = _lines(full["stderr"])
    assert full["rc"] == 2 and len(lines) == 1, full
    line = lines[0]
    assert line.startswith("thick ") and ": no space left on the device: " in line, line
    assert r["names"] in line and "(EFBIG: File too large)" in line and "kept: " in line, line
    assert not r["partial"], r["partial"]                      # nothing half-written under a final name
    if case in ("checkpoint", "replay-episode"):               # the last good checkpoint, named, and how to go on
        assert "kept: the run's checkpoint at step 20 (" in line and "--resume goes on from step 20" in line
        assert r["run_step"] == 40                             # resumed to exactly the steps asked for
    if case == "world-model":
        assert "at update 2, whole" in line and r["wm_updates"] == 4
    assert r["again"]["rc"] == 0 and "Traceback" not in r["again"]["stderr"], r["again"]
    assert not r["partial_after"], r["partial_after"]


def test_runs_started_at_the_same_instant_into_one_folder_one_runs_the_others_get_one_line(tmp_path):
    r = _fault("race", tmp_path)
    runs = r["runs"]
    winners = [run for run in runs if run["rc"] == 0]
    assert len(winners) == 1, runs
    for run in runs:
        if run is not winners[0]:
            lines = _lines(run["stderr"])
            assert run["rc"] == 2 and len(lines) == 1, run
            assert f"is in use: another run (pid {winners[0]['pid']})" in lines[0] and "--logdir" in lines[0], lines
    assert not r["partial"], r["partial"]
    assert (tmp_path / "run" / ".lock").read_text() == ""      # released: no pid left behind


def test_the_lock_of_a_killed_run_is_taken_over_with_a_line_that_says_so(tmp_path):
    r = _fault("stale", tmp_path)
    assert r["lock_held_pid"] == str(r["killed"])              # SIGKILL left its pid in the lock file
    run = r["run"]
    assert run["rc"] == 0, run
    lines = _lines(run["stderr"])
    assert lines == [f"warning: {tmp_path / 'run'}: took over the lock left by pid {r['killed']}, which is gone "
                     f"(a run that was killed); this run (pid {run['pid']}) holds it now"], lines
