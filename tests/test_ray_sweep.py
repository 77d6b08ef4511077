"""Sweeps on Ray Tune: ``thick compare --backend ray`` / ``thick sweep``.

One local Ray instance (2 CPUs) serves the module. Budgets are tiny: the corridor, 150 env steps,
a world model that updates every 20 steps after 100 of prefill (2-3 updates), 2-4 evaluation
episodes. What is checked: the ray backend writes the very rows the local backend writes (same
seeds, same returns: both run one torch thread, and the trial builds and trains the agent as
``trials.train_one`` does); a trial whose worker is SIGKILLed after its first checkpoint
restarts from that checkpoint (its reports go on from step 100, never again from 0); finished
trials are not rerun; the sweep file is validated with clear errors.
"""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import pytest
import torch

from thick_agents.cli import main
from thick_agents.compare import CPU_RECIPE, compare, summarise

ENV = "thick/Corridor-v0"
TINY = {**CPU_RECIPE, "prefill": 100, "train_every": 20, "batch_size": 4, "seq_len": 8}
EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "sweeps"

pytestmark = pytest.mark.timeout(600)  # Ray on a busy 2-core box: generous


@pytest.fixture(scope="module")
def local_ray():
    import ray

    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)  # never a leftover cluster
    yield ray
    ray.shutdown()


@pytest.fixture
def one_thread():
    before = torch.get_num_threads()
    torch.set_num_threads(1)  # what each trial runs with (cpus_per_trial=1)
    yield
    torch.set_num_threads(before)


def _reports(trial_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (trial_dir / "result.json").read_text().splitlines()]


def test_ray_backend_writes_the_local_backends_rows(tmp_path, local_ray, one_thread):
    kw = dict(env_id=ENV, algos=("random", "dreamer"), steps=150, seeds=(0, 1), episodes=4, preset="cpu-small",
              overrides=TINY, device="cpu", progress=False)
    local = compare(out=str(tmp_path / "local"), **kw)
    ray = compare(out=str(tmp_path / "ray"), backend="ray", checkpoint_every=100, **kw)
    key = lambda r: (r["algo"], r["seed"])  # noqa: E731
    strip = lambda r: {k: v for k, v in r.items() if k != "train_s"}  # noqa: E731 (wall time differs)
    assert [strip(r) for r in sorted(ray["runs"], key=key)] == [strip(r) for r in sorted(local["runs"], key=key)]
    assert len(ray["runs"]) == 4 and all(r["overrides"] == {} for r in ray["runs"])
    # the random baseline's returns depend on the seed: the rows are not all alike
    assert {tuple(r["returns"]) for r in ray["runs"] if r["algo"] == "random"} != {(0.0,) * 4}
    on_disk = json.loads((tmp_path / "ray" / "compare.json").read_text())
    assert set(on_disk) == set(json.loads((tmp_path / "local" / "compare.json").read_text()))
    assert [s["algo"] for s in on_disk["summary"]] == [s["algo"] for s in local["summary"]]
    assert on_disk["summary"][0]["mean_return"] == pytest.approx(summarise(local["runs"])[0]["mean_return"])
    experiments = list((tmp_path / "ray" / "ray").glob("thick-*"))   # Tune's storage under --out
    assert len(experiments) == 1 and len(list(experiments[0].glob("dreamer-s*"))) == 2
    stamp = (tmp_path / "ray" / "compare.json").stat().st_mtime_ns
    again = compare(out=str(tmp_path / "ray"), backend="ray", checkpoint_every=100, **kw)  # all done: nothing runs
    assert (tmp_path / "ray" / "compare.json").stat().st_mtime_ns == stamp and again["runs"] == ray["runs"]


