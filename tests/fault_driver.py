"""Fill the disk under ``thick`` commands, start runs at the same instant, and check what
survives (used by test_crash_safety.py).

    python tests/fault_driver.py CASE DIR      -> one JSON object on stdout

A full disk is simulated with a file-size limit (``RLIMIT_FSIZE``, the limit of ``ulimit -f``)
and SIGXFSZ ignored, so that a ``write()`` past the limit fails with EFBIG as one on a full disk
fails with ENOSPC. Like crash_driver.py, the driver imports the toolkit once, runs no torch op
itself and forks one child per phase of a case (stderr through a pipe, which no file-size limit
touches):

1. ``prepare``: what the case starts from (a run with a checkpoint, a dataset), no limit;
2. ``full``: the command under the limit (``CASES[case]["limit"]`` bytes): it must exit 2 with
   one ``thick <command>: no space left ...`` line on stderr naming the file;
3. ``again``: the same command with the limit lifted (free space): it must exit 0 and reach
   what it was asked for.

Between 2 and 3 the driver looks for partial files: every file under a final name must read
back (``.npz``, ``.json``, ``.zip``, ``.png``, ``.pt``), and the temporaries of the failed write
must be gone (a resume deletes any that a kill left; a full disk must not leave any).

Two cases of one run folder, not of a full disk: ``race`` forks three ``thick train`` into one
new folder and releases them with one barrier (after the imports, so that nothing but the
lock keeps them apart); ``stale`` kills (SIGKILL) a process that holds a folder's lock, then
starts a run there.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import signal
import sys
import zipfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from crash_driver import TINY  # noqa: E402  (the crash test's tiny run, one copy for both drivers)
ENV = "thick/Corridor-v0"
SETS = sum((["--set", f"{k}={v}"] for k, v in TINY.items()), [])


def _train(out: Path, steps: int, *extra: str) -> list[str]:
    return ["train", "--algo", "thick-dreamer", "--env", ENV, "--steps", str(steps), "--logdir", str(out / "run"),
            "--eval-every", "1000", "--eval-episodes", "1", "--checkpoint-every", "10", "--quiet", *SETS, *extra]


def _world_model(out: Path, updates: int) -> list[str]:
    return ["train-world-model", "--env", ENV, "--collect", "60", "--updates", str(updates), "--checkpoint-every",
            "2", "--logdir", str(out / "wm"), *SETS]


def _collect(out: Path, fmt: str) -> list[str]:
    return ["collect", "--env", ENV, "--steps", "60", "--out", str(out / "data"), "--image-size", "32",
            "--format", fmt]


def _compare(out: Path) -> list[str]:
    return ["compare", "--env", ENV, "--algo", "random", "--steps", "10", "--seeds", "1", "--episodes", "1",
            "--out", str(out / "cmp")]


# case: what runs before (no limit), the command under the limit, and the limit in bytes. The
# limits fall between the sizes of the files each command writes first, so that the write of
# the case's file is the one that fails: replay episodes (~1 kB) and run.json pass 4 kB, agent
# zips (~1 MB) do not; staged Minari episodes (~1 kB) pass 20 kB, its HDF5 file does not;
# compare.json (~2 kB) passes 8 kB, compare.png (~30 kB) does not.
CASES = {
    "checkpoint": {"prepare": lambda o: _train(o, 20), "run": lambda o: _train(o, 40, "--resume"), "limit": 4096,
                   "names": "checkpoints/thick-dreamer_30_steps.zip"},
    "replay-episode": {"prepare": lambda o: _train(o, 20), "run": lambda o: _train(o, 40, "--resume"),
                       "limit": 512, "names": "replay/"},
    "world-model": {"prepare": lambda o: _world_model(o, 2), "run": lambda o: _world_model(o, 4), "limit": 4096,
                    "names": "world_model.pt"},
    "collect": {"prepare": None, "run": lambda o: _collect(o, "npz"), "limit": 512, "names": "data/"},
    "minari": {"prepare": None, "run": lambda o: _collect(o, "minari"), "limit": 20_000, "names": "data/"},
    "compare-json": {"prepare": None, "run": _compare, "limit": 256, "names": "compare.json"},
    "compare-figure": {"prepare": None, "run": _compare, "limit": 8192, "names": "compare.png"},
}


def _child(argv: list[str], limit: int | None, err_fd: int) -> None:
    import torch

    torch.set_num_threads(1)
    from thick_agents.cli import main

    if limit is not None:   # a full disk: writes past `limit` bytes fail with EFBIG
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, resource.getrlimit(resource.RLIMIT_FSIZE)[1]))
    sys.stdout = open(os.devnull, "w")
    os.dup2(err_fd, 2)
    code = 99
    try:
        code = main(argv)
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 1
    finally:
        sys.stderr.flush()
        os._exit(code)


def _start(argv: list[str], limit: int | None = None, barrier=None) -> tuple[int, int]:
    """Fork a child that runs ``thick argv`` (after ``barrier``, if any); (pid, its stderr's pipe)."""
    read, write = os.pipe()
    pid = os.fork()
    if pid == 0:
        os.close(read)
        if barrier is not None:
            barrier.wait()
        _child(argv, limit, write)
    os.close(write)
    return pid, read


def _finish(pid: int, read: int) -> dict:
    chunks = []
    while chunk := os.read(read, 65536):
        chunks.append(chunk)
    os.close(read)
    _, status = os.waitpid(pid, 0)
    return {"pid": pid, "rc": os.waitstatus_to_exitcode(status), "stderr": b"".join(chunks).decode(errors="replace")}


def run_phase(argv: list[str], limit: int | None = None) -> dict:
    return _finish(*_start(argv, limit))


def race(out: Path, n: int = 3) -> dict:
    """``n`` runs into one new folder, released by one barrier."""
    import multiprocessing

    barrier = multiprocessing.get_context("fork").Barrier(n)
    started = [_start(_train(out, 20), barrier=barrier) for _ in range(n)]
    runs = [_finish(pid, read) for pid, read in started]
    return {"case": "race", "runs": runs, "partial": partial_files(out)}


def stale(out: Path) -> dict:
    """A process that holds the run folder's lock is killed; then a run starts there."""
    pid = os.fork()
    if pid == 0:
        from thick_agents.runs import RunDir

        with RunDir(out / "run").locked():
            os.kill(os.getpid(), signal.SIGKILL)
        os._exit(3)
    _, status = os.waitpid(pid, 0)
    holder = (out / "run" / ".lock").read_text().strip()
    return {"case": "stale", "killed": pid, "killed_status": status, "lock_held_pid": holder,
            "run": run_phase(_train(out, 20))}


def partial_files(root: Path) -> list[str]:
    """Files under ``root`` that do not read back as what their name says, and temporaries."""
    import numpy as np

    bad = []
    for path in sorted(p for p in root.rglob("*") if p.is_file()):
        name = path.name
        try:
            if ".tmp-" in name:
                bad.append(f"{path}: a temporary left behind")
            elif name.endswith(".npz"):
                with np.load(path) as data:
                    [data[k] for k in data.files]
            elif name.endswith(".json"):
                json.loads(path.read_text())
            elif name.endswith(".zip"):
                with zipfile.ZipFile(path) as archive:
                    if archive.testzip() is not None:
                        bad.append(f"{path}: a damaged member")
            elif name.endswith((".png", ".pt")):
                head = path.read_bytes()[:8]
                if name.endswith(".png") and head != b"\x89PNG\r\n\x1a\n":
                    bad.append(f"{path}: not a PNG")
                if name.endswith(".pt") and not zipfile.is_zipfile(path):
                    bad.append(f"{path}: not a torch file")
        except Exception as exc:  # noqa: BLE001 (any failure to read back is a partial file)
            bad.append(f"{path}: {type(exc).__name__}: {exc}")
    return bad


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("case", choices=sorted(CASES) + ["race", "stale"])
    parser.add_argument("out")
    args = parser.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import thick_agents.algorithms.dreamer  # noqa: F401  (imports only: no torch op runs in the driver)
    import thick_agents.cli  # noqa: F401
    import thick_agents.train  # noqa: F401
    import thick_envs  # noqa: F401

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.case in ("race", "stale"):
        print(json.dumps(race(out) if args.case == "race" else stale(out)))
        return
    case = CASES[args.case]
    report = {"case": args.case, "names": case["names"]}
    if case["prepare"] is not None:
        report["prepare"] = run_phase(case["prepare"](out))
    report["full"] = run_phase(case["run"](out), limit=case["limit"])
    report["partial"] = partial_files(out)
    report["again"] = run_phase(case["run"](out))
    report["partial_after"] = partial_files(out)
    manifest = out / "run" / "run.json"
    if manifest.is_file():
        report["run_step"] = (json.loads(manifest.read_text()).get("checkpoint") or {}).get("step")
    progress = out / "wm" / "progress.json"
    if progress.is_file():
        report["wm_updates"] = json.loads(progress.read_text()).get("updates")
    print(json.dumps(report))


if __name__ == "__main__":
    main()
