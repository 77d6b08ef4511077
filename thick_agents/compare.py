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

Algorithms (how one trial trains and is evaluated: ``thick_agents/trials.py``, which both
backends run): ``thick-dreamer`` and ``dreamer`` (preset + ``overrides``), ``zoo:ppo`` (SB3 PPO
trained by rl-zoo3 from ``thick_agents/zoo/ppo.yml``, or read from a zoo log folder; see
``thick_agents.zoo``; not in the default list, it needs the ``zoo`` extra), ``ppo``
(``stable_baselines3.PPO("CnnPolicy")`` at SB3's defaults except ``n_steps = 128`` and
``batch_size = 64``, so that it updates at all within small budgets; it sees the env's
default 64x64 images, NatureCNN's minimum is 36x36), ``ppo:features`` and ``ppo:subgoals`` (the
same PPO with ``"MlpPolicy"`` on ``ThickFeatures`` / ``ThickSubgoals`` observations of the world
model ``wrapper["model"]``, a ``thick train-world-model`` checkpoint or an agent zip; with
``wrapper`` given, ``ppo`` brings its ``ppo:features`` row, and ``ppo:subgoals`` where
``wrapper["subgoals"]``), ``random`` (uniform actions, no training).

``CPU_RECIPE`` (``thick_agents.config``): the overrides of ``cpu-small`` that make the world-model agents learn within
a few hundred steps on 2 cores (``make demo`` and the corridor comparison in docs/results/compare.md use them): update every
2 env steps, learning rates 1e-3, a shorter replay window (the corridor episodes are <= 20
steps) and a faster slow critic. They are a CPU-budget recipe, not the paper's Table 1.

Sweeps (``thick sweep``, ``thick_agents/sweep.py``): a ``grid`` of preset overrides; every row
carries its grid point under ``overrides`` ({} for a plain comparison, and for ``ppo`` and
``random``, which read no preset), and the summary is per (algo, overrides). Backends: ``local``
(the default: one run after another in this process, no Ray needed) or ``ray`` (each run one
Ray Tune trial, ``thick_agents/ray_tune.py``); both write the same rows to the same file.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from thick_agents import stats
from thick_agents.atomic import save_figure, write_json
from thick_agents.config import CPU_RECIPE, load_preset
from thick_agents.data.datasets import read_metadata
from thick_agents.evaluate import stderr
from thick_agents.ray_tune import run_trials
from thick_agents.train import check_online_dataset
from thick_agents.trials import ALGOS, WORLD_MODEL_ALGOS, WRAPPED_PPO, WRAPPER_OPTIONS, run_one
# re-exported: compare's names for one trial's code, which lives in trials.py (shared with the Ray backend)
from thick_agents.trials import EVAL_SEED, PPO_KWARGS, UniformRandom, evaluate_model, result_row, train_one  # noqa: F401
from thick_agents.zoo import ZOO_ALGOS, check_options

# Without --algo: the paper's comparison (THICK Dreamer vs its flat baseline) and the two references;
# director and plan2explore (an explorer: it ignores the task reward) run when named.
DEFAULT_ALGOS = ("thick-dreamer", "dreamer", "ppo", "random")
BACKENDS = ("local", "ray")

def with_wrapped_ppo(algos, wrapper: dict | None) -> tuple[str, ...]:
    """``algos`` with, where a ``wrapper`` (world model) is given and ``ppo`` is listed, the rows on its
    observations right after it: ``ppo:features`` and, with ``wrapper["subgoals"]``, ``ppo:subgoals``."""
    out = []
    for algo in algos:
        out.append(algo)
        if algo == "ppo" and wrapper and wrapper.get("model"):
            out += ["ppo:features"] + (["ppo:subgoals"] if wrapper.get("subgoals") else [])
    return tuple(dict.fromkeys(out))


def wrapper_setup(wrapper: dict | None) -> dict | None:
    """compare.json's ``wrapper``: the world model (resolved path and sha256) and the subgoal
    options, so that rows of another model are never mixed in."""
    if not wrapper or not wrapper.get("model"):
        return None
    from thick_agents.sb3.wrappers import load_world_model

    _, source = load_world_model(wrapper["model"])
    return {"model": source["path"], "sha256": source["sha256"],
            **{k: wrapper[k] for k in WRAPPER_OPTIONS if wrapper.get(k) is not None}}


def overrides_key(overrides: dict | None) -> str:
    """A run's grid point as one canonical string (rows of one (algo, overrides) group match)."""
    return json.dumps(overrides or {}, sort_keys=True)


def run_key(run: dict) -> tuple:
    """What identifies a run: (algo, seed, grid point). Rows written before sweeps had no
    ``overrides`` key: they are the empty grid point."""
    return run["algo"], run["seed"], overrides_key(run.get("overrides"))


def plan_trials(algos, seeds, grid=None) -> list[tuple[str, int, dict]]:
    """Every (algo, seed, grid point) to run. A grid point overrides preset fields, which only
    the world-model agents read: ``ppo`` and ``random`` run once per seed (point ``{}``)."""
    points = [dict(p) for p in (grid or [{}])]
    out = []
    for point in points:
        for seed in seeds:
            for algo in algos:
                trial = (algo, seed, point if algo in WORLD_MODEL_ALGOS else {})
                if trial not in out:
                    out.append(trial)
    return out


