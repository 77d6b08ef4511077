"""Kill ``thick train`` runs with real signals and resume them (used by test_crash_safety.py).

    python tests/crash_driver.py --trials 20 --out DIR      -> one JSON object on stdout

The driver imports the toolkit once and never runs a torch op itself, then forks one child
per run (fork is safe before any torch thread pool exists, and it saves the ~4 s start-up
of a fresh interpreter per run). Each trial:

1. a child starts a run; the driver kills it with SIGKILL, either at a random instant
   (``random``), or the moment a write is in flight: a ``.*.tmp-*`` file is seen
   (``in-save``), or sends SIGINT twice, 0.1 s apart, the second landing in the final
   save (``double-sigint``);
2. the driver reads, from disk, the checkpoint that ``run.json`` names and the replay that
   belongs to it (transitions, and a hash of each episode file);
3. a second child resumes the run to the end; the driver checks that it exited 0, that
   the run holds exactly the requested steps, that the replay holds exactly one transition
   per env step, and that every episode recorded up to the checkpoint is still there,
   unchanged (the unfinished ones as the first steps of a finished episode).
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import random
import signal
import sys
import time
from pathlib import Path

import numpy as np

TINY = dict(batch_size=4, seq_len=8, prefill=12, train_every=6, cnn_depth=4, deter_dim=16, hidden_dim=16,
            stoch_categoricals=2, stoch_classes=4, context_dim=2, head_units=16, head_layers=1,
            hl_ap_units=16, hl_ap_layers=1, hl_f_units=16, hl_f_layers=1, actor_units=16, actor_layers=1,
            critic_units=16, critic_layers=1, lh_critic_units=16, lh_critic_layers=1, imag_horizon=3,
            image_size=32)
STEPS, CHECKPOINT_EVERY, ENV = 40, 6, "thick/Corridor-v0"


def _train(logdir: Path, resume: bool) -> None:
    """The child: one run (or its resumption); exits with the CLI's code."""
    import torch

    torch.set_num_threads(1)
    from thick_agents.cli import main

    args = ["train", "--algo", "thick-dreamer", "--env", ENV, "--steps", str(STEPS), "--logdir", str(logdir),
            "--eval-every", "1000", "--checkpoint-every", str(CHECKPOINT_EVERY), "--quiet"]
    args += sum((["--set", f"{k}={v}"] for k, v in TINY.items()), [])
    if resume:
        args.append("--resume")
    sys.stdout = open(os.devnull, "w")
    err = os.open(logdir.parent / f"{logdir.name}{'-resume' if resume else ''}.stderr", os.O_WRONLY | os.O_CREAT | os.O_APPEND)
    os.dup2(err, 2)
    os._exit(main(args))


def _fork(logdir: Path, resume: bool) -> int:
    pid = os.fork()
    if pid == 0:
        try:
            _train(logdir, resume)
        finally:
            os._exit(99)
    return pid


def _temporaries(logdir: Path) -> list[Path]:
    found = []
    for folder in (logdir, logdir / "checkpoints", logdir / "replay"):
        if folder.is_dir():
            found += [p for p in folder.iterdir() if ".tmp-" in p.name]
    return found


def _replay_at_checkpoint(logdir: Path) -> dict:
    """What run.json's checkpoint says the replay held: transitions and episode hashes."""
    manifest = json.loads((logdir / "run.json").read_text())
    ck = manifest.get("checkpoint")
    if not ck:
        return {"step": 0, "transitions": 0, "episodes": {}, "ongoing": []}
    replay = logdir / "replay"
    episodes, transitions = {}, 0
    for p in replay.glob("*.npz"):
        name = p.name
        if name[0].isdigit() and int(name.split("-")[0]) < ck["replay"]["episodes"]:
            episodes[name] = hashlib.sha256(p.read_bytes()).hexdigest()
            transitions += int(name.split("-")[1].split(".")[0]) - 1
    ongoing = []
    for name in ck["replay"]["ongoing"]:
        with np.load(replay / name) as data:
            ongoing.append(data["reward"].copy())
            transitions += len(data["reward"]) - 1
    return {"step": ck["step"], "transitions": transitions, "episodes": episodes, "ongoing": ongoing}


