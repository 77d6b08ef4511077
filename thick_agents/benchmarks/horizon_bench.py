"""``thick bench horizon``: does THICK Dreamer help on a long-horizon task? (paper Sec. 3.2, Fig. 7)

The paper's MiniHack comparison at a CPU budget. For every task and seed one scripted dataset is
collected: the contexts benchmark's mix (``thick bench contexts``: noise 0.2, the detour in half
the episodes), ``dataset_steps`` env steps. Every world-model agent of that seed starts its
replay with it (the paper's PinPad protocol, ``thick train --dataset``) and then learns online for
``steps`` env steps; PPO learns from the env alone (it is on-policy and cannot use the dataset) for
the same env steps (with ``ppo_factor``: the series' rule below). Each (task, algorithm, seed) is one ``thick train`` run folder under
``out/<task>/<algo>/seed<S>`` with its learning curve (``evaluations.npz``, deterministic, every
``eval_every`` env steps, ``eval_episodes`` episodes); a run that was stopped resumes from its
checkpoint when the command is run again, and a finished one is read back, not trained again.
After training, each agent is scored once on ``episodes`` fresh episodes (seeds 10 000 + k, the
same for every agent): its ``success_rate`` is the run's score; ``sampled_success_rate`` is the
same episodes with the policy's actions sampled, as it learns (graded where the task has one start
state, as KeyCorridor has). A finished run read back without a key added since gets it from its
``model.zip``.

Output (``out/horizon.json``, and the command's ``--json``): ``{"results": [{"env", "algo", "seeds",
"seed_ids", "success_mean", "success_se", "sampled_success_mean", "sampled_success_se", "iqm", "iqm_ci95", "return_mean", "env_steps", "train_s",
"shortest_solution"[, "ppo_budget"]}, ...], "probability_of_improvement": {env: {"thick-dreamer>dreamer":
{"p", "ci95"}}}, "runs": [...], "curves": {env: png}, "figure", "figure_points", "mechanism",
"budget_search", "setup": {...}}``; ``seeds`` is the number of runs, ``seed_ids`` which.
``iqm`` is the interquartile mean of the runs' success rates with its 95 % stratified-bootstrap
interval (rliable; null without the ``stats`` extra).
``out/<task>_curve.png``: success over env steps, mean ± s.e. over seeds, one line per algorithm.
``ppo:features`` and ``ppo:subgoals`` (not in the default list): the same PPO on ``ThickFeatures`` /
``ThickSubgoals`` observations (``thick_agents.sb3.wrappers``) of a world model trained offline
(``thick train-world-model``, ``wm_updates`` updates) on that seed's ``wm_dataset`` (default the zero-shot
bench's scripted+sticky-random mix of ``dataset_steps``; ``scripted``: the agents' dataset), once per task and
seed under ``out/<task>/world_models/seed<S>`` (resumed, reused); ``subgoal_bonus``,
``mcts_simulations``, ``require_progress`` and ``subgoal_reward`` are ``ThickSubgoals``' options (a run folder keeps
the options it was started with: give another ``out`` for other ones). PPO itself still learns from the env alone.
Each world-model run's row carries ``diagnosis`` (``learning_diagnosis``): on the dataset's solved
episodes, the actor's probability of the next scripted action and the critic's value by steps to
the goal, and the imagined reward per step against the dataset's; THICK Dreamer's also V^long and
the % of key pickups with a context change within ±1 step (``pickup``); and whether the world
model imagines the goal's reward without the PICKUP (``pickup_attribution``). Each PPO row carries
``action_profile`` (``policy_profile``): its policy's entropy and action shares on its own sampled
episodes. ``diagnosis_trace`` is the
same at every curve point (``eval_every``), so it shows when the values and contexts form.

The KeyCorridor series (``series()``, ``thick bench horizon --series``): the tasks
:data:`SERIES` (N = 2, 4, 6, 8: 8 to 20 steps, across DreamerV2's 15-step imagination),
DreamerV2, THICK Dreamer and PPO, :data:`SERIES_STEPS` online env steps (the budget DreamerV2 needs
at N = 2), :data:`SERIES_OVERRIDES` under the caller's overrides, PPO's budget ``ppo_factor`` = 50: min(50 x the world-model
agents' env steps, DreamerV2's wall-clock seconds on the same task and seed), whichever comes first
(:func:`ppo_budget`; ``ppo_budget`` in every PPO row says which it got). Every row and result
carries ``shortest_solution`` (None for a task without a known one); with several tasks of known
shortest solution, ``figure`` is ``out/horizon_series.png``: final success against the shortest
solution per algorithm, mean ± s.e. over seeds (its points in ``figure_points``). ``mechanism``:
per task and world-model algorithm, the diagnosis at :data:`MECHANISM_STEPS` steps to go, mean
over seeds, at the end and per curve point. ``budget_search``: per task and algorithm the first
curve point at which the success (mean over seeds, and every seed) reaches ``budget_threshold``
(0.8): one run at a long ``steps`` gives the smallest budget to within ``eval_every``.
"""
from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np