def test_a_killed_trial_resumes_from_its_checkpoint_and_finished_ones_are_not_rerun(tmp_path, local_ray,
                                                                                      monkeypatch):
    from thick_agents.ray_tune import KILL_ONCE_ENV, run_trials

    monkeypatch.setenv(KILL_ONCE_ENV, str(tmp_path / "killed"))
    setup = {"env": ENV, "steps": 150, "episodes": 2, "preset": "cpu-small", "overrides": TINY}
    trials = [("random", 0, {}), ("thick-dreamer", 0, {})]
    rows = []
    done = run_trials(trials, setup, tmp_path / "out", rows.append, device="cpu", checkpoint_every=100,
                      progress=False)
    assert (tmp_path / "killed" / "thick-dreamer-s0").read_text() == "100"   # SIGKILLed after its checkpoint at 100
    by_algo = {d["row"]["algo"]: d for d in done}
    assert sorted(by_algo) == ["random", "thick-dreamer"] and sorted(r["algo"] for r in rows) == sorted(by_algo)
    thick = by_algo["thick-dreamer"]
    # attempt 2 restored the checkpoint of step 100 and its agent went on from step 100, not 0, to 150
    assert thick["metrics"]["resumed_from_step"] == 100 and thick["metrics"]["start_step"] == 100
    assert thick["metrics"]["step"] == 150
    steps = [r["step"] for r in _reports(Path(thick["path"]))]   # what the driver recorded (it may miss the
    assert steps[-1] == 150 and steps == sorted(set(steps))      # report the worker sent just before it died)
    # THICK reports its change rate (a mean over its updates); random, which has no context, reports NaN
    assert 0.0 <= thick["metrics"]["wm/change_rate"] <= 1.0                  # a fraction (NaN fails this)
    assert math.isnan(by_algo["random"]["metrics"]["wm/change_rate"])
    assert {"eval/mean_return", "eval/success_rate", "time/wall_s"} <= set(thick["metrics"])
    assert len(_reports(Path(by_algo["random"]["path"]))) == 1               # ran once, not again after the kill
    # the same call again restores the finished experiment: nothing reruns, the same rows come back
    before = {d["path"]: len(_reports(Path(d["path"]))) for d in done}
    again = run_trials(trials, setup, tmp_path / "out", lambda row: None, device="cpu", checkpoint_every=100,
                       progress=False)
    assert sorted(json.dumps(d["row"]) for d in again) == sorted(json.dumps(d["row"]) for d in done)
    assert {d["path"]: len(_reports(Path(d["path"]))) for d in again} == before


def test_a_trial_killed_inside_its_checkpoint_save_fails_with_its_last_good_step_and_resumes_from_it(
        tmp_path, local_ray, monkeypatch):
    from thick_agents.ray_tune import KILL_IN_SAVE_ENV, TrialsUnfinished, run_trials

    monkeypatch.setenv(KILL_IN_SAVE_ENV, str(tmp_path / "killed"))
    setup = {"env": ENV, "steps": 150, "episodes": 2, "preset": "cpu-small", "overrides": TINY}
    trials = [("random", 0, {}), ("thick-dreamer", 0, {})]
    rows = []
    kw = dict(device="cpu", checkpoint_every=50, max_failures=0, progress=False)
    with pytest.raises(TrialsUnfinished) as failed:
        run_trials(trials, setup, tmp_path / "out", rows.append, **kw)
    assert (tmp_path / "killed" / "thick-dreamer-s0").read_text() == "100"   # SIGKILLed in the save of step 100
    message = str(failed.value)
    assert "\n" not in message and "1 failed after 0 retries: thick-dreamer-s0 (" in message, message
    assert "last good step 50)" in message and "the same command again resumes them" in message, message
    assert [r["algo"] for r in rows] == ["random"]                           # the other trial finished
    # the same call again (Tune's restore): the killed trial goes on from step 50, its last good checkpoint
    done = run_trials(trials, setup, tmp_path / "out", rows.append, **kw)
    thick = next(d for d in done if d["row"]["algo"] == "thick-dreamer")
    assert thick["metrics"]["resumed_from_step"] == 50 and thick["metrics"]["start_step"] == 50
    assert thick["metrics"]["step"] == 150
    assert sorted(r["algo"] for r in rows) == ["random", "random", "thick-dreamer"]   # random: its row again
    random_trial = next(d for d in done if d["row"]["algo"] == "random")
    assert len(_reports(Path(random_trial["path"]))) == 1                    # ...but it did not run again


