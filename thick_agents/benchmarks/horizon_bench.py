"""``thick bench horizon``: does THICK Dreamer help on a long-horizon task? (paper Sec. 3.2, Fig. 7)

The paper's MiniHack comparison at a CPU budget. For every task and seed one scripted dataset is
collected: the contexts benchmark's mix (``thick bench contexts``: noise 0.2, the detour in half
the episodes), ``dataset_steps`` env steps. Every world-model agent of that seed starts its
replay with it (the paper's PinPad protocol, ``thick train --dataset``) and then learns online for
``steps`` env steps; PPO learns from the env alone (it is on-policy and cannot use the dataset) for
the same env steps. Each (task, algorithm, seed) is one ``thick train`` run folder under
``out/<task>/<algo>/seed<S>`` with its learning curve (``evaluations.npz``, deterministic, every
``eval_every`` env steps, ``eval_episodes`` episodes); a run that was stopped resumes from its
checkpoint when the command is run again, and a finished one is read back, not trained again.
After training, each agent is scored once on ``episodes`` fresh episodes (seeds 10 000 + k, the
same for every agent): its ``success_rate`` is the run's score.

Output (``out/horizon.json``, and the command's ``--json``): ``{"results": [{"env", "algo", "seeds",
"seed_ids", "success_mean", "success_se", "iqm", "iqm_ci95", "return_mean", "env_steps", "train_s"},
...], "probability_of_improvement": {env: {"thick-dreamer>dreamer": {"p", "ci95"}}}, "runs": [...],
"curves": {env: png}, "setup": {...}}``; ``seeds`` is the number of runs, ``seed_ids`` which.
``iqm`` is the interquartile mean of the runs' success rates with its 95 % stratified-bootstrap
interval (rliable; null without the ``stats`` extra).
``out/<task>_curve.png``: success over env steps, mean ± s.e. over seeds, one line per algorithm.
``ppo:features`` and ``ppo:subgoals`` (not in the default list): the same PPO on ``ThickFeatures`` /
``ThickSubgoals`` observations (``thick_agents.sb3.wrappers``) of a world model trained offline
(``thick train-world-model``, ``wm_updates`` updates) on that seed's dataset, once per task and
seed under ``out/<task>/world_models/seed<S>`` (resumed, reused); ``subgoal_bonus`` and
``mcts_simulations`` are ``ThickSubgoals``' options. PPO itself still learns from the env alone.
Each world-model run's row carries ``diagnosis`` (``learning_diagnosis``): on the dataset's solved
episodes, the actor's probability of the next scripted action and the critic's value by steps to
the goal, and the imagined reward per step against the dataset's.
"""
from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np

from thick_agents.atomic import save_figure, write_json

DEFAULT_ENVS = ("thick/KeyRoom-Fixed-S5-v0", "thick/EscapeRoom-v0")
ALGOS = ("thick-dreamer", "dreamer", "director", "ppo")
ENV_ONLY = ("ppo",)                 # learn from the env alone: the dataset is not theirs to use
WRAPPED = ("ppo:features", "ppo:subgoals")   # PPO on a world model trained offline on the dataset
DATASET_NOISE = 0.2                 # the contexts benchmark's scripted mix
DATASET_DETOUR_FRACTION = 0.5


