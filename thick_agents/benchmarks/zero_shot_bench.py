"""``thick bench zero-shot``: PlaNet vs THICK PlaNet, zero-shot from the same offline dataset.

The paper's Sec. 3.3 set-up at CPU scale: for each task one dataset is collected by an exploring
policy (``explorer``, default sticky-random; ``plan2explore`` is the paper's, its agent built
from ``preset`` and ``overrides``; ``thick collect``, ``thick_agents.data.datasets``), both
agents train their world models on it for the same number of updates (``thick train --dataset``),
and both are evaluated zero-shot on the same episode seeds (``thick eval``). Everything is kept
under ``out/<task>/`` and reused when the command is run again (delete a folder to redo it).
``planner`` settings (e.g. fewer CEM candidates than Table 1's 1000) apply to both agents.

Output: ``{"results": [{"env", "algo", "mean_return", "stderr", "success_rate", "success_ci95" (Wilson, 95 %), "s_per_action",
"noop_fraction", "high_level_plans_per_episode"}, ...], "ratio": {env: thick / flat mean return}, "datasets": {env:
{"episodes", "steps", "mean_return", "rewarded_steps", "explorer", "noise", "detour_fraction", "detour",
"action_repeat"}}, "setup": {...}}``: what the planners
learnt from (a dataset without a rewarded step cannot teach a reward head anything), and
``"seconds": {env: {"<algo>_train", "<algo>_eval"}}`` (each only where it ran this time: an evaluation
is read back from ``out/<task>/<row>/eval`` when its model file, episodes, seeds, cap and planner
are the ones asked for, :func:`read_eval`).

The KeyCorridor series (the default tasks, :data:`SERIES`): the release's corridors of
length N = 2 … 10 (12 on request), whose shortest solution (2N + 4 steps, ``shortest_solution`` in every row; None
for a task without a known one) crosses PlaNet's horizon (``cem_horizon``, 12) at N = 4. The
default explorer ``auto`` gives a task with a scripted policy the ``scripted+sticky-random`` mix
(:data:`MIX`: the scripted policy's episodes with its noise and detours, and a ``sticky_share`` of
the env steps from sticky-random episodes, in which failed PICKUPs and APPLYs are common; stated in
``datasets[env]["mix"]``), any other task sticky-random data as before. Evaluation episodes stop
after ``eval_max_steps`` (per row; the rule in ``setup["eval_max_steps_rule"]``: 2 x
``shortest_solution`` + 10, the env's own limit without one), so failures stay cheap. A third row
per task, ``planet-on-thick``, is PlaNet's CEM on THICK PlaNet's trained model (its C-RSSM's low
level planned flat: the same model, the other planner; no training of its own). With several
tasks of known shortest solution, ``figure`` is ``out/zero_shot_success.png``: success against
``shortest_solution`` per planner, PlaNet's horizon drawn as a line. THICK PlaNet's rows name their
first subgoal strip (``subgoal_png``: frame | decoded subgoal | the action taken).
"""
from __future__ import annotations

import time
from pathlib import Path

from thick_agents.atomic import file_sha256, write_json
from thick_agents.registry import algo_names

ALGOS = tuple(reversed(algo_names("planner")))  # flat first: ("planet", "thick-planet")
FLAT_ON_THICK = "planet-on-thick"                # PlaNet's CEM on THICK PlaNet's model (no training of its own)
ROWS = (*ALGOS, FLAT_ON_THICK)


