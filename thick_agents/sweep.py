"""``thick sweep --config sweep.yaml``: a comparison over a grid of preset overrides.

The YAML file (every key but ``env`` and ``grid`` optional; ``thick compare``'s defaults)::

    env: thick/Corridor-v0
    algos: [thick-dreamer]        # thick-dreamer, dreamer, ppo, random
    seeds: 1                      # K (seeds 0..K-1) or a list of seeds
    steps: 800                    # env steps per run
    episodes: 20                  # evaluation episodes per run
    preset: cpu-small
    cpu_recipe: true              # start from config.CPU_RECIPE, as thick compare does
    overrides: {gate_grad: exact} # fields every run of a world-model agent gets
    grid:                         # every combination of these is one grid point
      sparsity_scale: [0.1, 1, 5, 10, 25, 50]
    backend: ray                  # ray (default) or local
    address: null                 # a running Ray cluster to join (default: start Ray here)
    cpus_per_trial: 1
    checkpoint_every: null        # env steps between a trial's Tune checkpoints (default steps // 4)
    out: runs/sweeps/beta         # compare.json, compare.png and the Tune experiment (out/ray/)

Each (grid point, algo, seed) is one run (a Tune trial with the ray backend); its row in
``<out>/compare.json`` carries the grid point under ``overrides`` and the summary is per
(algo, overrides). ``ppo`` and ``random`` read no preset, so they run once per seed whatever the
grid. The file is checked before anything runs: an unknown key, a grid that is not a mapping of
non-empty lists, or a grid point that is not a valid config (``thick_agents.config``: unknown
field, wrong type or range) is one error line that says what is wrong.

Ready examples: ``examples/sweeps/thick_beta.yaml`` (the paper's "How to tune" advice, Suppl. B:
search beta^sparse in {0.1, 1, 5, 10, 25, 50}, one seed) and
``examples/sweeps/thick_target_rate.yaml`` (the adaptive beta's target change rate).
"""
from __future__ import annotations

import itertools
from pathlib import Path

import yaml
from thick_envs import check_env_id

DEFAULTS = {"algos": None, "seeds": 3, "steps": 800, "episodes": 20, "preset": "cpu-small", "cpu_recipe": True,
            "overrides": {}, "backend": "ray", "address": None, "cpus_per_trial": 1, "checkpoint_every": None,
            "out": "runs/sweep", "device": "auto"}
REQUIRED = ("env", "grid")
KEYS = (*REQUIRED, *DEFAULTS)


def read_sweep(path: str | Path) -> dict:
    """The sweep file at ``path``, checked and completed with the defaults (see the module docstring)."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{path} is a folder, not a sweep file (YAML, e.g. examples/sweeps/thick_beta.yaml)")
    if not path.is_file():
        raise FileNotFoundError(f"no sweep file at {path}")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ValueError(f"{path} is not valid YAML: {exc}") from None
    return check_sweep(data, str(path))


def _fail(where: str, message: str):
    raise ValueError(f"{where}: {message}")


def _count(where: str, key: str, value, allow_none: bool = False) -> None:
    if value is None and allow_none:
        return
    if not isinstance(value, int) or isinstance(value, bool) or value < 1:
        _fail(where, f"{key} must be an integer of at least 1, got {value!r}")


def check_sweep(data, where: str = "sweep") -> dict:
    """``data`` (the parsed YAML) with the defaults filled in, or a ValueError/TypeError/KeyError
    naming the key at fault."""
    from thick_agents.compare import ALGOS, BACKENDS, check_trials, plan_trials
    from thick_agents.config import CPU_RECIPE

    if not isinstance(data, dict):
        _fail(where, f"a sweep file holds a mapping of {', '.join(KEYS)}; got {type(data).__name__}")
    unknown = sorted(set(data) - set(KEYS))
    if unknown:
        _fail(where, f"unknown key(s) {unknown}; a sweep file's keys are {', '.join(KEYS)} (preset fields go under "
                     f"overrides: or grid:)")
    missing = [k for k in REQUIRED if k not in data]
    if missing:
        _fail(where, f"missing {' and '.join(missing)} (e.g. env: thick/Corridor-v0, "
                     f"grid: {{sparsity_scale: [1, 10]}})")
    sweep = {**DEFAULTS, **data}
    check_env_id(sweep["env"])
    algos = sweep["algos"] or ["thick-dreamer"]
    if isinstance(algos, str):
        algos = [algos]
    bad = [a for a in algos if a not in ALGOS] if isinstance(algos, list) else [algos]
    if bad:
        _fail(where, f"unknown algos {bad}; choose from {', '.join(ALGOS)}")
    seeds = sweep["seeds"]
    if isinstance(seeds, list):
        if not seeds or any(not isinstance(s, int) or isinstance(s, bool) or s < 0 for s in seeds):
            _fail(where, f"seeds must be a count K (seeds 0..K-1) or a non-empty list of integers >= 0, got {seeds!r}")
        seeds = list(dict.fromkeys(seeds))
    else:
        _count(where, "seeds", seeds)
        seeds = list(range(seeds))
    for key in ("steps", "episodes", "cpus_per_trial"):
        _count(where, key, sweep[key])
    _count(where, "checkpoint_every", sweep["checkpoint_every"], allow_none=True)
    if sweep["backend"] not in BACKENDS:
        _fail(where, f"backend must be {' or '.join(BACKENDS)}, got {sweep['backend']!r}")
    if not isinstance(sweep["cpu_recipe"], bool):
        _fail(where, f"cpu_recipe must be true or false, got {sweep['cpu_recipe']!r}")
    if not isinstance(sweep["overrides"] or {}, dict):
        _fail(where, f"overrides must map preset fields to values, got {sweep['overrides']!r}")
    grid = sweep["grid"]
    if not isinstance(grid, dict) or not grid:
        _fail(where, f"grid must map preset fields to lists of values (e.g. target_change_rate: [0.05, 0.1]), "
                     f"got {grid!r}")
    for key, values in grid.items():
        if not isinstance(values, list) or not values:
            _fail(where, f"grid: {key} must be a non-empty list of values, got {values!r}")
    points = expand_grid(grid)
    overrides = {**(CPU_RECIPE if sweep["cpu_recipe"] else {}), **(sweep["overrides"] or {})}
    try:
        check_trials(plan_trials(algos, seeds, points), sweep["preset"], overrides)
    except (KeyError, TypeError, ValueError) as exc:
        text = exc.args[0] if exc.args else exc
        raise type(exc)(f"{where}: {text}") from None
    return {**sweep, "algos": algos, "seeds": seeds, "overrides": overrides, "points": points}


def expand_grid(grid: dict) -> list[dict]:
    """``{a: [1, 2], b: [x]}`` -> ``[{a: 1, b: x}, {a: 2, b: x}]`` (the file's key order)."""
    keys = list(grid)
    return [dict(zip(keys, values)) for values in itertools.product(*(grid[k] for k in keys))]


def run_sweep(sweep: dict, progress: bool = True) -> dict:
    """Run a checked sweep (``read_sweep``) through ``compare``; returns compare's result."""
    from thick_agents.compare import compare

    return compare(sweep["env"], tuple(sweep["algos"]), sweep["steps"], tuple(sweep["seeds"]), sweep["episodes"],
                   sweep["preset"], sweep["overrides"], sweep["out"], sweep["device"], progress=progress,
                   grid=sweep["points"], backend=sweep["backend"], address=sweep["address"],
                   cpus_per_trial=sweep["cpus_per_trial"], checkpoint_every=sweep["checkpoint_every"])