from thick_agents.atomic import atomic_path, save_figure, write_json
from thick_agents.benchmarks.zero_shot_bench import MIX_NAME, shortest_solution

DEFAULT_ENVS = ("thick/KeyRoom-Fixed-S5-v0", "thick/EscapeRoom-v0")
ALGOS = ("thick-dreamer", "dreamer", "director", "ppo")
ENV_ONLY = ("ppo",)                 # learn from the env alone: the dataset is not theirs to use
WRAPPED = ("ppo:features", "ppo:subgoals")   # PPO on a world model trained offline on the dataset
DATASET_NOISE = 0.2                 # the contexts benchmark's scripted mix
DATASET_DETOUR_FRACTION = 0.5
SERIES = tuple(f"thick/KeyCorridor-L{n}-v0" for n in (2, 4, 6, 8))   # 8, 12, 16, 20 steps
SERIES_ALGOS = ("dreamer", "thick-dreamer", "ppo")
PPO_FACTOR = 50                     # the series: PPO's env steps are at most 50 x the world-model agents'
PPO_TIMED_BY = "dreamer"            # ... and its seconds at most this algorithm's on the same task and seed
MECHANISM_STEPS = (1, 5, 10, 15)    # steps to the goal: inside and past DreamerV2's 15-step imagination
BUDGET_THRESHOLD = 0.8
# The series' budget: DreamerV2 (MINIHACK_CPU_RECIPE) reached success 0.8 at N = 2 on all 3 seeds first at
# 3000 online env steps and held it at every curve point from 4000 on (seed 0 fell back to 0 at 3500;
# docs/results/horizon-series.md).
SERIES_STEPS = 4000
# Preset fields the series sets under the caller's overrides (which win), for THICK Dreamer's contexts:
# at target_change_rate 0.1 the corridors' contexts marked the key coming into view, not the PICKUP,
# from N = 4 on; at 0.2 the PICKUP too at N = 4 (the zero-shot series, docs/results/zero-shot.md).
# DreamerV2's flat RSSM has no contexts: the field leaves it as it is.
SERIES_OVERRIDES = {"target_change_rate": 0.2}


def ppo_budget(steps: int, factor: int | None = None, timed_s: float | None = None) -> dict:
    """PPO's budget next to world-model agents that learn ``steps`` env steps: with ``factor``
    None the same env steps, no time limit (the protocol before the series); else at most
    ``factor * steps`` env steps and at most ``timed_s`` seconds of training (DreamerV2's on the
    same task and seed), whichever comes first."""
    if factor is None:
        return {"rule": "equal env steps", "factor": 1, "max_steps": int(steps), "max_seconds": None}
    if timed_s is None:
        raise ValueError(f"a PPO budget of {factor} x the env steps needs {PPO_TIMED_BY}'s seconds")
    return {"rule": f"min({factor} x env steps, {PPO_TIMED_BY}'s train_s)", "factor": int(factor),
            "max_steps": int(factor * steps), "max_seconds": round(float(timed_s), 1)}


def ppo_limited_by(budget: dict, env_steps: int) -> str:
    """Which limit of ``budget`` stopped a PPO run that learnt ``env_steps``: ``steps`` when it got
    them all, else ``time``."""
    return "steps" if env_steps >= budget["max_steps"] else "time"


def dataset_for(env_id: str, seed: int, steps: int, out: Path, image_size: int, progress: bool = False) -> Path:
    """The scripted dataset of ``env_id`` and ``seed`` under ``out/<task>/datasets/seed<S>``
    (collected once, then reused)."""
    from thick_agents.data.datasets import collect_dataset

    folder = out / _slug(env_id) / "datasets" / f"seed{seed}"
    if not (folder / "dataset.json").exists():
        collect_dataset(env_id, steps, folder, "scripted", image_size=image_size, seed=seed, progress=progress,
                        noise=DATASET_NOISE, detour_fraction=DATASET_DETOUR_FRACTION)
    return folder


WM_DATASETS = (MIX_NAME, "scripted")   # the wrapped PPO's world model learns from one of these


def check_wm_dataset(kind: str) -> None:
    if kind not in WM_DATASETS:
        raise ValueError(f"wm_dataset={kind!r}: choose one of {', '.join(WM_DATASETS)}")


def wm_dataset_for(env_id: str, seed: int, steps: int, out: Path, image_size: int, kind: str, scripted: Path,
                   progress: bool = False) -> Path:
    """The dataset that ``ppo:features`` / ``ppo:subgoals``' world model learns from: ``scripted``,
    the agents' own (``scripted``, the path); ``scripted+sticky-random``, the zero-shot bench's mix
    (``zero_shot_bench.collect_mix``: failed PICKUPs and APPLYs are common) of ``steps`` env steps
    under ``out/<task>/wm_datasets/seed<S>`` (collected once, then reused)."""
    check_wm_dataset(kind)
    if kind == "scripted":
        return scripted
    from thick_agents.benchmarks.zero_shot_bench import collect_mix

    folder = out / _slug(env_id) / "wm_datasets" / f"seed{seed}"
    if not (folder / "mix.json").exists():
        if folder.exists():                  # stopped half-way: collect it again whole
            import shutil

            shutil.rmtree(folder)
        collect_mix(env_id, steps, folder, image_size, seed, progress)
    return folder


