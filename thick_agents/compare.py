"""``thick compare``: THICK Dreamer vs DreamerV2 vs SB3 PPO on one task, same env-step budget.

Every (algo, seed) run trains from scratch for ``steps`` env steps, then is evaluated
deterministically on ``episodes`` fresh episodes (seeds 10_000 + k, the same for every run).
Results go to ``<out>/compare.json`` after *each* run, so an interrupted comparison keeps what
it has and ``thick compare`` with the same arguments resumes (finished runs are skipped).

Statistics (``thick_agents.stats``, rliable): a run's score is its mean evaluation return; per
algorithm ``summary`` holds the mean ± standard error over seeds (``mean_return``, ``stderr``,
``success_rate``, ``success_stderr``) and, next to them, the interquartile mean ``iqm`` with its
95 % stratified-bootstrap confidence interval ``iqm_ci95: [lo, hi]``. The top-level
``probability_of_improvement`` maps ``"X>Y"`` (X listed before Y) to ``{"p": P(X > Y), "ci95":
[lo, hi]}``; ``statistics`` records the method, the bootstrap ``reps`` and ``seed`` and the
rliable version. The intervals are computed once the runs are done (each per-run save holds the
mean ± s.e. only). Without rliable (the ``stats`` extra) compare still runs: ``iqm``,
``iqm_ci95`` and ``probability_of_improvement`` are null and ``statistics["note"]`` says how to
get them. ``<out>/compare.png``: success rate (mean ± s.e.) and the return's IQM with its 95 %
CI beside its mean ± s.e.

Algorithms: ``thick-dreamer`` and ``dreamer`` (preset + ``overrides``), ``ppo``
(``stable_baselines3.PPO("CnnPolicy")`` at SB3's defaults except ``n_steps = 128`` and
``batch_size = 64``, so that it updates at all within small budgets; it sees the env's
default 64x64 images, NatureCNN's minimum is 36x36), ``random`` (uniform actions, no training).

``CPU_RECIPE``: the overrides of ``cpu-small`` that make the world-model agents learn within
a few hundred steps on 2 cores (``make demo`` and the README comparison use them): update every
2 env steps, learning rates 1e-3, a shorter replay window (the corridor episodes are <= 20
steps) and a faster slow critic. They are a CPU-budget recipe, not the paper's Table 1.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from thick_agents import stats
from thick_agents.atomic import save_figure, write_json
from thick_agents.registry import algo_names
from thick_agents.evaluate import stderr

CPU_RECIPE = dict(train_every=2, lr=1e-3, critic_lr=1e-3, hl_lr=1e-3, slow_target_update=20, actor_ent=0.1,
                  prefill=200, seq_len=16)
WORLD_MODEL_ALGOS = algo_names("dreamer")
ALGOS = (*WORLD_MODEL_ALGOS, "ppo", "random")
EVAL_SEED = 10_000


class UniformRandom:
    """The random baseline with SB3's ``predict``: uniform actions from ``space``, seeded."""

    def __init__(self, space, seed: int = 0):
        import copy

        self.space = copy.deepcopy(space)
        self.space.seed(seed)

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = False):
        return np.asarray([self.space.sample()]), state


def evaluate_model(model, env_id: str, episodes: int, image_size: int | None = None, seed: int = 0) -> dict:
    """Deterministic returns and success rate of ``model`` (anything with SB3's ``predict``, or
    None for uniform random actions, drawn with ``seed``) on ``episodes`` episodes seeded
    ``EVAL_SEED + k`` (``thick eval``'s loop)."""
    import gymnasium as gym

    import thick_envs  # noqa: F401
    from thick_agents.evaluate import evaluate_agent

    if model is None:
        env = gym.make(env_id)
        model = UniformRandom(env.action_space, seed)
        env.close()
    r = evaluate_agent(model, env_id, episodes, EVAL_SEED, deterministic=True, image_size=image_size)
    return {k: r[k] for k in ("returns", "mean_return", "success_rate")}


def train_one(algo: str, env_id: str, steps: int, seed: int, preset: str, overrides: dict, device: str = "auto"):
    """Train one agent for ``steps`` env steps; returns ``(model, image_size)`` (None for random)."""
    if algo == "random":
        return None, None
    if algo == "ppo":
        from stable_baselines3 import PPO

        import thick_envs  # noqa: F401

        model = PPO("CnnPolicy", env_id, n_steps=128, batch_size=64, seed=seed, device="cpu", verbose=0)
        return model.learn(steps), None
    from thick_agents.train import algo_class

    agent = algo_class(algo)(env_id, preset=preset, seed=seed, device=device, verbose=0, **overrides)
    agent.learn(steps)
    return agent, agent.cfg.image_size


def summarise(runs: list[dict], intervals: bool = False, reps: int = stats.REPS, seed: int = stats.SEED) -> list[dict]:
    """Mean ± standard error over seeds, per algorithm, in first-seen order; with ``intervals``
    also the return's IQM and its 95 % stratified-bootstrap CI (``iqm``, ``iqm_ci95``; None
    without rliable)."""
    out = []
    for algo in dict.fromkeys(r["algo"] for r in runs):
        mine = [r for r in runs if r["algo"] == algo]
        ret, suc = [r["mean_return"] for r in mine], [r["success_rate"] for r in mine]
        out.append({"algo": algo, "n_seeds": len(mine), "mean_return": float(np.mean(ret)), "stderr": stderr(ret),
                    "success_rate": float(np.mean(suc)), "success_stderr": stderr(suc),
                    "train_s": float(np.mean([r["train_s"] for r in mine]))})
    if intervals:
        iqm = stats.iqm_intervals(stats.score_matrices(runs), reps, seed) if stats.available() else {}
        for s in out:
            s.update(iqm.get(s["algo"], {"iqm": None, "iqm_ci95": None}))
    return out