def dataset_for(env_id: str, seed: int, steps: int, out: Path, image_size: int, progress: bool = False) -> Path:
    """The scripted dataset of ``env_id`` and ``seed`` under ``out/<task>/datasets/seed<S>``
    (collected once, then reused)."""
    from thick_agents.data.datasets import collect_dataset

    folder = out / _slug(env_id) / "datasets" / f"seed{seed}"
    if not (folder / "dataset.json").exists():
        collect_dataset(env_id, steps, folder, "scripted", image_size=image_size, seed=seed, progress=progress,
                        noise=DATASET_NOISE, detour_fraction=DATASET_DETOUR_FRACTION)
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
    ``episodes``, ``device``, ``threads``."""
    import torch

    if cell.get("threads"):
        torch.set_num_threads(cell["threads"])
    logdir = Path(cell["logdir"])
    done = logdir / "cell.json"
    if done.exists():
        return json.loads(done.read_text())
    timing = logdir / "train_seconds.json"
    before = json.loads(timing.read_text())["seconds"] if timing.exists() else 0.0
    tic = time.perf_counter()
    if cell["algo"] in ENV_ONLY + WRAPPED:
        model = _train_ppo(cell, logdir)
        image_size = None
    else:
        model, image_size = _train_world_model_agent(cell, logdir)
    train_s = before + time.perf_counter() - tic
    write_json(timing, {"seconds": train_s})
    from thick_agents.trials import evaluate_model

    final = evaluate_model(model, cell["env"], cell["episodes"], image_size, cell["seed"])
    row = {"env": cell["env"], "algo": cell["algo"], "seed": cell["seed"], "env_steps": int(model.num_timesteps),
           "train_s": round(train_s, 1), "success_rate": final["success_rate"], "mean_return": final["mean_return"],
           "dataset_steps": int(getattr(model, "dataset_steps", 0) or 0), "curve": read_curve(logdir)}
    if cell["dataset"] is not None:
        from thick_agents.benchmarks.learning_diagnosis import diagnose

        row["diagnosis"] = diagnose(model, cell["dataset"])
    write_json(done, row, indent=1)
    return row


def _train_world_model_agent(cell: dict, logdir: Path):
    from thick_agents.train import train_agent

    resume = (logdir / "run.json").exists()
    result = train_agent(cell["algo"], cell["env"], cell["preset"], cell["steps"], cell["seed"], str(logdir),
                         cell["device"], cell["overrides"], 1, cell["eval_every"], cell["eval_episodes"],
                         max(cell["eval_every"], cell["steps"] // 4), resume, progress_bar=False, verbose=0,
                         dataset=cell["dataset"])   # a resumed run's replay holds it; one stopped before its
                                                    # first checkpoint starts again and reads it
    if result["interrupted"]:
        raise KeyboardInterrupt
    agent = result["agent"]
    return agent, agent.cfg.data.image_size


def _train_ppo(cell: dict, logdir: Path):
    """SB3 PPO on the env alone (``thick_agents.trials``' settings), its learning curve recorded
    by the same evaluation callback as the world-model agents'; a stopped PPO run starts again.
    ``ppo:features`` / ``ppo:subgoals``: on the wrapped observations of ``cell["world_model"]``,
    evaluated on the same wrapper (Monitor inside: the env's own returns)."""
    import gymnasium as gym
    from stable_baselines3 import PPO
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv, VecTransposeImage

    import thick_envs  # noqa: F401
    from thick_agents.trials import PPO_KWARGS
    from thick_agents.runs import ResumableEvalCallback

    logdir.mkdir(parents=True, exist_ok=True)
    if cell["algo"] in WRAPPED:
        from thick_agents.trials import train_wrapped_ppo, wrapped_ppo_env

        wrapper = {"model": cell["world_model"], "subgoal_bonus": cell.get("subgoal_bonus"),
                   "simulations": cell.get("mcts_simulations")}
        eval_env = wrapped_ppo_env(cell["algo"], cell["env"], wrapper)
        callback = ResumableEvalCallback(eval_env, logdir, n_eval_episodes=cell["eval_episodes"],
                                         eval_freq=cell["eval_every"], deterministic=True, verbose=0)
        model = train_wrapped_ppo(cell["algo"], cell["env"], cell["steps"], cell["seed"], wrapper, callback)
        eval_env.close()
        model.save(logdir / "model.zip")
        return model
    eval_env = VecTransposeImage(DummyVecEnv([lambda: Monitor(gym.make(cell["env"]))]))   # as PPO wraps its own
    callback = ResumableEvalCallback(eval_env, logdir, n_eval_episodes=cell["eval_episodes"],
                                     eval_freq=cell["eval_every"], deterministic=True, verbose=0)
    model = PPO("CnnPolicy", cell["env"], seed=cell["seed"], device="cpu", verbose=0, **PPO_KWARGS)
    model.learn(cell["steps"], callback=callback)
    eval_env.close()
    model.save(logdir / "model.zip")
    return model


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
    and per task P(THICK Dreamer > DreamerV2) on the runs' success rates."""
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
                            **iqm.get(algo, {"iqm": None, "iqm_ci95": None}),
                            "return_mean": float(np.mean([r["mean_return"] for r in runs])),
                            "env_steps": int(np.mean([r["env_steps"] for r in runs])),
                            "train_s": round(float(np.mean([r["train_s"] for r in runs])), 1)})
        if stats.available() and {"thick-dreamer", "dreamer"} <= set(scores):
            poi[env] = stats.improvement_probabilities(scores, pairs=[("thick-dreamer", "dreamer")])
    return results, poi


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