def world_model_for(env_id: str, seed: int, dataset: Path, out: Path, preset: str, overrides: dict, updates: int,
                    progress: bool = False) -> Path:
    """The world model of ``env_id`` and ``seed``, trained offline on ``dataset`` for ``updates``
    updates under ``out/<task>/world_models/seed<S>`` (resumed if stopped, reused when done)."""
    from thick_agents.train_world_model import train_world_model

    logdir = out / _slug(env_id) / "world_models" / f"seed{seed}"
    train_world_model(env_id, preset, updates, str(logdir), dataset=str(dataset), seed=seed, device="cpu",
                      overrides=overrides, progress=progress)
    return logdir / "world_model.pt"


def _slug(env_id: str) -> str:
    return env_id.replace("/", "_")


def run_cell(cell: dict) -> dict:
    """Train (or resume, or read back) one (task, algorithm, seed) run and score it; returns its
    row. ``cell``: ``env``, ``algo``, ``seed``, ``steps``, ``logdir``, ``dataset`` (None for the
    env-only algorithms), ``preset``, ``overrides``, ``eval_every``, ``eval_episodes``,
    ``episodes``, ``device``, ``threads``; PPO's ``ppo_budget`` (:func:`ppo_budget`; default the
    same env steps)."""
    import torch

    if cell.get("threads"):
        torch.set_num_threads(cell["threads"])
    logdir = Path(cell["logdir"])
    done = logdir / "cell.json"
    if done.exists():
        row = json.loads(done.read_text())
        if _complete(row, cell, logdir):
            write_json(done, row, indent=1)
        return row
    timing = logdir / "train_seconds.json"
    before = json.loads(timing.read_text())["seconds"] if timing.exists() else 0.0
    tic = time.perf_counter()
    if cell["algo"] in ENV_ONLY + WRAPPED:
        model, train_s = _train_ppo(cell, logdir, before)   # seconds of earlier processes included
        image_size = None
    else:
        model, image_size = _train_world_model_agent(cell, logdir)
        train_s = before + time.perf_counter() - tic
    write_json(timing, {"seconds": train_s})
    from thick_agents.trials import evaluate_model

    final = evaluate_model(model, cell["env"], cell["episodes"], image_size, cell["seed"])
    row = {"env": cell["env"], "algo": cell["algo"], "seed": cell["seed"], "env_steps": int(model.num_timesteps),
           "train_s": round(train_s, 1), "success_rate": final["success_rate"], "mean_return": final["mean_return"],
           **sampled_score(model, cell, image_size),
           "dataset_steps": int(getattr(model, "dataset_steps", 0) or 0), "curve": read_curve(logdir),
           "shortest_solution": shortest_solution(cell["env"])}
    if cell["algo"] in ENV_ONLY + WRAPPED:
        from thick_agents.benchmarks.policy_profile import action_profile

        row["action_profile"] = action_profile(model, cell["env"])
    if cell["algo"] in ENV_ONLY:
        budget = cell.get("ppo_budget") or ppo_budget(cell["steps"])
        row["ppo_budget"] = {**budget, "limited_by": ppo_limited_by(budget, row["env_steps"])}
    if cell["dataset"] is not None:
        from thick_agents.benchmarks.learning_diagnosis import diagnose

        row["diagnosis"] = diagnose(model, cell["dataset"])
        row["diagnosis_trace"] = read_trace(logdir)
    write_json(done, row, indent=1)
    return row


def sampled_score(model, cell: dict, image_size: int | None) -> dict:
    """``sampled_success_rate`` / ``sampled_mean_return``: the final episodes again with the
    policy's actions sampled, as it acts while learning. A task with one start state (KeyCorridor)
    makes the deterministic score 0 or 1 for the run; this one is graded."""
    from thick_agents.trials import evaluate_model

    r = evaluate_model(model, cell["env"], cell["episodes"], image_size, cell["seed"], deterministic=False)
    return {"sampled_success_rate": r["success_rate"], "sampled_mean_return": r["mean_return"]}


