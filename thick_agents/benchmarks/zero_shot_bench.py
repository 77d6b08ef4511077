"""``thick bench zero-shot``: PlaNet vs THICK PlaNet, zero-shot from the same offline dataset.

The paper's Sec. 3.3 set-up at CPU scale: for each task one dataset is collected by an exploring
policy (``explorer``, default sticky-random; ``plan2explore`` is the paper's, its agent built
from ``preset`` and ``overrides``; ``thick collect``, ``thick_agents.data.datasets``), both
agents train their world models on it for the same number of updates (``thick train --dataset``),
and both are evaluated zero-shot on the same episode seeds (``thick eval``). Everything is kept
under ``out/<task>/`` and reused when the command is run again (delete a folder to redo it).
``planner`` settings (e.g. fewer CEM candidates than Table 1's 1000) apply to both agents.

Output: ``{"results": [{"env", "algo", "mean_return", "stderr", "success_rate", "s_per_action",
"noop_fraction", "high_level_plans_per_episode"}, ...], "ratio": {env: thick / flat mean return}, "datasets": {env:
{"episodes", "steps", "mean_return", "rewarded_steps", "explorer", "noise", "detour_fraction", "action_repeat"}}, "setup": {...}}``: what the planners
learnt from (a dataset without a rewarded step cannot teach a reward head anything), and
``"seconds": {env: {"<algo>_train", "<algo>_eval"}}`` (training only where it ran this time).
"""
from __future__ import annotations

import time
from pathlib import Path

from thick_agents.atomic import write_json
from thick_agents.registry import algo_names

ALGOS = tuple(reversed(algo_names("planner")))  # flat first: ("planet", "thick-planet")


# A cheaper planner than Table 1's (1000 candidates, top 100, 10 iterations, 100 simulations), the
# same method: at Table 1's settings one action costs ~5x more, and 20 episodes of a planner that
# fails (200 steps each) would alone take over an hour on 2 CPU cores. ``planner`` overrides it.
BENCH_PLANNER = {"cem_candidates": 200, "cem_top_k": 20, "cem_iterations": 5, "mcts_simulations": 50}
SCRIPTED_STEPS = 3000      # the contexts benchmark's dataset: contexts form at its pickups (Table 2)
SCRIPTED_NOISE = 0.2
SCRIPTED_DETOUR_FRACTION = 0.5