# A cheaper planner than Table 1's (1000 candidates, top 100, 10 iterations, 100 simulations), the
# same method: at Table 1's settings one action costs ~5x more, and 20 episodes of a planner that
# fails (200 steps each) would alone take over an hour on 2 CPU cores. ``planner`` overrides it.
BENCH_PLANNER = {"cem_candidates": 200, "cem_top_k": 20, "cem_iterations": 5, "mcts_simulations": 50}
SCRIPTED_STEPS = 3000      # the contexts benchmark's dataset: contexts form at its pickups (Table 2)
SCRIPTED_NOISE = 0.2
SCRIPTED_DETOUR_FRACTION = 0.5
# The KeyCorridor series (module docstring) and its data: 3000 env steps per task, 70 % from the
# scripted policy (noise 0.2, the detour in half its episodes), 30 % from sticky-random episodes
# (repeat probability 0.8: a PICKUP or APPLY is often repeated where it fails).
SERIES = tuple(f"thick/KeyCorridor-L{n}-v0" for n in (2, 4, 6, 8, 10))   # L12: --env thick/KeyCorridor-L12-v0
MIX_NAME = "scripted+sticky-random"
MIX = {"steps": 3000, "sticky_share": 0.3, "noise": SCRIPTED_NOISE, "detour_fraction": SCRIPTED_DETOUR_FRACTION,
       "repeat_prob": 0.8}
# The series' budget, the defaults: ~3 h of one core per seed. Measured on one thread (docs/results/zero-shot.md,
# 2 cores shared with other jobs): PlaNet 0.36 s and THICK PlaNet 0.73 s per cpu-small update, the
# cheap planner 0.10-0.17 s per action; 1500 updates per planner (27 min per task) and 20 capped
# episodes per row (the 20; 3-7 min per task where every episode fails) make ~2.9 h over
# the five lengths N = 2 ... 10.
UPDATES, EPISODES = 1500, 20
# Preset fields the bench sets under the caller's ``overrides`` (which win). target_change_rate 0.2 (cpu-small:
# 0.1): at 0.1 the corridors' contexts changed only where the key comes into view (the E moves), never at the
# PICKUP, from N = 4 on; THICK PlaNet's subgoals then never held the key, and it solved L4 in 0 of 20
# episodes. At 0.2 the PICKUP gets a change too, and L4 went to 14 of 20 (docs/results/zero-shot.md).
# PlaNet's flat RSSM has no contexts: the field leaves it as it is.
BENCH_OVERRIDES = {"target_change_rate": 0.2}
EVAL_MAX_STEPS_RULE = "2 * shortest_solution + 10 (the env's own limit where none is known)"


def shortest_solution(env_id: str) -> int | None:
    """Steps of the task's shortest solution where it is known (every KeyCorridor length: 2N + 4)."""
    import gymnasium as gym

    spec = gym.spec(env_id)
    if spec.entry_point.endswith("key_corridor:KeyCorridorEnv"):
        from thick_envs.minihack.key_corridor import shortest_solution as corridor

        return corridor(spec.kwargs["length"])
    return None


def eval_max_steps(env_id: str) -> int | None:
    """The evaluation cap of ``env_id`` (:data:`EVAL_MAX_STEPS_RULE`); None: the env's own limit."""
    n = shortest_solution(env_id)
    return None if n is None else 2 * n + 10


# The detour the bench's scripted episodes take: ``pass_key_first`` wherever the task's policy has it
# (KeyRoom and the corridors). The series' first lesson: where the key hides under the hero whether it
# is taken or not, data without it teach that standing on the key opens the door (docs/results/zero-shot.md).
PREFERRED_DETOUR = "pass_key_first"


def scripted_detour(env_id: str) -> str | None:
    """The detour of ``env_id``'s scripted episodes in this bench: :data:`PREFERRED_DETOUR` where its
    policy has it, else the policy's own ``DETOUR`` (None: a task without a scripted policy)."""
    from thick_envs.minihack.scripted import make_scripted_policy

    try:
        policy = make_scripted_policy(env_id)
    except ValueError:
        return None
    return PREFERRED_DETOUR if PREFERRED_DETOUR in policy.detour_texts() else (policy.DETOUR or None)


def resolve_explorer(explorer: str, env_id: str) -> str:
    """``auto``: the scripted+sticky-random mix for a task with a scripted policy, else sticky-random."""
    if explorer != "auto":
        return explorer
    from thick_envs.minihack.scripted import SUPPORTED_IDS

    return MIX_NAME if env_id in SUPPORTED_IDS else "sticky-random"