def _complete(row: dict, cell: dict, logdir: Path) -> bool:
    """A finished run's row written before a key existed gets it from the run's ``model.zip``:
    :func:`sampled_score`, the diagnosis' ``p_pickup`` and ``pickup_attribution``, a PPO row's
    ``action_profile`` (a wrapped PPO's with the wrapper's counts). True where it changed."""
    missing_score = "sampled_success_rate" not in row
    missing_diagnosis = bool(row.get("diagnosis")) and not {"pickup_attribution", "p_pickup"} <= set(row["diagnosis"])
    missing_profile = (cell["algo"] in ENV_ONLY + WRAPPED and "action_profile" not in row
                       or cell["algo"] in WRAPPED and "thick" not in row.get("action_profile", {}))
    path = logdir / "model.zip"
    if not (missing_score or missing_diagnosis or missing_profile) or not path.exists():
        return False
    if cell["algo"] in ENV_ONLY + WRAPPED:
        from stable_baselines3 import PPO

        model, image_size = PPO.load(path, device="cpu"), None
    else:
        from thick_agents.train import load_agent

        model = load_agent(path, device=cell["device"])
        image_size = model.cfg.data.image_size
    if missing_score:
        row.update(sampled_score(model, cell, image_size))
    if missing_diagnosis:
        from thick_agents.benchmarks.learning_diagnosis import diagnose

        row["diagnosis"] = diagnose(model, cell["dataset"])
    if missing_profile:
        from thick_agents.benchmarks.policy_profile import action_profile

        row["action_profile"] = action_profile(model, cell["env"])
    return True