def test_sweep_file_runs_a_grid_and_rows_carry_their_overrides(tmp_path, one_thread, capsys):
    sweep = tmp_path / "sweep.yaml"
    sweep.write_text(f"env: {ENV}\nalgos: [random, thick-dreamer]\nseeds: 1\nsteps: 120\nepisodes: 2\n"
                     f"overrides: {json.dumps({'prefill': 100, 'train_every': 20, 'batch_size': 4, 'seq_len': 8})}\n"
                     f"grid:\n  sparsity_scale: [auto]\n  target_change_rate: [0.05, 0.2]\nbackend: local\n"
                     f"out: {tmp_path / 'out'}\n")
    assert main(["sweep", "--config", str(sweep), "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    saved = json.loads((tmp_path / "out" / "compare.json").read_text())
    points = [{"sparsity_scale": "auto", "target_change_rate": t} for t in (0.05, 0.2)]
    assert [(run["algo"], run["overrides"]) for run in saved["runs"]] == [
        ("random", {}), ("thick-dreamer", points[0]), ("thick-dreamer", points[1])]    # random once: it reads no preset
    assert [(s["algo"], s["overrides"]) for s in r["summary"]] == [("random", {}), ("thick-dreamer", points[0]),
                                                                  ("thick-dreamer", points[1])]
    assert saved["overrides"]["prefill"] == 100 and saved["overrides"]["lr"] == CPU_RECIPE["lr"]  # recipe + file
    assert main(["sweep", "--config", str(sweep), "--backend", "local", "--address", "auto"]) == 2
    assert "--address needs --backend ray" in capsys.readouterr().err


@pytest.mark.parametrize("text, message", [
    ("env: thick/Corridor-v0\ngrid: {sparsity_scale: [1]}\nstep: 100\n", "unknown key(s) ['step']"),
    ("env: thick/Corridor-v0\ngrid: {sparsity_scal: [1]}\n",
     "unknown override key(s) ['sparsity_scal'] (did you mean sparsity_lr, sparsity_scale?)"),
    ("env: thick/Corridor-v0\ngrid: {target_change_rate: [1.5]}\n", "target_change_rate must lie in (0, 1)"),
    ("env: thick/Corridor-v0\ngrid: {sparsity_scale: []}\n", "grid: sparsity_scale must be a non-empty list"),
    ("env: thick/Corridor-v0\n", "missing grid"),
    ("env: thick/Corridor-v0\ngrid: {sparsity_scale: [1]}\nalgos: [sac]\n", "unknown algos ['sac']"),
    ("env: thick/Corridor-v0\ngrid: {sparsity_scale: [1]}\nseeds: 0\n", "seeds must be an integer of at least 1"),
    ("env: thick/Corridor-v0\ngrid: {sparsity_scale: [1]}\nbackend: dask\n", "backend must be local or ray"),
    ("env: thick/Nope-v0\ngrid: {sparsity_scale: [1]}\n", "unknown env id"),
])
def test_sweep_file_errors_name_what_is_wrong(tmp_path, capsys, text, message):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    assert main(["sweep", "--config", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("thick sweep: ") and message in err and "Traceback" not in err
    assert not (tmp_path / "runs").exists()


def test_example_sweeps_are_valid_grids():
    from thick_agents.sweep import read_sweep

    beta = read_sweep(EXAMPLES / "thick_beta.yaml")          # the paper's "How to tune" set, one seed
    assert [p["sparsity_scale"] for p in beta["points"]] == [0.1, 1, 5, 10, 25, 50] and beta["seeds"] == [0]
    assert beta["backend"] == "ray" and beta["overrides"]["gate_grad"] == "exact"
    rate = read_sweep(EXAMPLES / "thick_target_rate.yaml")
    assert rate["points"] == [{"sparsity_scale": "auto", "target_change_rate": t} for t in (0.05, 0.1, 0.2)]


def test_ray_backend_without_ray_names_the_extra(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray raises ImportError
    args = ["compare", "--algo", "random", "--seeds", "1", "--steps", "10", "--episodes", "1", "--backend", "ray",
            "--out", str(tmp_path)]
    assert main(args) == 2
    assert "pip install thick-toolkit[ray]" in capsys.readouterr().err
    assert main(["compare", "--algo", "random", "--address", "auto", "--out", str(tmp_path)]) == 2
    assert "--address needs --backend ray" in capsys.readouterr().err


def test_a_checkpoint_folder_counts_only_when_every_listed_file_is_whole(tmp_path):
    from thick_agents.ray_tune import _complete_state

    folder = tmp_path / "checkpoint_000003"
    (folder / "replay").mkdir(parents=True)
    (folder / "run.json").write_text("{}")
    (folder / "replay" / "0-3.npz").write_bytes(b"x" * 10)
    files = {"run.json": 2, "replay/0-3.npz": 10}
    (folder / "trial.json").write_text(json.dumps({"step": 300, "train_s": 1.0, "files": files}))
    assert _complete_state(folder)["step"] == 300
    (folder / "replay" / "0-3.npz").write_bytes(b"x" * 4)        # a copy cut short
    assert _complete_state(folder) is None
    (folder / "replay" / "0-3.npz").unlink()                       # a file not copied yet
    assert _complete_state(folder) is None
    assert _complete_state(tmp_path / "checkpoint_000004") is None  # no trial.json at all
