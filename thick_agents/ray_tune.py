"""The Ray Tune backend of ``thick compare --backend ray`` and ``thick sweep``: every
(algo, seed, grid point) is one Tune trial. Needs the extra ``ray`` (``pip install
thick-toolkit[ray]``); nothing else in the toolkit imports Ray.

Driver (``run_trials``): starts Ray on this machine (all its cores) or, with ``address``, joins a
running cluster (``ray.init(address=...)``), and runs one ``tune.Tuner`` whose grid is the list
of trials, ``cpus_per_trial`` CPUs each (one torch thread per CPU). Tune keeps its experiment in
``<out>/ray/<name>`` (``RunConfig(storage_path=<out>/ray)``), so one folder holds the whole
comparison; ``<name>`` is a hash of the comparison's setup and its trials. The same command run
again after the driver died restores that experiment (``Tuner.restore(resume_errored=True)``):
finished trials are not rerun, the others continue from their newest complete checkpoint (also
one that the dying driver had not recorded yet: ``_Reporter.stored_checkpoint``). Each finished
trial's row goes to ``compare.json`` exactly as the local backend writes it. On a multi-node
cluster ``--out`` must lie on storage that every node sees (Tune's rule for ``storage_path``)
and every node needs the toolkit installed.

Trial (``trial``) reports through ``tune.report``:

- at every checkpoint: ``step``, ``wm/change_rate``, ``time/wall_s``, with a Tune checkpoint;
- at the end: ``eval/mean_return``, ``eval/success_rate`` (the local backend's deterministic
  evaluation), ``wm/change_rate``, ``time/wall_s`` (this attempt's wall time, training +
  evaluation), ``train_s`` (training time over all attempts, up to the checkpoint each resumed
  from), ``resumed_from_step`` (the step of the checkpoint this attempt restored, 0 if none),
  ``start_step`` (the restored agent's own step count) and ``row`` (the compare.json row).

``wm/change_rate``: the mean over the updates since the previous report (the previous value
when there were none) of the THICK world model's change rate (the fraction of steps whose
context changes, ``gatel0rd.change_rate``, the quantity that ``sparsity_scale: auto`` steers to
``target_change_rate``). NaN where there is none: flat agents (``dreamer``, ``planet``: no
context), ``ppo``, ``random``, or before the first update.

Checkpoints: a world-model trial trains in a ``runs.RunDir`` folder; every ``checkpoint_every``
env steps it writes the folder's consistent (agent, replay) pair (``runs.RunCheckpoint``) and
hands that pair (``run.json``, the agent zip, ``replay/``) to Tune as the trial's checkpoint.
When a trial fails (its worker killed, an exception), Tune restarts it up to ``max_failures``
times (``FailureConfig``); the restart copies the checkpoint into a fresh run folder and
``RunDir.restore`` continues from its step. A Tune checkpoint is a full copy of the replay
(cheap at the corridor's budgets, large at the paper's: raise ``checkpoint_every`` there).
PPO checkpoints its SB3 zip (a resumed PPO starts a fresh rollout); ``random`` trains nothing.

A trial that fails for good (more than ``max_failures`` times) is named in ``TrialsUnfinished``
with the first line of its error and its last good step: the highest step among its complete
checkpoints in Tune's storage (``_complete_state``), from which the same command run again
(Tune's restore, ``resume_errored=True``) continues it. The other trials finish and their rows
are recorded first.

Fault injection (for tests): with ``THICK_TUNE_KILL_ONCE=DIR`` in the driver's environment,
every trial that trains kills its own worker (SIGKILL) right after its first checkpoint, once
(a marker file per trial in DIR remembers it). With ``THICK_TUNE_KILL_IN_SAVE=DIR``, every
world-model trial kills its worker inside ``RunDir.save_checkpoint`` of its second checkpoint,
once: the replay's snapshot is written, the agent zip half (a temporary file), ``run.json``
not yet; the marker holds the step it died at.
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import re
import shutil
import signal
import sys
import tempfile
import time
from pathlib import Path

import torch
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from thick_envs.common import require

from thick_agents.atomic import atomic_path
from thick_agents.config import load_preset
from thick_agents.registry import algo_class
from thick_agents.runs import RunCheckpoint, RunDir
from thick_agents.trials import PPO_KWARGS, WORLD_MODEL_ALGOS, evaluate_model, result_row

KILL_ONCE_ENV = "THICK_TUNE_KILL_ONCE"
KILL_IN_SAVE_ENV = "THICK_TUNE_KILL_IN_SAVE"


class TrialsUnfinished(RuntimeError):
    """Some trials failed more often than allowed or were interrupted (Ctrl-C); the others'
    rows are in compare.json and the same command again resumes the unfinished ones."""


def import_tune():
    """``(ray, ray.tune)``, or an ImportError naming the extra to install."""
    return require("ray", "ray", "the ray backend (Ray Tune)"), require("ray.tune", "ray", "the ray backend (Ray Tune)")


def experiment_name(setup: dict, trials) -> str:
    """One name per (setup, trial list): the same command finds its experiment again."""
    text = json.dumps({"setup": setup, "trials": [list(t) for t in trials]}, sort_keys=True)
    return "thick-" + hashlib.sha1(text.encode()).hexdigest()[:10]


def trial_name(spec: dict) -> str:
    """``<algo>-s<seed>[-key=value...]``, file-name safe."""
    parts = [spec["algo"], f"s{spec['seed']}", *(f"{k}={v}" for k, v in spec["overrides"].items())]
    return re.sub(r"[^A-Za-z0-9_.=-]+", "_", "-".join(parts))[:120]


def _dirname(trial) -> str:  # Tune's trial_dirname_creator (module level: Tune pickles it)
    return f"{trial_name(json.loads(trial.config['trial']))}_{trial.trial_id}"


def run_trials(trials, setup: dict, out: Path, record, device: str = "auto", address: str | None = None,
               cpus_per_trial: int = 1, checkpoint_every: int | None = None, max_failures: int = 3,
               progress: bool = True) -> list[dict]:
    """Run ``trials`` ((algo, seed, grid point) tuples) as Tune trials of the comparison
    ``setup`` (compare.py's env, steps, episodes, preset, overrides) and pass each finished
    trial's row to ``record``. Returns one dict per finished trial: its ``row``, its final Tune
    ``metrics`` (module docstring) and ``path`` (the trial's folder in Tune's storage). Raises
    ``TrialsUnfinished`` naming the trials that failed more than ``max_failures`` times or were
    stopped (Ctrl-C), after the others' rows are recorded."""
    ray, tune = import_tune()
    if not isinstance(cpus_per_trial, int) or cpus_per_trial < 1:
        raise ValueError(f"cpus_per_trial must be an integer of at least 1, got {cpus_per_trial!r}")
    every = max(setup["steps"] // 4, 1) if checkpoint_every is None else checkpoint_every
    if not isinstance(every, int) or isinstance(every, bool) or every < 1:
        raise ValueError(f"checkpoint_every must be an integer of at least 1, got {checkpoint_every!r}")
    specs = [json.dumps({"algo": a, "seed": s, "overrides": p}, sort_keys=True) for a, s, p in trials]
    storage = (Path(out) / "ray").resolve()
    name = experiment_name(setup, trials)
    kill_once, kill_in_save = os.environ.get(KILL_ONCE_ENV), os.environ.get(KILL_IN_SAVE_ENV)
    config = {**setup, "device": device, "cpus_per_trial": cpus_per_trial, "checkpoint_every": every,
              "storage": str(storage / name),
              "kill_once": str(Path(kill_once).resolve()) if kill_once else None,
              "kill_in_save": str(Path(kill_in_save).resolve()) if kill_in_save else None,
              "trial": tune.grid_search(specs)}
    started_here = not ray.is_initialized()
    if started_here:
        # no --address: a fresh local instance ("local"), never one that `ray start` left behind (Ray's
        # own default would join that, or fail on a stale record of it); --address auto joins one
        ray.init(address=address or "local", include_dashboard=False, log_to_driver=progress)
    finished: list[dict] = []
    try:
        trainable = tune.with_resources(trial, {"cpu": cpus_per_trial})
        # Tune prints its tables to stdout: keep stdout for the command's own output (--json).
        with contextlib.redirect_stdout(sys.stderr):
            if tune.Tuner.can_restore(storage / name):
                tuner = tune.Tuner.restore(str(storage / name), trainable, resume_errored=True)
            else:
                tuner = tune.Tuner(
                    trainable, param_space=config,
                    tune_config=tune.TuneConfig(trial_dirname_creator=_dirname, trial_name_creator=_dirname),
                    run_config=tune.RunConfig(name=name, storage_path=str(storage), verbose=1 if progress else 0,
                                              failure_config=tune.FailureConfig(max_failures=max_failures),
                                              checkpoint_config=tune.CheckpointConfig(num_to_keep=2)))
            grid = tuner.fit()
        failed, unfinished = [], []
        for result in grid:
            row = (result.metrics or {}).get("row")
            if result.error is None and row is not None:
                record(row)
                finished.append({"row": row, "path": result.path,
                                 "metrics": {k: v for k, v in result.metrics.items() if k != "row"}})
            elif result.error is not None:   # one line each: Ray's own message runs to many
                spec = json.loads(result.config["trial"])
                first = (str(result.error).strip().splitlines() or [""])[0][:200]
                step = last_good_step(result.path)
                good = f"last good step {step}" if step is not None else "no complete checkpoint yet"
                failed.append(f"{trial_name(spec)} ({type(result.error).__name__}: {first}; {good})")
            else:  # stopped before its end (Ctrl-C)
                unfinished.append(trial_name(json.loads(result.config["trial"])))
        if failed or unfinished:
            what = [f"{len(failed)} failed after {max_failures} retries: {'; '.join(failed)}"] if failed else []
            what += [f"{len(unfinished)} stopped before the end: {', '.join(unfinished)}"] if unfinished else []
            raise TrialsUnfinished(f"{' and '.join(what)}; logs under {storage / name}; the same command again "
                                   f"resumes them from their last checkpoints")
    finally:
        if started_here:
            ray.shutdown()
    return finished


# ---- the trial (runs in a Ray worker) ----------------------------------------------------------
class _Reporter:
    """One trial attempt's link to Tune: restores the last checkpoint, reports metrics with new
    checkpoints (and, under ``THICK_TUNE_KILL_ONCE``, kills the worker after the first)."""

    def __init__(self, config: dict, spec: dict, work: Path):
        self.config, self.spec, self.work = config, spec, work
        self.start = time.perf_counter()
        self.prior_train_s = 0.0           # training time of earlier attempts, up to their checkpoint
        self.resumed_from = 0              # the step of the checkpoint this attempt restored
        self.start_step = 0                # the agent's own step count when this attempt began
        self.change_rates: list[float] = []
        self.last_change_rate = math.nan
        self.reports = 0                   # the checkpoints this attempt handed to Tune

    def restore_into(self, folder: Path) -> dict | None:
        """Copy the trial's newest checkpoint into ``folder``; its ``trial.json`` or None.

        Newest: the one Tune hands back (``tune.get_checkpoint()``), or a newer complete one in
        the trial's folder of the experiment: a driver killed just after a trial persisted a
        checkpoint never recorded it, and the restored experiment would otherwise start that
        trial from the one before (or from 0)."""
        from ray import tune

        stored = self.stored_checkpoint()
        checkpoint = tune.get_checkpoint()
        if stored is None and checkpoint is None:
            return None
        if stored is not None:
            shutil.copytree(stored, folder, dirs_exist_ok=True)
        else:
            with checkpoint.as_directory() as d:
                shutil.copytree(d, folder, dirs_exist_ok=True)  # a copy: the stored checkpoint stays as it is
        state = json.loads((folder / "trial.json").read_text())
        self.prior_train_s, self.resumed_from = float(state["train_s"]), int(state["step"])
        return state

    def stored_checkpoint(self) -> Path | None:
        """The complete checkpoint folder of this trial with the highest step in Tune's storage
        (a local or shared path only), or None: complete = its ``trial.json`` lists every file
        with its size, and they are all there."""
        from ray import tune

        storage = self.config.get("storage")
        if not storage or not Path(storage).is_dir():
            return None
        trial_dir = Path(storage) / f"{trial_name(self.spec)}_{tune.get_context().get_trial_id()}"
        best, best_step = None, -1
        for folder in trial_dir.glob("checkpoint_*"):
            state = _complete_state(folder)
            if state is not None and state["step"] > best_step:
                best, best_step = folder, state["step"]
        return best

    def train_s(self) -> float:
        return self.prior_train_s + time.perf_counter() - self.start

    def change_rate(self) -> float:
        """Mean ``wm/change_rate`` over the updates since the previous report (the previous
        report's value if there were none; NaN before any)."""
        rates, self.change_rates = self.change_rates, []
        if rates:
            self.last_change_rate = float(sum(rates) / len(rates))
        return self.last_change_rate

    def checkpoint(self, step: int, fill) -> None:
        """Report progress with a Tune checkpoint: ``fill(folder)`` puts the files in."""
        from ray import tune

        stage = self.work / f"stage-{step}"
        stage.mkdir(parents=True)
        fill(stage)
        files = {str(p.relative_to(stage)): p.stat().st_size for p in sorted(stage.rglob("*")) if p.is_file()}
        (stage / "trial.json").write_text(json.dumps({"step": int(step), "train_s": self.train_s(), **self.spec,
                                                      "files": files}))
        tune.report({"step": int(step), "wm/change_rate": self.change_rate(),
                     "time/wall_s": time.perf_counter() - self.start}, checkpoint=tune.Checkpoint.from_directory(stage))
        shutil.rmtree(stage, ignore_errors=True)  # Tune persisted its own copy during report
        self.reports += 1
        marker_dir = self.config.get("kill_once")
        if marker_dir:
            marker = Path(marker_dir) / trial_name(self.spec)
            if not marker.exists():
                marker.parent.mkdir(parents=True, exist_ok=True)
                marker.write_text(str(step))
                os.kill(os.getpid(), signal.SIGKILL)


def last_good_step(trial_dir) -> int | None:
    """The highest step among the complete checkpoints in a trial's folder (None if none)."""
    if not trial_dir or not Path(trial_dir).is_dir():
        return None
    steps = [state["step"] for state in map(_complete_state, Path(trial_dir).glob("checkpoint_*")) if state]
    return max(steps) if steps else None


def _complete_state(folder: Path) -> dict | None:
    """A checkpoint folder's ``trial.json`` if every file it lists is there at its size."""
    try:
        state = json.loads((folder / "trial.json").read_text())
        files = state["files"]
        ok = all((folder / name).is_file() and (folder / name).stat().st_size == size for name, size in files.items())
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None
    return state if ok else None


def _track_callback(base, reporter: _Reporter, fill, **kwargs):
    """An SB3 callback (subclass of ``base``) that collects ``wm/change_rate`` and reports a Tune
    checkpoint whenever ``base`` saves one (every ``save_freq`` calls)."""

    class TuneCheckpoint(base):
        _seen = 0  # how many wm/change_rate values were taken already

        def _on_training_start(self) -> None:
            self._seen = 0

        def _on_step(self) -> bool:
            metrics = getattr(self.model, "train_metrics", None) or {}
            rates = metrics.get("wm/change_rate", [])
            reporter.change_rates += rates[self._seen:]
            self._seen = len(rates)
            if self.n_calls % self.save_freq == 0:
                super()._on_step()
                reporter.checkpoint(self.num_timesteps, lambda stage: fill(self.model, stage))
            return True

    return TuneCheckpoint(**kwargs)


def _train_world_model(algo: str, seed: int, overrides: dict, config: dict, reporter: _Reporter):
    cls, env_id, preset, steps = algo_class(algo), config["env"], config["preset"], config["steps"]
    run = RunDir(reporter.work / "run")
    agent = None
    if reporter.restore_into(run.logdir):
        size = load_preset(preset, **overrides).image_size
        agent, _, _ = run.restore(cls, run.read_manifest(),
                                  lambda: make_vec_env(env_id, n_envs=1, seed=seed, env_kwargs={"image_size": size}),
                                  config["device"])
    resumed = agent is not None
    reporter.start_step = agent.num_timesteps if resumed else 0
    if agent is None:
        run.start({"algo": algo, "env_id": env_id, "preset": preset, "overrides": overrides, "seed": seed,
                   "steps": steps}, overwrite=True)
        agent = cls(env_id, preset=preset, seed=seed, device=config["device"], verbose=0, **overrides)  # = trials.train_one
        if config.get("dataset"):        # copied into the run's replay/, so a restored trial has it too
            agent.load_replay_buffer(config["dataset"], attach=False)
        agent.replay.attach(run.replay_dir)

    def fill(model, stage: Path) -> None:  # the pair RunCheckpoint just wrote: run.json, its zip, replay/
        manifest = run.read_manifest()
        shutil.copy2(run.manifest_path, stage / "run.json")
        (stage / Path(manifest["checkpoint"]["model"]).parent).mkdir(parents=True, exist_ok=True)
        shutil.copy2(run.logdir / manifest["checkpoint"]["model"], stage / manifest["checkpoint"]["model"])
        shutil.copytree(run.replay_dir, stage / "replay", ignore=shutil.ignore_patterns(".*"))

    callback = _track_callback(RunCheckpoint, reporter, fill, run=run, save_freq=config["checkpoint_every"],
                               name_prefix=algo)
    if config.get("kill_in_save"):
        _die_in_second_save(run, reporter, Path(config["kill_in_save"]) / trial_name(reporter.spec))
    # log_interval=0: no log dumps, so train_metrics keeps every update's wm/change_rate
    agent.learn(max(steps - agent.num_timesteps, 0), callback=callback, log_interval=0,
                reset_num_timesteps=not resumed)
    return agent, agent.cfg.data.image_size


def _die_in_second_save(run: RunDir, reporter: _Reporter, marker: Path) -> None:
    """Fault injection (``THICK_TUNE_KILL_IN_SAVE``): SIGKILL inside the save of the checkpoint
    after the first that Tune holds, once per trial (``marker``)."""
    if marker.exists():
        return
    save = run.save_checkpoint

    def save_then_die(agent, model_path):
        if reporter.reports == 0:
            return save(agent, model_path)
        marker.parent.mkdir(parents=True, exist_ok=True)
        marker.write_text(str(agent.num_timesteps))
        agent.replay.snapshot(agent.num_timesteps)           # (1) of RunDir.save_checkpoint
        with atomic_path(model_path) as tmp:                  # (2), cut short
            tmp.write_bytes(b"PK\x03\x04 half an agent")
            os.kill(os.getpid(), signal.SIGKILL)

    run.save_checkpoint = save_then_die


def _train_ppo(seed: int, config: dict, reporter: _Reporter):
    from stable_baselines3 import PPO

    env_id, steps = config["env"], config["steps"]
    folder = reporter.work / "ppo"
    if reporter.restore_into(folder):
        model = PPO.load(folder / "ppo.zip", env=make_vec_env(env_id, n_envs=1, seed=seed), device="cpu")
    else:
        model = PPO("CnnPolicy", env_id, seed=seed, device="cpu", verbose=0, **PPO_KWARGS)  # = trials.train_one

    class Every(BaseCallback):
        def __init__(self, save_freq: int):
            super().__init__()
            self.save_freq = save_freq

        def _on_step(self) -> bool:
            return True

    callback = _track_callback(Every, reporter, lambda m, stage: m.save(stage / "ppo.zip"),
                               save_freq=config["checkpoint_every"])
    resumed = reporter.resumed_from > 0
    reporter.start_step = model.num_timesteps
    model.learn(max(steps - model.num_timesteps, 0), callback=callback, reset_num_timesteps=not resumed)
    return model, None


def trial(config: dict) -> None:
    """One (algo, seed, grid point) of a comparison as a Tune trial (module docstring)."""
    from ray import tune

    spec = json.loads(config["trial"])
    algo, seed, point = spec["algo"], int(spec["seed"]), spec["overrides"]
    torch.set_num_threads(int(config["cpus_per_trial"]))
    work = Path(tempfile.mkdtemp(prefix="thick-trial-"))
    reporter = _Reporter(config, spec, work)
    try:
        if algo in WORLD_MODEL_ALGOS:
            model, size = _train_world_model(algo, seed, {**config["overrides"], **point}, config, reporter)
        elif algo == "ppo":
            model, size = _train_ppo(seed, config, reporter)
        else:  # random: nothing to train
            model, size = None, None
        train_s = reporter.train_s()
        result = evaluate_model(model, config["env"], config["episodes"], size, seed)
        row = result_row(algo, seed, point, train_s, result, model, config.get("dataset"))
        tune.report({"eval/mean_return": result["mean_return"], "eval/success_rate": result["success_rate"],
                     "wm/change_rate": reporter.change_rate(), "time/wall_s": time.perf_counter() - reporter.start,
                     "train_s": train_s, "step": int(getattr(model, "num_timesteps", 0) or 0),
                     "resumed_from_step": reporter.resumed_from, "start_step": reporter.start_step, "row": row})
    finally:
        shutil.rmtree(work, ignore_errors=True)