def collect_mix(env_id: str, steps: int, out: Path, image_size: int, seed: int, progress: bool,
                sticky_share: float = MIX["sticky_share"]) -> dict:
    """The ``scripted+sticky-random`` dataset in ``out``: ``(1 - sticky_share) * steps`` env steps of the
    scripted policy (:data:`MIX`'s noise and detours), then ``sticky_share * steps`` of sticky-random
    episodes appended to it (the scripted episode under way at the switch is kept, cut short; it
    counts as a scripted one); the mix is kept in ``out/mix.json``."""
    from thick_agents.data.datasets import collect_dataset

    if not 0.0 <= sticky_share < 1.0:
        raise ValueError(f"sticky_share must be in [0, 1), got {sticky_share}")
    sticky = int(round(steps * sticky_share))
    detour = scripted_detour(env_id)
    collect_dataset(env_id, steps - sticky, out, "scripted", image_size=image_size, seed=seed, progress=progress,
                    noise=MIX["noise"], detour_fraction=MIX["detour_fraction"], detour=detour)
    scripted_episodes = dataset_summary(out)["episodes"] + len(list(out.glob("ongoing-*.npz")))
    if sticky:
        collect_dataset(env_id, sticky, out, "sticky-random", image_size=image_size, seed=seed + 1,
                        progress=progress, repeat_prob=MIX["repeat_prob"])
    mix = {"explorer": MIX_NAME, "steps": steps, "scripted_steps": steps - sticky, "sticky_steps": sticky,
           "sticky_share": sticky_share, "scripted_episodes": scripted_episodes,
           "sticky_episodes": dataset_summary(out)["episodes"] - scripted_episodes,
           "noise": MIX["noise"], "detour_fraction": MIX["detour_fraction"], "detour": detour,
           "repeat_prob": MIX["repeat_prob"]}
    write_json(out / "mix.json", mix)
    return mix


