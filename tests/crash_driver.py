"""Kill ``thick train`` runs with real signals and resume them (used by test_crash_safety.py).

    python tests/crash_driver.py --trials 20 --out DIR      -> one JSON object on stdout

The driver imports the toolkit once and never runs a torch op itself, then forks one child
per run (fork is safe before any torch thread pool exists, and it saves the ~4 s start-up
of a fresh interpreter per run). Each trial:

1. a child starts a run; once ``run.json`` records its first checkpoint (before it, a kill
   only makes the resume start again from step 0), the driver kills it with SIGKILL, either
   at a random instant (``random``), or the moment a write is in flight: a ``.*.tmp-*`` file
   is seen (``in-save``), or sends SIGINT twice, 0.1 s apart, the second landing in the final
   save (``double-sigint``);
2. the driver reads, from disk, the checkpoint that ``run.json`` names and the replay that
   belongs to it (transitions, and a hash of each episode file);
3. a second child resumes the run to the end; the driver checks that it exited 0, that
   the run holds exactly the requested steps, that the replay holds exactly one transition
   per env step, and that every episode recorded up to the checkpoint is still there,
   unchanged (the unfinished ones as the first steps of a finished episode);
4. the lock: a run killed while it held its folder's lock leaves its pid in ``.lock``
   (``lock_left``); the resume must take it over and say so on stderr;
5. the models: a child reads the checkpoint's zip before the resume and the final model after
   it; in both, every optimiser's Adam step count must equal the zip's update count (each
   optimiser steps once per update), the checkpoint's that run.json records and, at the end,
   the EXPECTED_UPDATES of an uninterrupted run. A resume that lost Adam's state (or the
   update count) ends with fewer Adam steps than updates.

A trial that ends before any checkpoint (killed before run.json, or before the first
checkpoint) proves nothing about resuming: its ``ok`` is None, not True (False if it fails).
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
            image_size=32, pretrain=1)
STEPS, CHECKPOINT_EVERY, ENV = 40, 6, "thick/Corridor-v0"
# updates of an uninterrupted run: the pretrain update once the prefill is done, then every
# train_every env steps from step prefill on (12 .. 17 is the first 6); a resumed one makes as many
# (its checkpoints fall every train_every steps, and a resume never runs the pretrain update again)
EXPECTED_UPDATES = TINY["pretrain"] + (STEPS - TINY["prefill"] + 1) // TINY["train_every"]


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


def _model_summary(zip_path: Path, out: Path) -> None:
    """(In a child: torch runs only there.) An agent zip's update count and, per optimiser, the
    set of Adam step counts of its parameters."""
    import io
    import zipfile

    import torch

    with zipfile.ZipFile(zip_path) as archive:
        data = json.loads(archive.read("data"))
        steps = {}
        for name in archive.namelist():
            if name.endswith(".pth"):
                state = torch.load(io.BytesIO(archive.read(name)), weights_only=True)
                if isinstance(state, dict) and "param_groups" in state:
                    steps[name[:-4]] = sorted({int(s["step"]) for s in state["state"].values()})
    out.write_text(json.dumps({"updates": data["_n_updates"], "steps": steps}))


def _read_model(zip_path: Path, out: Path) -> dict:
    pid = os.fork()
    if pid == 0:
        code = 1
        try:
            _model_summary(zip_path, out)
            code = 0
        finally:
            os._exit(code)
    _, status = os.waitpid(pid, 0)
    return json.loads(out.read_text()) if status == 0 and out.exists() else {"error": status}


def _adam_steps_match(model: dict, updates: int) -> bool:
    """Every optimiser of the zip took exactly ``updates`` steps (no state at all before the first)."""
    want = [updates] if updates else []
    return model.get("updates") == updates and len(model.get("steps", {})) >= 5 and \
        all(v == want for v in model["steps"].values())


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


def _has_checkpoint(logdir: Path) -> bool:
    try:
        return bool(json.loads((logdir / "run.json").read_text()).get("checkpoint"))
    except (OSError, ValueError):
        return False


def _wait_for_checkpoint(pid: int, logdir: Path, timeout: float = 60.0) -> None:
    """Until run.json records a checkpoint (or the child ends, or ``timeout``): a kill before it
    tests nothing about resuming (see the module docstring)."""
    deadline = time.perf_counter() + timeout
    while not _has_checkpoint(logdir) and time.perf_counter() < deadline:
        if os.waitpid(pid, os.WNOHANG) != (0, 0):
            raise ChildProcessError(f"the run in {logdir} ended before its first checkpoint")
        time.sleep(0.002)


def _kill(pid: int, mode: str, logdir: Path, rng: random.Random) -> dict:
    start = time.perf_counter()
    hit_write = False
    try:
        _wait_for_checkpoint(pid, logdir)
    except ChildProcessError:
        return {"mode": mode, "hit_write": False, "finished_first": True}
    if mode == "random":
        time.sleep(rng.uniform(0.0, 1.5))
        hit_write = bool(_temporaries(logdir))
        os.kill(pid, signal.SIGKILL)
    elif mode == "in-save":
        skip, seen, deadline = rng.randint(0, 3), 0, time.perf_counter() + 30
        while time.perf_counter() < deadline:
            if _temporaries(logdir):  # a write after the first checkpoint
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
        time.sleep(rng.uniform(0.2, 1.2))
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
    lock = logdir / ".lock"          # the pid a killed run left in its lock (empty once released)
    result["lock_left"] = lock.read_text().strip() if lock.is_file() else ""
    if not (logdir / "run.json").exists():  # killed before the run had started writing
        result.update(ok=None, note="killed before run.json")
        return result
    before = _replay_at_checkpoint(logdir)
    ck = json.loads((logdir / "run.json").read_text())["checkpoint"]
    ck_model_ok = None
    if ck:
        ck_model = _read_model(logdir / ck["model"], out / f"trial{k:02d}-checkpoint-model.json")
        ck_model_ok = _adam_steps_match(ck_model, ck["updates"])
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
    final_model = _read_model(logdir / "model.zip", out / f"trial{k:02d}-final-model.json") if status == 0 else {}
    result.update(checkpoint_step=before["step"], transitions_at_checkpoint=before["transitions"],
                  resume_status=status, final_step=after.get("step"), final_transitions=transitions,
                  episodes_kept=kept, ongoing_kept=ongoing_kept, stale_temporaries=len(_temporaries(logdir)),
                  checkpoint_model_ok=ck_model_ok, final_updates=final_model.get("updates"),
                  final_adam_steps=final_model.get("steps"))
    ok = bool(status == 0 and after.get("step") == STEPS and transitions == STEPS and kept and ongoing_kept
              and before["transitions"] == before["step"] and ck_model_ok is not False
              and _adam_steps_match(final_model, EXPECTED_UPDATES))
    # without a checkpoint the run only started again from step 0: not a pass of resuming
    result["ok"] = ok if (not ok or ck) else None
    if ck is None:
        result["note"] = "no checkpoint before the kill"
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
    print(json.dumps({"trials": results, "ok": all(r["ok"] is not False for r in results),
                      "passed": sum(r["ok"] is True for r in results),
                      "hit_write": sum(r["hit_write"] for r in results)}))


if __name__ == "__main__":
    main()