def summarise(runs: list[dict], intervals: bool = False, reps: int = stats.REPS, seed: int = stats.SEED) -> list[dict]:
    """Mean ± standard error over seeds, per (algorithm, grid point ``overrides``), in first-seen
    order; with ``intervals`` also the return's IQM and its 95 % stratified-bootstrap CI (``iqm``,
    ``iqm_ci95``; None without rliable)."""
    out = []
    for algo, key in dict.fromkeys((r["algo"], overrides_key(r.get("overrides"))) for r in runs):
        mine = [r for r in runs if r["algo"] == algo and overrides_key(r.get("overrides")) == key]
        ret, suc = [r["mean_return"] for r in mine], [r["success_rate"] for r in mine]
        out.append({"algo": algo, "overrides": json.loads(key), "n_seeds": len(mine),
                    "mean_return": float(np.mean(ret)), "stderr": stderr(ret), "success_rate": float(np.mean(suc)),
                    "success_stderr": stderr(suc),
                    "train_s": float(np.mean([r["train_s"] for r in mine]))})
    if intervals:
        iqm = stats.iqm_intervals(stats.score_matrices(by_group(runs)), reps, seed) if stats.available() else {}
        for s in out:
            s.update(iqm.get(group_label(s), {"iqm": None, "iqm_ci95": None}))
    return out


def group_label(s: dict) -> str:
    """``algo``, or ``algo key=value ...`` for a sweep's grid point (a summary entry or a run)."""
    return " ".join([s["algo"], *(f"{k}={v}" for k, v in (s.get("overrides") or {}).items())])


def by_group(runs: list[dict]) -> list[dict]:
    """The runs with ``algo`` set to their group's label: the statistics compare the groups."""
    return [{**r, "algo": group_label(r)} for r in runs]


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
        poi = (stats.improvement_probabilities(stats.score_matrices(by_group(runs)), reps, seed)
               if stats.available() else None)
        doc.update(probability_of_improvement=poi, statistics=statistics_note(reps, seed))
    return doc