def bench(env_ids=DEFAULT_ENVS, algos=ALGOS, steps: int = 10_000, seeds: int = 3, dataset_steps: int = 3000,
          eval_every: int = 1000, eval_episodes: int = 10, episodes: int = 20, preset: str = "cpu-small",
          overrides: dict | None = None, out: str = "runs/horizon", device: str = "cpu", workers: int | None = None,
          progress: bool = True, recipe: bool = True, wm_updates: int = 2000, subgoal_bonus: float = 0.1,
          mcts_simulations: int | None = None) -> dict:
    """Train and score every (task, algorithm, seed) (module docstring). The world-model agents
    use ``preset`` with :data:`thick_agents.config.MINIHACK_CPU_RECIPE` (``recipe=False``: without
    it) and ``overrides`` over both.
    ``workers``: runs at once, one process and one thread each (default: one per core).
    ``wm_updates``, ``subgoal_bonus``, ``mcts_simulations``: ``ppo:features`` / ``ppo:subgoals``'
    (module docstring)."""
    from thick_agents.config import MINIHACK_CPU_RECIPE, load_preset
    from thick_agents.registry import algo_names
    from thick_envs import check_env_id

    known = (*algo_names("dreamer"), *ENV_ONLY, *WRAPPED)
    bad = sorted(set(algos) - set(known))
    if bad:
        raise ValueError(f"algos: unknown {bad}; choose from {', '.join(known)}")
    for env_id in env_ids:
        check_env_id(env_id)
    overrides = {**(MINIHACK_CPU_RECIPE if recipe else {}), **(overrides or {})}
    image_size = load_preset(preset, **overrides).image_size
    out = Path(out)
    setup = {"envs": list(env_ids), "algos": list(algos), "steps": steps, "seeds": seeds,
             "dataset_steps": dataset_steps, "dataset": {"explorer": "scripted", "noise": DATASET_NOISE,
                                                          "detour_fraction": DATASET_DETOUR_FRACTION},
             "eval_every": eval_every, "eval_episodes": eval_episodes, "episodes": episodes, "preset": preset,
             "overrides": overrides, "env_only": [a for a in algos if a in ENV_ONLY]}
    if set(algos) & set(WRAPPED):
        setup.update(wm_updates=wm_updates, subgoal_bonus=subgoal_bonus, mcts_simulations=mcts_simulations)
    cells = []
    for env_id in env_ids:
        for seed in range(seeds):
            data = dataset_for(env_id, seed, dataset_steps, out, image_size, progress)
            wm = (world_model_for(env_id, seed, data, out, preset, overrides, wm_updates, progress)
                  if set(algos) & set(WRAPPED) else None)
            for algo in algos:
                cells.append({"env": env_id, "algo": algo, "seed": seed, "steps": steps, "preset": preset,
                              "overrides": overrides, "eval_every": eval_every, "eval_episodes": eval_episodes,
                              "episodes": episodes, "device": device,
                              "dataset": None if algo in ENV_ONLY + WRAPPED else str(data),
                              "logdir": str(out / _slug(env_id) / algo.replace(":", "-") / f"seed{seed}"),
                              **({"world_model": str(wm), "subgoal_bonus": subgoal_bonus,
                                  "mcts_simulations": mcts_simulations} if algo in WRAPPED else {})})
    rows = run_cells(cells, workers, progress)
    results, poi = summarise(rows)
    curves = {env: str(plot_curves(rows, env, out / f"{_slug(env)}_curve.png")) for env in env_ids}
    report = {"results": results, "probability_of_improvement": poi, "runs": rows, "curves": curves, "setup": setup}
    write_json(out / "horizon.json", report, indent=1)
    return report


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
