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
{"episodes", "steps", "mean_return", "rewarded_steps", "explorer", "noise", "detour_fraction"}}, "setup": {...}}``: what the planners
learnt from (a dataset without a rewarded step cannot teach a reward head anything).
"""
from __future__ import annotations

from pathlib import Path

from thick_agents.atomic import write_json
from thick_agents.registry import algo_names

ALGOS = tuple(reversed(algo_names("planner")))  # flat first: ("planet", "thick-planet")


SCRIPTED_STEPS = 3000      # the contexts benchmark's dataset: contexts form at its pickups (Table 2)
SCRIPTED_NOISE = 0.2
SCRIPTED_DETOUR_FRACTION = 0.5


def bench(env_ids=("thick/Door-v0", "thick/Pusher-Sparse-v0"), steps: int | None = None, updates: int = 2000,
          episodes: int = 20, preset: str = "cpu-small", seed: int = 0, out: str = "runs/zero_shot",
          planner: dict | None = None, overrides: dict | None = None, device: str = "auto",
          progress: bool = True, explorer: str = "sticky-random") -> dict:
    """``steps``: dataset env steps per task; None = 5000, or 3000 with the ``scripted`` explorer
    (the contexts benchmark's mix: noise 0.2, the detour in half the episodes)."""
    from thick_agents.config import load_preset
    from thick_agents.data.datasets import collect_dataset, read_metadata
    from thick_agents.evaluate import evaluate_agent
    from thick_agents.train import load_agent, train_offline

    image_size = load_preset(preset, **(overrides or {})).image_size
    scripted = explorer == "scripted"
    if steps is None:
        steps = SCRIPTED_STEPS if scripted else 5000
    mix = {"noise": SCRIPTED_NOISE, "detour_fraction": SCRIPTED_DETOUR_FRACTION} if scripted else {}
    rows, ratio, datasets = [], {}, {}
    for env_id in env_ids:
        folder = Path(out) / env_id.replace("/", "_")
        data = folder / "dataset"
        if not (data / "dataset.json").exists():
            collect_dataset(env_id, steps, data, explorer, image_size=image_size, seed=seed, progress=progress,
                            preset=preset, overrides=overrides, device=device, **mix)
        meta = read_metadata(data)
        datasets[env_id] = {**dataset_summary(data), **{k: meta.get(k) for k in ("explorer", "noise", "detour_fraction")}}
        by_algo = {}
        for algo in ALGOS:
            logdir = folder / algo
            model = logdir / "model.zip"
            if not model.exists():
                train_offline(algo, env_id, str(data), preset, updates, seed, str(logdir), device, overrides,
                              checkpoint_every=max(updates // 2, 1), progress_bar=progress, verbose=0)
            agent = load_agent(model, device=device)
            if planner:
                agent.set_planner(**planner)
            r = evaluate_agent(agent, env_id, episodes, seed + 10_000, logdir / "eval", progress=progress)
            row = {"env": env_id, "algo": algo, **{k: r[k] for k in ("mean_return", "stderr", "success_rate",
                                                                      "s_per_action", "noop_fraction")}}
            if algo == "thick-planet":
                row["high_level_plans_per_episode"] = r["high_level_plans_per_episode"]
            rows.append(row)
            by_algo[algo] = r["mean_return"]
        ratio[env_id] = round(by_algo["thick-planet"] / by_algo["planet"], 3) if by_algo["planet"] else None
    result = {"results": rows, "ratio": ratio, "datasets": datasets,
              "setup": {"dataset_steps": steps, "updates": updates, "episodes": episodes, "preset": preset,
                        "seed": seed, "planner": planner or {}, "overrides": overrides or {},
                        "explorer": explorer}}
    Path(out).mkdir(parents=True, exist_ok=True)
    write_json(Path(out) / "zero_shot.json", result, indent=1)
    return result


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