def plot_comparison(summary: list[dict], out: Path, title: str) -> Path:
    """Success rate (mean ± s.e.) and, where ``summary`` has them, the return's IQM with its 95 %
    CI (bar: the interval, tick: the IQM) beside its mean ± s.e. (dot and whiskers)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [group_label(s) for s in summary]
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
    ends = [v for s in summary for v in (*(s.get("iqm_ci95") or ()), s["mean_return"] - s["stderr"],
                                         s["mean_return"] + s["stderr"])]
    pad = 0.06 * (max(ends) - min(ends)) or 0.05     # bars are sticky at their left end: pad by hand
    bx.set_xlim(min(ends) - pad, max(ends) + pad)
    bx.set_yticks(range(len(summary)), names[::-1], fontsize=8)
    bx.set_ylim(-0.8, len(summary) - 0.5)
    bx.set_xlabel("return: a run's mean evaluation return over seeds")
    bx.legend(fontsize=7, loc="best")
    if summary and summary[0].get("iqm_ci95") is None:
        bx.set_title("pip install thick-toolkit[stats] for the IQM's 95% CI", fontsize=7)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    save_figure(fig, out)
    plt.close(fig)
    return out


def compare(env_id: str = "thick/Corridor-v0", algos=DEFAULT_ALGOS, steps: int = 800, seeds=(0, 1, 2),
            episodes: int = 20, preset: str = "cpu-small", overrides: dict | None = None, out: str = "runs/compare",
            device: str = "auto", progress: bool = True, grid: list[dict] | None = None, backend: str = "local",
            address: str | None = None, cpus_per_trial: int = 1, checkpoint_every: int | None = None,
            zoo_logs: str | None = None, zoo_conf: str | None = None, dataset: str | None = None,
            wrapper: dict | None = None) -> dict:
    """Train and evaluate every (algo, seed, grid point); ``grid``: a list of preset overrides
    (``thick sweep``), each applied on top of ``overrides`` for the world-model agents.
    ``backend="local"`` runs them one after another in this process; ``"ray"`` runs each as one
    Ray Tune trial (``thick_agents/ray_tune.py``: ``address`` joins a running cluster,
    ``cpus_per_trial`` CPUs each, a Tune checkpoint every ``checkpoint_every`` env steps).
    Either way the rows land in ``<out>/compare.json``, keyed by (algo, seed, overrides).
    ``zoo:ppo`` rows (``thick_agents.zoo``) train through rl-zoo3 with ``zoo_conf`` (default: the
    shipped ``thick_agents/zoo/ppo.yml``), logging under ``<out>/zoo``, or, with ``zoo_logs``,
    evaluate the finished zoo runs found there. ``dataset`` (a ``thick collect`` folder of
    ``env_id``): every world-model agent's replay starts with it (see ``train_one``); it is part
    of the setup, so rows from another dataset are never mixed in. ``wrapper``: ``{"model": PATH,
    "subgoals": bool, "subgoal_bonus", "reach_threshold", "simulations"}`` for ``ppo:features`` /
    ``ppo:subgoals`` (module docstring); the model and options are part of the setup too."""
    from tqdm import tqdm

    algos = with_wrapped_ppo(algos, wrapper)
    if set(algos) & set(WRAPPED_PPO) and not (wrapper or {}).get("model"):
        raise ValueError(f"{', '.join(a for a in algos if a in WRAPPED_PPO)} need a world model: "
                         "wrapper={'model': PATH}")

    bad = sorted(set(algos) - set(ALGOS) - set(ZOO_ALGOS))
    if bad:
        raise ValueError(f"unknown algorithms {bad}; choose from {', '.join(ALGOS + ZOO_ALGOS)}")
    if set(algos) & set(ZOO_ALGOS):
        if backend == "ray":
            raise ValueError("zoo:ppo trains through rl-zoo3's own subprocess: run it with backend='local'")
        check_options(env_id, zoo_logs, zoo_conf)
    elif zoo_logs is not None or zoo_conf is not None:
        raise ValueError("zoo_logs=... and zoo_conf=... are for algos=['zoo:ppo']")
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; choose {' or '.join(BACKENDS)}")
    if backend == "ray" and set(algos) & set(WRAPPED_PPO):
        raise ValueError("ppo:features / ppo:subgoals run with backend='local'")
    overrides = dict(CPU_RECIPE if overrides is None else overrides)
    if dataset is not None:
        check_online_dataset(dataset, env_id)
        dataset = str(dataset)
    trials = plan_trials(algos, seeds, grid)
    check_trials(trials, preset, overrides, dataset)  # a bad field or dataset fails here, before anything runs
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "compare.json"
    setup = {"env": env_id, "steps": steps, "episodes": episodes, "preset": preset, "overrides": overrides,
             "dataset": dataset}
    if set(algos) & set(WRAPPED_PPO):
        from thick_agents.trials import wrapped_ppo_env

        setup["wrapper"] = wrapper_setup(wrapper)
        for algo in (a for a in algos if a in WRAPPED_PPO):   # a model of another task fails here, before any run
            wrapped_ppo_env(algo, env_id, wrapper).close()
    runs, previous = [], {}
    if path.exists():
        previous = json.loads(path.read_text())
        if {k: previous.get(k) for k in setup} == setup:
            runs = [{**r, "overrides": r.get("overrides") or {}} for r in previous["runs"]]  # resume
    done = {run_key(r) for r in runs}
    todo = [t for t in trials if trial_key(t) not in done]

    def record(row: dict) -> None:
        runs.append(row)
        write_json(path, report(setup, runs, intervals=False), indent=1)  # atomic: nothing half-written

    if backend == "ray" and todo:
        run_trials(todo, setup, out, record, device=device, address=address, cpus_per_trial=cpus_per_trial,
                   checkpoint_every=checkpoint_every, progress=progress)
    else:
        for algo, seed, point in tqdm(todo, desc=f"compare on {env_id}", disable=not progress or not todo):
            record(run_one(algo, env_id, steps, seed, preset, {**overrides, **point}, episodes, device, point,
                           zoo=dict(log_dir=out / "zoo", logs=zoo_logs, conf=zoo_conf), dataset=dataset,
                           wrapper=wrapper if algo in WRAPPED_PPO else None))
    wanted = {trial_key(t) for t in trials}
    mine = [r for r in runs if run_key(r) in wanted]
    result = report(setup, mine)
    if todo or previous.get("statistics") != result["statistics"]:        # the intervals, once per new result
        write_json(path, result if len(mine) == len(runs) else report(setup, runs), indent=1)
    png = plot_comparison(result["summary"], out / "compare.png", f"{env_id}, {steps} env steps, {len(seeds)} seeds")
    return {**result, "runs": runs, "json": str(path), "png": str(png)}



def trial_key(trial: tuple[str, int, dict]) -> tuple:
    """``run_key`` of a planned (algo, seed, grid point)."""
    algo, seed, point = trial
    return run_key({"algo": algo, "seed": seed, "overrides": point})


def check_trials(trials, preset: str, overrides: dict, dataset: str | None = None) -> None:
    """Every world-model trial's preset + overrides + grid point is a valid config
    (``thick_agents.config`` raises one line naming a bad field or value) and, with a
    ``dataset``, uses the image size of the dataset's images (checked before any run, not when
    the first world-model run reads it)."""
    size = read_metadata(dataset).get("image_size") if dataset is not None else None
    for point in dict.fromkeys(overrides_key(p) for a, _, p in trials if a in WORLD_MODEL_ALGOS):
        want = load_preset(preset, **{**overrides, **json.loads(point)}).image_size
        if size is not None and size != want:
            raise ValueError(f"dataset={dataset} holds {size} px images; the world-model agents use {want} px "
                             f"(collect with image_size={want} or pass overrides={{'image_size': {size}}})")