def _train_world_model_agent(cell: dict, logdir: Path):
    from thick_agents.train import train_agent

    resume = (logdir / "run.json").exists()
    trace = diagnosis_trace(cell["dataset"], logdir, cell["eval_every"])
    result = train_agent(cell["algo"], cell["env"], cell["preset"], cell["steps"], cell["seed"], str(logdir),
                         cell["device"], cell["overrides"], 1, cell["eval_every"], cell["eval_episodes"],
                         max(cell["eval_every"], cell["steps"] // 4), resume, progress_bar=False, verbose=0,
                         dataset=cell["dataset"],   # a resumed run's replay holds it; one stopped before its
                         callbacks=[trace])         # first checkpoint starts again and reads it
    if result["interrupted"]:
        raise KeyboardInterrupt
    agent = result["agent"]
    return agent, agent.cfg.data.image_size


TRACE_FILE = "diagnosis_trace.json"


def diagnosis_trace(dataset, logdir: Path, every: int):
    """An SB3 callback: :func:`learning_diagnosis.diagnose` on ``dataset`` every ``every`` env
    steps (the curve's points), kept in ``logdir/diagnosis_trace.json`` as ``[{"env_steps",
    **diagnosis}]``; a resumed run keeps the points up to its checkpoint. It draws on a copy of
    torch's random state, so the run learns what it would without it."""
    import torch
    from stable_baselines3.common.callbacks import BaseCallback

    from thick_agents.benchmarks.learning_diagnosis import diagnose

    class DiagnosisTrace(BaseCallback):
        def _on_training_start(self) -> None:
            start = self.model.num_timesteps
            self.points = [p for p in read_trace(logdir) if p["env_steps"] <= start]

        def _on_step(self) -> bool:
            if self.model.num_timesteps % every == 0:
                with torch.random.fork_rng(devices=[]):
                    diag = diagnose(self.model, dataset)
                if diag is not None:
                    self.points.append({"env_steps": int(self.model.num_timesteps), **diag})
                    write_json(Path(logdir) / TRACE_FILE, self.points)
            return True

    return DiagnosisTrace()


def read_trace(logdir: Path) -> list[dict]:
    """A run's :func:`diagnosis_trace` (``[]`` where there is none)."""
    path = Path(logdir) / TRACE_FILE
    return json.loads(path.read_text()) if path.exists() else []


def _stop_after(seconds: float):
    """An SB3 callback that ends ``learn`` once ``seconds`` of it have passed."""
    from stable_baselines3.common.callbacks import BaseCallback

    class StopAfter(BaseCallback):
        def _on_training_start(self) -> None:
            self.t0 = time.perf_counter()

        def _on_step(self) -> bool:
            return time.perf_counter() - self.t0 < seconds

    return StopAfter()


def _train_ppo(cell: dict, logdir: Path, seconds_before: float = 0.0):
    """SB3 PPO on the env alone (``thick_agents.trials``' settings), its learning curve recorded
    by the same evaluation callback as the world-model agents', for ``cell["ppo_budget"]``'s env
    steps and seconds (default: ``cell["steps"]``, no time limit; ``seconds_before``: the run's
    training seconds in earlier processes). ``ppo:features`` / ``ppo:subgoals``: on the wrapped
    observations of ``cell["world_model"]``, evaluated on the same wrapper (Monitor inside: the
    env's own returns). A checkpoint at every curve point (``thick_agents.sb3.ppo_checkpoint``)
    lets a stopped run go on from its last one; the finished run's ``model.zip`` replaces it, so a
    run stopped after its training (while being scored) is loaded from there, not trained again.
    Returns ``(model, training seconds of the run)``."""
    import gymnasium as gym
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import CallbackList
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv, VecTransposeImage

    import thick_envs  # noqa: F401
    from thick_agents.runs import ResumableEvalCallback
    from thick_agents.sb3 import ppo_checkpoint

    trained = logdir / "model.zip"
    if trained.exists() and ppo_checkpoint.checkpoint_info(logdir) is None:      # trained; the scoring was cut
        return PPO.load(trained, device="cpu"), seconds_before
    from thick_agents.trials import PPO_KWARGS, new_wrapped_ppo, wrapped_ppo_env

    logdir.mkdir(parents=True, exist_ok=True)
    seed = cell["seed"]
    if cell["algo"] in WRAPPED:
        wrapper = {"model": cell["world_model"], "subgoal_bonus": cell.get("subgoal_bonus"),
                   "simulations": cell.get("mcts_simulations"), "require_progress": cell.get("require_progress"),
                   "subgoal_reward": cell.get("subgoal_reward")}
        eval_env = wrapped_ppo_env(cell["algo"], cell["env"], wrapper)
        venv = lambda: wrapped_ppo_env(cell["algo"], cell["env"], wrapper, seed)  # noqa: E731
        fresh = lambda: new_wrapped_ppo(cell["algo"], cell["env"], seed, wrapper)  # noqa: E731
    else:
        eval_env = VecTransposeImage(DummyVecEnv([lambda: Monitor(gym.make(cell["env"]))]))   # as PPO wraps its own
        venv = lambda: make_vec_env(cell["env"], n_envs=1, seed=seed)  # noqa: E731
        fresh = lambda: PPO("CnnPolicy", cell["env"], seed=seed, device="cpu", verbose=0, **PPO_KWARGS)  # noqa: E731
    info = ppo_checkpoint.checkpoint_info(logdir)
    if info is None:
        model, info = fresh(), {"num_timesteps": 0, "seconds": seconds_before}
    else:
        model = ppo_checkpoint.resume(PPO, logdir, venv(), seed)
    info["num_timesteps"] = int(model.num_timesteps)   # the model's own count (its record may lag a stop)
    callback = ResumableEvalCallback(eval_env, logdir, history_upto=info["num_timesteps"],
                                     n_eval_episodes=cell["eval_episodes"], eval_freq=cell["eval_every"],
                                     deterministic=True, verbose=0)
    checkpoint = ppo_checkpoint.Checkpoint(logdir, cell["eval_every"], seconds_before=info["seconds"])
    budget = cell.get("ppo_budget") or ppo_budget(cell["steps"])
    callbacks = [callback, checkpoint]
    if budget["max_seconds"] is not None:
        callbacks.append(_stop_after(budget["max_seconds"] - info["seconds"]))
    remaining = budget["max_steps"] - info["num_timesteps"]
    if remaining > 0:
        model.learn(remaining, callback=CallbackList(callbacks), reset_num_timesteps=not info["num_timesteps"])
    eval_env.close()
    with atomic_path(logdir / "model.zip") as tmp:
        model.save(tmp)
    ppo_checkpoint.remove(logdir)
    return model, (checkpoint.seconds() if remaining > 0 else info["seconds"])


def read_curve(logdir: Path) -> dict:
    """``{"env_steps": [...], "success": [...], "return": [...]}`` of a run's ``evaluations.npz``."""
    path = Path(logdir) / "evaluations.npz"
    if not path.exists():
        return {"env_steps": [], "success": [], "return": []}
    with np.load(path) as data:
        success = data["successes"].mean(1).tolist() if "successes" in data.files else []
        return {"env_steps": data["timesteps"].astype(int).tolist(), "success": success,
                "return": data["results"].mean(1).tolist()}


def summarise(rows: list[dict]) -> tuple[list[dict], dict]:
    """Per (task, algorithm): mean ± s.e. of the runs' success rates, their IQM with its 95 % CI,
    the task's ``shortest_solution``, for PPO its ``ppo_budget`` (``max_seconds`` and
    ``limited_by`` per seed), and per task P(THICK Dreamer > DreamerV2) on the runs' success rates."""
    from thick_agents import stats
    from thick_agents.evaluate import stderr

    results, poi = [], {}
    for env in dict.fromkeys(r["env"] for r in rows):
        mine = [r for r in rows if r["env"] == env]
        scores = stats.score_matrices(mine, "success_rate")
        iqm = stats.iqm_intervals(scores) if stats.available() else {}
        for algo in scores:
            runs = [r for r in mine if r["algo"] == algo]
            succ = [r["success_rate"] for r in runs]
            results.append({"env": env, "algo": algo, "seeds": len(runs), "seed_ids": [r["seed"] for r in runs],
                            "success_mean": float(np.mean(succ)), "success_se": stderr(succ),
                            **_sampled_summary(runs),
                            **iqm.get(algo, {"iqm": None, "iqm_ci95": None}),
                            "return_mean": float(np.mean([r["mean_return"] for r in runs])),
                            "env_steps": int(np.mean([r["env_steps"] for r in runs])),
                            "train_s": round(float(np.mean([r["train_s"] for r in runs])), 1),
                            "shortest_solution": runs[0].get("shortest_solution")})
            if all("ppo_budget" in r for r in runs):
                b = runs[0]["ppo_budget"]
                results[-1]["ppo_budget"] = {"rule": b["rule"], "factor": b["factor"], "max_steps": b["max_steps"],
                                             "max_seconds": [r["ppo_budget"]["max_seconds"] for r in runs],
                                             "limited_by": [r["ppo_budget"]["limited_by"] for r in runs]}
        if stats.available() and {"thick-dreamer", "dreamer"} <= set(scores):
            poi[env] = stats.improvement_probabilities(scores, pairs=[("thick-dreamer", "dreamer")])
    return results, poi


def _sampled_summary(runs: list[dict]) -> dict:
    """Mean ± s.e. of the runs' ``sampled_success_rate`` (None where a run has none)."""
    from thick_agents.evaluate import stderr

    sampled = [r.get("sampled_success_rate") for r in runs]
    if any(x is None for x in sampled):
        return {"sampled_success_mean": None, "sampled_success_se": None}
    return {"sampled_success_mean": float(np.mean(sampled)), "sampled_success_se": stderr(sampled)}


def plot_curves(rows: list[dict], env: str, out: Path) -> Path:
    """Success over env steps, mean ± s.e. over the seeds, one line per algorithm."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from thick_agents.evaluate import stderr

    fig, ax = plt.subplots(figsize=(5.5, 3.4), dpi=100)
    for algo in dict.fromkeys(r["algo"] for r in rows if r["env"] == env):
        curves = [r["curve"] for r in rows if r["env"] == env and r["algo"] == algo and r["curve"]["success"]]
        if not curves:
            continue
        n = min(len(c["success"]) for c in curves)
        x = np.asarray(curves[0]["env_steps"][:n])
        ys = np.asarray([c["success"][:n] for c in curves])
        mean = ys.mean(0)
        se = np.asarray([stderr(col) for col in ys.T])
        ax.plot(x, mean, marker="o", ms=3, label=f"{algo} ({len(curves)} seeds)")
        ax.fill_between(x, mean - se, mean + se, alpha=0.2)
    ax.set_xlabel("env steps (online)")
    ax.set_ylabel("success (deterministic), mean ± s.e.")
    ax.set_ylim(-0.02, 1.02)
    ax.set_title(env, fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, out)
    plt.close(fig)
    return out


ATTRIBUTION_KEYS = ("imagined_with", "imagined_without", "true_with", "true_without")


def mechanism(rows: list[dict], steps_to_go=MECHANISM_STEPS) -> dict:
    """Per task and world-model algorithm, mean over seeds (None where no seed has a value): the
    actor's ``p_scripted``, the critic's ``value`` and THICK Dreamer's ``v_long`` at ``steps_to_go``
    steps before the goal, the % of key pickups with a context change within ±1 step with its
    chance level, and the world model's ``pickup_attribution`` (imagined and true reward with and
    without the PICKUP), at the end (``final``) and at every curve point (``trace``)."""
    def point(diags: list[dict]) -> dict:
        mean = lambda xs: round(float(np.mean(xs)), 4) if xs else None  # noqa: E731
        out = {}
        for key in ("p_scripted", "value", "v_long"):
            out[key] = {str(k): mean([d["on_path"][str(k)][key] for d in diags
                                      if d["on_path"][str(k)].get(key) is not None]) for k in steps_to_go}
        pickups = [d["pickup"] for d in diags if d.get("pickup")]
        out["pickup_change_pct"] = mean([p["change_pct"] for p in pickups])
        out["pickup_chance_pct"] = mean([p["chance_pct"] for p in pickups])
        out["p_pickup"] = mean([d["p_pickup"] for d in diags if d.get("p_pickup") is not None])
        attributions = [d["pickup_attribution"] for d in diags if d.get("pickup_attribution")]
        out["pickup_attribution"] = ({k: mean([a[k] for a in attributions]) for k in ATTRIBUTION_KEYS}
                                     if attributions else None)
        return out

    result: dict = {}
    for r in rows:
        if r.get("diagnosis"):
            result.setdefault(r["env"], {}).setdefault(r["algo"], []).append(r)
    for env, by_algo in result.items():
        for algo, runs in by_algo.items():
            steps = sorted({p["env_steps"] for r in runs for p in r.get("diagnosis_trace", [])})
            trace = [{"env_steps": s, "seeds": len(ds), **point(ds)}
                     for s in steps if (ds := [p for r in runs for p in r["diagnosis_trace"] if p["env_steps"] == s])]
            by_algo[algo] = {"seeds": len(runs), "final": point([r["diagnosis"] for r in runs]), "trace": trace}
    return result


def budget_search(rows: list[dict], threshold: float = BUDGET_THRESHOLD) -> dict:
    """Per task and algorithm, from the runs' learning curves (their common points): the first
    ``env_steps`` at which the success, mean over seeds, reaches ``threshold`` (``first_mean``),
    and at which every seed's does (``first_every_seed``); None where none does."""
    out: dict = {}
    for env in dict.fromkeys(r["env"] for r in rows):
        for algo in dict.fromkeys(r["algo"] for r in rows if r["env"] == env):
            curves = [r["curve"] for r in rows if r["env"] == env and r["algo"] == algo and r["curve"]["success"]]
            n = min((len(c["success"]) for c in curves), default=0)
            x = curves[0]["env_steps"][:n] if curves else []
            ys = np.asarray([c["success"][:n] for c in curves]).reshape(len(curves), n)
            first = lambda ok: next((int(s) for s, hit in zip(x, ok) if hit), None)  # noqa: E731
            out.setdefault(env, {})[algo] = {"threshold": threshold, "seeds": len(curves),
                                             "first_mean": first(ys.mean(0) >= threshold) if n else None,
                                             "first_every_seed": first(ys.min(0) >= threshold) if n else None}
    return out