def bench(env_ids=("thick/Door-v0", "thick/Pusher-Sparse-v0"), steps: int | None = None, updates: int = 2000,
          episodes: int = 20, preset: str = "cpu-small", seed: int = 0, out: str = "runs/zero_shot",
          planner: dict | None = None, overrides: dict | None = None, device: str = "auto",
          progress: bool = True, explorer: str = "sticky-random", action_repeat: int = 1) -> dict:
    """``steps``: dataset env steps per task; None = 5000, or 3000 with the ``scripted`` explorer
    (the contexts benchmark's mix: noise 0.2, the detour in half the episodes). ``planner``:
    settings over :data:`BENCH_PLANNER`. ``action_repeat``: the ``plan2explore`` explorer's agent acts every
    R env steps (its dataset still one transition per env step). The agents that are not trained yet are trained side by
    side, one process and one thread each (:func:`train_side_by_side`)."""
    from thick_agents.algorithms.plan2explore import Plan2ExploreExplorer
    from thick_agents.config import load_preset
    from thick_agents.data.datasets import collect_dataset, read_metadata
    from thick_agents.evaluate import evaluate_agent
    from thick_agents.train import load_agent

    image_size = load_preset(preset, **(overrides or {})).image_size
    scripted = explorer == "scripted"
    if steps is None:
        steps = SCRIPTED_STEPS if scripted else 5000
    mix = {"noise": SCRIPTED_NOISE, "detour_fraction": SCRIPTED_DETOUR_FRACTION} if scripted else {}
    planner = {**BENCH_PLANNER, **(planner or {})}
    if action_repeat != 1 and explorer != "plan2explore":
        raise ValueError(f"action_repeat is the plan2explore explorer's setting, not {explorer!r}'s: leave it at 1")
    dataset_explorer = (Plan2ExploreExplorer(preset, overrides, device, action_repeat=action_repeat)
                        if explorer == "plan2explore" else explorer)
    train_s: dict = {}
    rows, ratio, datasets = [], {}, {}
    for env_id in env_ids:
        folder = Path(out) / env_id.replace("/", "_")
        data = folder / "dataset"
        if not (data / "dataset.json").exists():
            collect_dataset(env_id, steps, data, dataset_explorer, image_size=image_size, seed=seed,
                            progress=progress, **mix)
        meta = read_metadata(data)
        datasets[env_id] = {**dataset_summary(data), **{k: meta.get(k) for k in ("explorer", "noise", "detour_fraction", "action_repeat")}}
        by_algo = {}
        jobs = [dict(algo=algo, env_id=env_id, dataset=str(data), preset=preset, updates=updates, seed=seed,
                     logdir=str(folder / algo), device=device, overrides=overrides,
                     checkpoint_every=max(updates // 2, 1), progress_bar=False, verbose=0)
                for algo in ALGOS if not (folder / algo / "model.zip").exists()]
        train_s[env_id] = train_side_by_side(jobs, progress)
        for algo in ALGOS:
            logdir = folder / algo
            agent = load_agent(logdir / "model.zip", device=device)
            agent.set_planner(**planner)
            tic = time.perf_counter()
            r = evaluate_agent(agent, env_id, episodes, seed + 10_000, logdir / "eval", progress=progress)
            train_s[env_id][f"{algo}_eval"] = round(time.perf_counter() - tic, 1)
            row = {"env": env_id, "algo": algo, **{k: r[k] for k in ("mean_return", "stderr", "success_rate",
                                                                      "s_per_action", "noop_fraction")}}
            if algo == "thick-planet":
                row["high_level_plans_per_episode"] = r["high_level_plans_per_episode"]
            rows.append(row)
            by_algo[algo] = r["mean_return"]
        ratio[env_id] = round(by_algo["thick-planet"] / by_algo["planet"], 3) if by_algo["planet"] else None
    result = {"results": rows, "ratio": ratio, "datasets": datasets,
              "setup": {"dataset_steps": steps, "updates": updates, "episodes": episodes, "preset": preset,
                        "seed": seed, "planner": planner, "overrides": overrides or {},
                        "explorer": explorer}, "seconds": train_s}
    Path(out).mkdir(parents=True, exist_ok=True)
    write_json(Path(out) / "zero_shot.json", result, indent=1)
    return result


def _train_one(job: dict) -> float:
    import torch

    from thick_agents.train import train_offline

    torch.set_num_threads(1)
    tic = time.perf_counter()
    train_offline(**job)
    return round(time.perf_counter() - tic, 1)


def train_side_by_side(jobs: list[dict], progress: bool = True) -> dict:
    """Run ``train_offline(**job)`` for each job, all at once in processes of their own with one
    thread each when the machine has a core per job (2 jobs on 2 cores: the wall time of the slower
    one instead of the sum); else one after the other here. Returns ``{algo: seconds}``."""
    import os

    if not jobs:
        return {}
    if len(jobs) == 1 or (os.cpu_count() or 1) < len(jobs):
        from thick_agents.train import train_offline

        out = {}
        for job in jobs:
            tic = time.perf_counter()
            train_offline(**{**job, "progress_bar": progress})
            out[f"{job['algo']}_train"] = round(time.perf_counter() - tic, 1)
        return out
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    if progress:
        print(f"training {', '.join(j['algo'] for j in jobs)} side by side, one thread each ...", flush=True)
    with ProcessPoolExecutor(len(jobs), mp_context=mp.get_context("spawn")) as pool:
        seconds = list(pool.map(_train_one, jobs))
    return {f"{j['algo']}_train": s for j, s in zip(jobs, seconds)}


def dataset_summary(path) -> dict:
    """Episodes, env steps, mean episode return and steps with a positive reward of the finished
    episodes of an npz dataset (``thick collect``'s format: ``<index>-<length>.npz``; an unfinished
    ``ongoing-*.npz`` is left out), reading only their rewards, not their images."""
    import numpy as np

    rewards = []
    for file in sorted(Path(path).glob("[0-9]*-*.npz")):
        with np.load(file) as episode:
            rewards.append(episode["reward"])
    returns = [float(r.sum()) for r in rewards]
    return {"episodes": len(rewards), "steps": sum(len(r) - 1 for r in rewards),
            "mean_return": round(sum(returns) / len(returns), 4) if returns else None,
            "rewarded_steps": int(sum((r > 0).sum() for r in rewards))}