def statistics_note(reps: int = stats.REPS, seed: int = stats.SEED) -> dict:
    """compare.json's ``statistics``: how the intervals were computed (or why they are missing)."""
    if not stats.available():
        return {"rliable": None, "note": stats.INSTALL_HINT}
    return {"rliable": stats.version(), "method": stats.METHOD, "confidence": stats.CONFIDENCE, "reps": reps,
            "seed": seed}


def report(setup: dict, runs: list[dict], intervals: bool = True, reps: int = stats.REPS,
           seed: int = stats.SEED) -> dict:
    """compare.json's content: ``setup``, the runs, the per-algorithm summary and (``intervals``)
    the probability-of-improvement table and the ``statistics`` note."""
    doc = {**setup, "runs": runs, "summary": summarise(runs, intervals, reps, seed)}
    if intervals:
        poi = stats.improvement_probabilities(stats.score_matrices(runs), reps, seed) if stats.available() else None
        doc.update(probability_of_improvement=poi, statistics=statistics_note(reps, seed))
    return doc


def plot_comparison(summary: list[dict], out: Path, title: str) -> Path:
    """Success rate (mean ± s.e.) and, where ``summary`` has them, the return's IQM with its 95 %
    CI (bar: the interval, tick: the IQM) beside its mean ± s.e. (dot and whiskers)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [s["algo"] for s in summary]
    colors = [plt.get_cmap("tab10")(i % 10) for i in range(len(names))]
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(10, 3.4), dpi=100)
    ax.bar(names, [s["success_rate"] for s in summary], yerr=[s["success_stderr"] for s in summary], capsize=6,
           color=colors)
    for i, s in enumerate(summary):
        ax.text(i, s["success_rate"] + s["success_stderr"] + 0.02, f"{s['success_rate']:.2f}", ha="center")
    ax.set_ylim(0, 1.15)
    ax.set_ylabel("success rate (mean ± s.e. over seeds)")
    ax.tick_params(axis="x", labelsize=8)
    for i, s in enumerate(summary):
        y = len(summary) - 1 - i
        if s.get("iqm_ci95") is not None:
            lo, hi = s["iqm_ci95"]
            bx.barh(y, max(hi - lo, 1e-3), left=lo, height=0.5, color=colors[i], alpha=0.6,
                    label="IQM, 95% CI (stratified bootstrap)" if i == 0 else None)
            bx.plot([s["iqm"]] * 2, [y - 0.25, y + 0.25], color="k", lw=2)
        bx.errorbar(s["mean_return"], y - 0.4, xerr=s["stderr"], fmt="o", color="0.3", ms=4, capsize=3,
                    label="mean ± s.e." if i == 0 else None)
    bx.set_yticks(range(len(summary)), names[::-1], fontsize=8)
    bx.set_ylim(-0.8, len(summary) - 0.5)
    bx.set_xlabel("return: a run's mean evaluation return over seeds")
    bx.legend(fontsize=7, loc="best")
    if summary and summary[0].get("iqm_ci95") is None:
        bx.set_title(stats.INSTALL_HINT.split(":")[1].strip() + " for the IQM's 95% CI", fontsize=7)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    save_figure(fig, out)
    plt.close(fig)
    return out


def compare(env_id: str = "thick/Corridor-v0", algos=ALGOS, steps: int = 800, seeds=(0, 1, 2),
            episodes: int = 20, preset: str = "cpu-small", overrides: dict | None = None, out: str = "runs/compare",
            device: str = "auto", progress: bool = True) -> dict:
    from tqdm import tqdm

    bad = sorted(set(algos) - set(ALGOS))
    if bad:
        raise ValueError(f"unknown algorithms {bad}; choose from {', '.join(ALGOS)}")
    overrides = dict(CPU_RECIPE if overrides is None else overrides)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "compare.json"
    setup = {"env": env_id, "steps": steps, "episodes": episodes, "preset": preset, "overrides": overrides}
    runs, previous = [], {}
    if path.exists():
        previous = json.loads(path.read_text())
        if {k: previous.get(k) for k in setup} == setup:
            runs = previous["runs"]                                          # resume
    done = {(r["algo"], r["seed"]) for r in runs}
    todo = [(a, s) for s in seeds for a in algos if (a, s) not in done]
    for algo, seed in tqdm(todo, desc=f"compare on {env_id}", disable=not progress):
        start = time.perf_counter()
        model, size = train_one(algo, env_id, steps, seed, preset, overrides, device)
        train_s = time.perf_counter() - start
        result = evaluate_model(model, env_id, episodes, size, seed)
        runs.append({"algo": algo, "seed": seed, "train_s": round(train_s, 1), **result})
        write_json(path, report(setup, runs, intervals=False), indent=1)  # atomic: nothing half-written
    mine = [r for r in runs if r["algo"] in algos and r["seed"] in seeds]
    result = report(setup, mine)
    if todo or previous.get("statistics") != result["statistics"]:        # the intervals, once per new result
        write_json(path, result if len(mine) == len(runs) else report(setup, runs), indent=1)
    png = plot_comparison(result["summary"], out / "compare.png", f"{env_id}, {steps} env steps, {len(seeds)} seeds")
    return {**result, "runs": runs, "json": str(path), "png": str(png)}