def _kill(pid: int, mode: str, logdir: Path, rng: random.Random) -> dict:
    start = time.perf_counter()
    hit_write = False
    if mode == "random":
        time.sleep(rng.uniform(0.8, 2.6))
        hit_write = bool(_temporaries(logdir))
        os.kill(pid, signal.SIGKILL)
    elif mode == "in-save":
        skip, seen, deadline = rng.randint(0, 3), 0, time.perf_counter() + 30
        while time.perf_counter() < deadline:
            mid_run = (logdir / "checkpoints").is_dir() and any((logdir / "checkpoints").iterdir())
            if mid_run and _temporaries(logdir):  # a write after the first checkpoint
                seen += 1
                if seen > skip:
                    hit_write = True
                    break
                while _temporaries(logdir) and time.perf_counter() < deadline:
                    time.sleep(0.0005)
            if os.waitpid(pid, os.WNOHANG) != (0, 0):
                return {"mode": mode, "hit_write": False, "finished_first": True}
            time.sleep(0.0005)
        os.kill(pid, signal.SIGKILL)
    else:  # double-sigint
        time.sleep(rng.uniform(1.2, 2.4))
        os.kill(pid, signal.SIGINT)
        time.sleep(0.1)
        hit_write = bool(_temporaries(logdir))
        os.kill(pid, signal.SIGINT)
    _, status = os.waitpid(pid, 0)
    return {"mode": mode, "hit_write": hit_write, "killed_after_s": round(time.perf_counter() - start, 2),
            "first_status": status, "finished_first": False}


def trial(k: int, out: Path, mode: str, seed: int) -> dict:
    logdir = out / f"trial{k:02d}"
    out.mkdir(parents=True, exist_ok=True)
    rng = random.Random(seed * 1000 + k)
    result = _kill(_fork(logdir, resume=False), mode, logdir, rng)
    if not (logdir / "run.json").exists():  # killed before the run had started writing
        result.update(ok=True, note="killed before run.json")
        return result
    before = _replay_at_checkpoint(logdir)
    _, status = os.waitpid(_fork(logdir, resume=True), 0)
    after = json.loads((logdir / "run.json").read_text())["checkpoint"] or {}
    replay = logdir / "replay"
    finished = sorted(p for p in replay.glob("*.npz") if p.name[0].isdigit())
    transitions = sum(int(p.name.split("-")[1].split(".")[0]) - 1 for p in finished)
    for name in after.get("replay", {}).get("ongoing", []):
        with np.load(replay / name) as data:
            transitions += len(data["reward"]) - 1
    kept = all(p.exists() and hashlib.sha256(p.read_bytes()).hexdigest() == h
               for p, h in ((replay / n, h) for n, h in before["episodes"].items()))
    # each unfinished episode of the checkpoint is now a finished one that starts with it
    rewards = []
    for p in finished[len(before["episodes"]):len(before["episodes"]) + len(before["ongoing"])]:
        with np.load(p) as data:
            rewards.append(data["reward"].copy())
    ongoing_kept = all(any(len(r) == len(o) and np.array_equal(r, o) for r in rewards) for o in before["ongoing"]
                       if len(o) > 1)
    result.update(checkpoint_step=before["step"], transitions_at_checkpoint=before["transitions"],
                  resume_status=status, final_step=after.get("step"), final_transitions=transitions,
                  episodes_kept=kept, ongoing_kept=ongoing_kept, stale_temporaries=len(_temporaries(logdir)))
    result["ok"] = bool(status == 0 and after.get("step") == STEPS and transitions == STEPS and kept and ongoing_kept
                        and before["transitions"] == before["step"])
    return result


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--trials", type=int, default=20)
    parser.add_argument("--out", required=True)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import thick_agents.cli  # noqa: F401  (imports only: no torch op runs in the driver)
    import thick_agents.algorithms.dreamer  # noqa: F401
    import thick_agents.train  # noqa: F401
    import thick_envs  # noqa: F401

    modes = ["random", "in-save", "in-save", "random", "double-sigint"]
    out = Path(args.out)
    results = [trial(k, out, modes[k % len(modes)], args.seed) for k in range(args.trials)]
    print(json.dumps({"trials": results, "ok": all(r["ok"] for r in results),
                      "hit_write": sum(r["hit_write"] for r in results)}))


if __name__ == "__main__":
    main()