def plot_series(results: list[dict], out: Path, horizon: int | None = None) -> tuple[Path | None, dict]:
    """Final success against the shortest solution, mean ± s.e. over seeds, one line per algorithm,
    the imagination ``horizon`` as a line; drawn with two tasks or more of known shortest
    solution (else None). Also returns the points, ``{algo: [[shortest_solution, mean, se], ...]}``."""
    known = [r for r in results if r.get("shortest_solution") is not None]
    points: dict[str, list[list[float]]] = {}
    for r in sorted(known, key=lambda r: r["shortest_solution"]):
        points.setdefault(r["algo"], []).append([r["shortest_solution"], r["success_mean"], r["success_se"]])
    if len({r["env"] for r in known}) < 2:
        return None, points
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 3.4), dpi=100)
    for i, (algo, pts) in enumerate(points.items()):
        x, mean, se = (np.asarray(c, float) for c in zip(*pts, strict=True))
        seeds = max(r["seeds"] for r in known if r["algo"] == algo)
        dodge = 0.15 * (i - (len(points) - 1) / 2)       # equal scores stay visible side by side
        ax.errorbar(x + dodge, mean, yerr=se, marker="o", ms=4, capsize=3, label=f"{algo} ({seeds} seeds)")
    if horizon:
        ax.axvline(horizon, color="grey", ls="--", lw=1, label=f"imagination horizon ({horizon})")
    ax.set_xlabel("shortest solution (steps; algorithms drawn 0.15 apart)")
    ax.set_ylabel("final success, mean ± s.e.")
    ax.set_ylim(-0.02, 1.02)
    ax.legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, out)
    plt.close(fig)
    return out, points