def bench(env_ids=SERIES, steps: int | None = None, updates: int = UPDATES,
          episodes: int = EPISODES, preset: str = "cpu-small", seed: int = 0, out: str = "runs/zero_shot",
          planner: dict | None = None, overrides: dict | None = None, device: str = "auto",
          progress: bool = True, explorer: str = "auto", action_repeat: int = 1,
          sticky_share: float = MIX["sticky_share"], cap_episodes: bool = True) -> dict:
    """``overrides``: preset fields over :data:`BENCH_OVERRIDES`. ``steps``: dataset env steps per
    task; None = 5000, or 3000 with the ``scripted`` explorer
    (the contexts benchmark's mix: noise 0.2, the detour in half the episodes) and the
    ``scripted+sticky-random`` mix (``sticky_share`` of them sticky-random; module docstring).
    ``explorer``: ``auto`` (default) picks the mix where the task has a scripted policy, else
    sticky-random. ``planner``: settings over :data:`BENCH_PLANNER`. ``action_repeat``: the
    ``plan2explore`` explorer's agent acts every R env steps (its dataset still one transition per
    env step). ``cap_episodes``: stop evaluation episodes at :func:`eval_max_steps`. The agents that
    are not trained yet are trained side by side, one process and one thread each
    (:func:`train_side_by_side`)."""
    from thick_agents.algorithms.plan2explore import Plan2ExploreExplorer
    from thick_agents.config import load_preset
    from thick_agents.data.datasets import collect_dataset, read_metadata
    from thick_agents.evaluate import evaluate_agent
    from thick_agents.stats import success_interval
    from thick_agents.train import load_agent

    overrides = {**BENCH_OVERRIDES, **(overrides or {})}
    image_size = load_preset(preset, **overrides).image_size
    env_ids = list(env_ids)
    planner = {**BENCH_PLANNER, **(planner or {})}
    if action_repeat != 1 and explorer != "plan2explore":
        raise ValueError(f"action_repeat is the plan2explore explorer's setting, not {explorer!r}'s: leave it at 1")
    dataset_explorer = (Plan2ExploreExplorer(preset, overrides, device, action_repeat=action_repeat)
                        if explorer == "plan2explore" else explorer)
    train_s: dict = {}
    rows, ratio, datasets, used_steps = [], {}, {}, {}
    horizon = None
    for env_id in env_ids:
        task_explorer = resolve_explorer(explorer, env_id)
        task_steps = steps if steps is not None else (MIX["steps"] if task_explorer == MIX_NAME else
                                                      SCRIPTED_STEPS if task_explorer == "scripted" else 5000)
        used_steps[env_id] = task_steps
        folder = Path(out) / env_id.replace("/", "_")
        data = folder / "dataset"
        mix = None
        if not (data / "dataset.json").exists():
            if task_explorer == MIX_NAME:
                mix = collect_mix(env_id, task_steps, data, image_size, seed, progress, sticky_share)
            else:
                scripted = task_explorer == "scripted"
                collect_dataset(env_id, task_steps, data, dataset_explorer if explorer != "auto" else task_explorer,
                                image_size=image_size, seed=seed, progress=progress,
                                **({"noise": SCRIPTED_NOISE, "detour_fraction": SCRIPTED_DETOUR_FRACTION,
                                    "detour": scripted_detour(env_id)} if scripted else {}))
        elif (data / "mix.json").exists():
            import json

            mix = json.loads((data / "mix.json").read_text())
        meta = read_metadata(data)
        datasets[env_id] = {**dataset_summary(data), **{k: meta.get(k) for k in ("explorer", "noise", "detour_fraction",
                                                                                 "detour", "action_repeat")}}
        if mix is not None:              # the metadata of the last part collected; the whole mix:
            datasets[env_id].update(explorer=MIX_NAME, noise=mix["noise"], detour_fraction=mix["detour_fraction"],
                                    detour=mix.get("detour"),
                                    mix=mix)
        by_algo = {}
        jobs = [dict(algo=algo, env_id=env_id, dataset=str(data), preset=preset, updates=updates, seed=seed,
                     logdir=str(folder / algo), device=device, overrides=overrides,
                     checkpoint_every=max(updates // 2, 1), progress_bar=False, verbose=0)
                for algo in ALGOS if not (folder / algo / "model.zip").exists()]
        train_s[env_id] = train_side_by_side(jobs, progress)
        shortest = shortest_solution(env_id)
        digests = {algo: file_sha256(folder / algo / "model.zip") for algo in ALGOS}   # what each row's eval rests on
        cap = eval_max_steps(env_id) if cap_episodes else None
        for name in ROWS:
            trained = "thick-planet" if name == FLAT_ON_THICK else name
            agent = load_agent(folder / trained / "model.zip", device=device)
            agent.set_planner(**planner)
            if name == FLAT_ON_THICK:
                agent.plan_flat()
            if name == "planet":
                horizon = agent.policy.cfg.planner.cem_horizon
            eval_dir = folder / name / "eval"
            key = eval_key(digests[trained], episodes, seed + 10_000, cap, planner, name == FLAT_ON_THICK)
            r = read_eval(eval_dir, key)
            if r is None:
                (eval_dir / "key.json").unlink(missing_ok=True)     # an evaluation cut short leaves no valid key
                tic = time.perf_counter()
                r = evaluate_agent(agent, env_id, episodes, seed + 10_000, eval_dir, progress=progress,
                                   max_steps=cap)
                write_json(eval_dir / "key.json", key)
                train_s[env_id][f"{name}_eval"] = round(time.perf_counter() - tic, 1)
            row = {"env": env_id, "algo": name, **{k: r[k] for k in ("mean_return", "stderr", "success_rate",
                                                                      "s_per_action", "noop_fraction")},
                   "success_ci95": success_interval(round(r["success_rate"] * r["episodes"]), r["episodes"]),
                   "shortest_solution": shortest, "eval_max_steps": cap or gym_limit(env_id),
                   "mean_length": r["mean_length"]}
            if name == "thick-planet":
                row["high_level_plans_per_episode"] = r["high_level_plans_per_episode"]
                row["subgoal_png"] = r["subgoal_pngs"][0] if r["subgoal_pngs"] else None
            rows.append(row)
            by_algo[name] = r["mean_return"]
        ratio[env_id] = round(by_algo["thick-planet"] / by_algo["planet"], 3) if by_algo["planet"] else None
    explorers = sorted({resolve_explorer(explorer, e) for e in env_ids})
    result = {"results": rows, "ratio": ratio, "datasets": datasets,
              "setup": {"dataset_steps": steps if steps is not None else (
                            next(iter(used_steps.values())) if len(set(used_steps.values())) == 1 else used_steps),
                        "updates": updates,
                        "episodes": episodes, "preset": preset, "seed": seed, "planner": planner,
                        "overrides": overrides, "explorer": explorer if explorer != "auto" else
                        (explorers[0] if len(explorers) == 1 else "auto"),
                        "algos": list(ROWS), "planet_horizon": horizon,
                        "eval_max_steps_rule": EVAL_MAX_STEPS_RULE if cap_episodes else "the env's own limit"},
              "seconds": train_s}
    Path(out).mkdir(parents=True, exist_ok=True)
    if sum(r["shortest_solution"] is not None for r in rows if r["algo"] == "planet") >= 2:
        result["figure"] = str(plot_success_by_length(rows, horizon, Path(out) / "zero_shot_success.png"))
    write_json(Path(out) / "zero_shot.json", result, indent=1)
    return result


def eval_key(model_sha256: str, episodes: int, seed: int, max_steps: int | None, planner: dict, flat: bool) -> dict:
    """What an evaluation's result depends on: the model file's sha256, the episodes and their first
    seed, the cap, the planner's settings and whether THICK PlaNet's model was planned flat."""
    return {"model_sha256": model_sha256, "episodes": episodes,
            "seed": seed, "max_steps": max_steps, "planner": dict(sorted(planner.items())), "plan_flat": flat}


def read_eval(folder: Path, key: dict) -> dict | None:
    """The evaluation kept in ``folder`` (``eval.json``) if it was made with ``key`` (``key.json``), else None."""
    import json

    try:
        if json.loads((folder / "key.json").read_text()) == key:
            return json.loads((folder / "eval.json").read_text())
    except (OSError, ValueError):
        pass
    return None


def gym_limit(env_id: str) -> int | None:
    import gymnasium as gym

    return gym.spec(env_id).max_episode_steps


def plot_success_by_length(rows: list[dict], horizon: int | None, out: Path) -> Path:
    """Success rate against the shortest solution's length, one line per planner with its 95 % Wilson
    band (``success_ci95``; rows without a known ``shortest_solution`` are left out), PlaNet's
    planning horizon as a dashed vertical line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from thick_agents.atomic import save_figure

    fig, ax = plt.subplots(figsize=(5.5, 3.4), dpi=100)
    styles = [("o", "-", 7), ("s", "--", 5), ("^", ":", 4)]          # lines that coincide stay visible
    for k, algo in enumerate(dict.fromkeys(r["algo"] for r in rows)):
        pts = sorted((r["shortest_solution"], r["success_rate"], *r.get("success_ci95", (r["success_rate"],) * 2))
                     for r in rows if r["algo"] == algo and r["shortest_solution"] is not None)
        marker, line, size = styles[k % len(styles)]
        if pts:
            x, y, low, high = zip(*pts)
            ax.plot(x, y, marker=marker, ls=line, ms=size, label=algo)
            ax.fill_between(x, low, high, alpha=0.12, color=ax.lines[-1].get_color(), lw=0)   # Wilson 95 %
    if horizon:
        ax.axvline(horizon, color="grey", ls="--", lw=1)
        ax.text(horizon, 1.0, f" PlaNet's horizon H = {horizon}", fontsize=7, va="top", color="grey")
    ax.set_xlabel("shortest solution (steps)")
    ax.set_ylabel("success rate (zero-shot)")
    ax.set_ylim(-0.02, 1.05)
    ax.legend(fontsize=7, loc="center right")
    fig.tight_layout()
    save_figure(fig, out)
    plt.close(fig)
    return out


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