def bench(env_ids=DEFAULT_ENVS, algos=ALGOS, steps: int = 10_000, seeds: int = 3, dataset_steps: int = 3000,
          eval_every: int = 1000, eval_episodes: int = 10, episodes: int = 20, preset: str = "cpu-small",
          overrides: dict | None = None, out: str = "runs/horizon", device: str = "cpu", workers: int | None = None,
          progress: bool = True, recipe: bool = True, ppo_factor: int | None = None,
          budget_threshold: float = BUDGET_THRESHOLD, wm_updates: int = 2000, subgoal_bonus: float = 0.1,
          mcts_simulations: int | None = None, wm_dataset: str = WM_DATASETS[0],
          require_progress: bool = False, subgoal_reward: str = "reach") -> dict:
    """Train and score every (task, algorithm, seed) (module docstring). The world-model agents
    use ``preset`` with :data:`thick_agents.config.MINIHACK_CPU_RECIPE` (``recipe=False``: without
    it) and ``overrides`` over both.
    ``workers``: runs at once, one process and one thread each (default: one per core).
    ``ppo_factor``: PPO's budget (:func:`ppo_budget`); None, the same env steps as the others; a
    number needs DreamerV2 among ``algos``, whose runs then go first (``ppo:features`` /
    ``ppo:subgoals`` keep the same env steps as the others).
    ``wm_updates``, ``subgoal_bonus``, ``mcts_simulations``, ``require_progress``, ``subgoal_reward``: ``ppo:features`` / ``ppo:subgoals``'
    (module docstring); ``wm_dataset``: what their world model learns from (:func:`wm_dataset_for`)."""
    from thick_agents.config import MINIHACK_CPU_RECIPE, load_preset
    from thick_agents.registry import algo_names
    from thick_envs import check_env_id

    known = (*algo_names("dreamer"), *ENV_ONLY, *WRAPPED)
    bad = sorted(set(algos) - set(known))
    if bad:
        raise ValueError(f"algos: unknown {bad}; choose from {', '.join(known)}")
    for env_id in env_ids:
        check_env_id(env_id)
    if ppo_factor is not None and "ppo" in algos and PPO_TIMED_BY not in algos:
        raise ValueError(f"ppo_factor={ppo_factor}: PPO's time limit is {PPO_TIMED_BY}'s seconds; add {PPO_TIMED_BY} "
                         f"to the algorithms")
    overrides = {**(MINIHACK_CPU_RECIPE if recipe else {}), **(overrides or {})}
    image_size = load_preset(preset, **overrides).image_size
    out = Path(out)
    setup = {"envs": list(env_ids), "algos": list(algos), "steps": steps, "seeds": seeds,
             "dataset_steps": dataset_steps, "dataset": {"explorer": "scripted", "noise": DATASET_NOISE,
                                                          "detour_fraction": DATASET_DETOUR_FRACTION},
             "eval_every": eval_every, "eval_episodes": eval_episodes, "episodes": episodes, "preset": preset,
             "overrides": overrides, "env_only": [a for a in algos if a in ENV_ONLY],
             "ppo_factor": ppo_factor, "ppo_budget": ppo_budget(steps, ppo_factor, timed_s=0.0)["rule"],
             "imag_horizon": load_preset(preset, **overrides).imag_horizon, "budget_threshold": budget_threshold}
    if set(algos) & set(WRAPPED):
        check_wm_dataset(wm_dataset)
        from thick_agents.sb3.wrappers import SUBGOAL_REWARDS
        if subgoal_reward not in SUBGOAL_REWARDS:
            raise ValueError(f"subgoal_reward: {subgoal_reward!r}; choose from {', '.join(SUBGOAL_REWARDS)}")
        setup.update(wm_updates=wm_updates, subgoal_bonus=subgoal_bonus, mcts_simulations=mcts_simulations,
                     require_progress=require_progress, subgoal_reward=subgoal_reward,
                     wm_dataset=wm_dataset)
    cells = []
    for env_id in env_ids:
        for seed in range(seeds):
            data = dataset_for(env_id, seed, dataset_steps, out, image_size, progress)
            wm = None
            if set(algos) & set(WRAPPED):
                wm_data = wm_dataset_for(env_id, seed, dataset_steps, out, image_size, wm_dataset, data, progress)
                wm = world_model_for(env_id, seed, wm_data, out, preset, overrides, wm_updates, progress)
            for algo in algos:
                cells.append({"env": env_id, "algo": algo, "seed": seed, "steps": steps, "preset": preset,
                              "overrides": overrides, "eval_every": eval_every, "eval_episodes": eval_episodes,
                              "episodes": episodes, "device": device,
                              "dataset": None if algo in ENV_ONLY + WRAPPED else str(data),
                              "logdir": str(out / _slug(env_id) / algo.replace(":", "-") / f"seed{seed}"),
                              **({"world_model": str(wm), "subgoal_bonus": subgoal_bonus,
                                  "require_progress": require_progress, "subgoal_reward": subgoal_reward,
                                  "mcts_simulations": mcts_simulations} if algo in WRAPPED else {})})
    timed = ppo_factor is not None
    first = [c for c in cells if not (timed and c["algo"] in ENV_ONLY)]
    rows = {c["logdir"]: r for c, r in zip(first, run_cells(first, workers, progress), strict=True)}
    if timed:                                   # PPO's seconds: DreamerV2's on the same task and seed
        by = {(r["env"], r["seed"]): r["train_s"] for r in rows.values() if r["algo"] == PPO_TIMED_BY}
        later = [{**c, "ppo_budget": ppo_budget(steps, ppo_factor, by[c["env"], c["seed"]])}
                 for c in cells if c["algo"] in ENV_ONLY]
        rows.update({c["logdir"]: r for c, r in zip(later, run_cells(later, workers, progress), strict=True)})
    rows = [rows[c["logdir"]] for c in cells]
    results, poi = summarise(rows)
    curves = {env: str(plot_curves(rows, env, out / f"{_slug(env)}_curve.png")) for env in env_ids}
    figure, points = plot_series(results, out / "horizon_series.png", setup["imag_horizon"])
    report = {"results": results, "probability_of_improvement": poi, "runs": rows, "curves": curves,
              "figure": str(figure) if figure else None, "figure_points": points, "mechanism": mechanism(rows),
              "budget_search": budget_search(rows, budget_threshold), "setup": setup}
    write_json(out / "horizon.json", report, indent=1)
    return report


def series(steps: int = SERIES_STEPS, seeds: int = 3, out: str = "runs/horizon_series", **kwargs) -> dict:
    """The KeyCorridor series (module docstring): :func:`bench` on :data:`SERIES` with
    :data:`SERIES_ALGOS`, PPO's budget :data:`PPO_FACTOR` and :data:`SERIES_OVERRIDES` under
    ``overrides``; ``kwargs`` as :func:`bench`'s."""
    kwargs = {"env_ids": SERIES, "algos": SERIES_ALGOS, "ppo_factor": PPO_FACTOR, **kwargs}
    kwargs["overrides"] = {**SERIES_OVERRIDES, **(kwargs.get("overrides") or {})}
    return bench(steps=steps, seeds=seeds, out=out, **kwargs)


def run_cells(cells: list[dict], workers: int | None = None, progress: bool = True) -> list[dict]:
    """Every cell's row, in ``cells``' order: ``workers`` at once in processes of their own (one
    thread each), or here one after another with ``workers=1``."""
    workers = workers or os.cpu_count() or 1
    if workers <= 1 or len(cells) == 1:
        return [run_cell(c) for c in cells]
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    from tqdm import tqdm

    cells = [{**c, "threads": 1} for c in cells]
    with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as pool:
        futures = [pool.submit(run_cell, c) for c in cells]
        rows = []
        for fut in tqdm(futures, desc="horizon runs", disable=not progress):
            rows.append(fut.result())
    return rows
