"""SB3 baselines tuned and run the rl-zoo3 way (``pip install thick-toolkit[zoo]``).

rl-zoo3 trains SB3 agents on any registered Gymnasium task from a hyper-parameter file; the THICK
tasks register on ``import thick_agents``, so ``--gym-packages thick_agents`` makes them visible:

    python -m rl_zoo3.train --algo ppo --env thick/KeyRoom-Fixed-S5-v0 --gym-packages thick_agents \\
        -conf thick_agents/zoo/ppo.yml --seed 0 --device cpu -f logs/zoo

``ppo.yml`` (shipped next to this file, ``hyperparams("ppo")``) has entries for the MiniHack, Pin
Pad and corridor tasks. ``thick compare --algo zoo:ppo`` puts such a baseline in the same table:

- by default it trains one through ``python -m rl_zoo3.train`` (a subprocess: the zoo's own
  entry point, with its argument parsing and global state kept out of this process) for
  ``--steps`` env steps with ``--seed`` s, logging under ``<out>/zoo/seed_<s>``;
- with ``--zoo-logs DIR`` it trains nothing and reads the runs a user already made with
  ``python -m rl_zoo3.train ... -f DIR``: the newest ``DIR/ppo/<env>_<N>/<env>.zip`` whose
  ``args.yml`` has the seed.

Either way the model is loaded with SB3 and evaluated by ``thick_agents.trials.evaluate_model``
(the same deterministic episodes as every other row). That loop runs the bare task, so the
zoo entry must not ``normalize``, ``frame_stack`` or add an ``env_wrapper``: ``check_entry``
refuses those, saying so.
"""
from __future__ import annotations

from thick_envs.common import require as require_extra

import subprocess
import sys
from pathlib import Path

ZOO_PREFIX = "zoo:"
ZOO_ALGOS = ("zoo:ppo",)
# Hyper-parameters that change what the policy sees or is fed: evaluate_model runs the bare env.
WRAPPING_KEYS = ("normalize", "frame_stack", "env_wrapper", "vec_env_wrapper")


def zoo_algo(name: str) -> str:
    """``zoo:ppo`` -> ``ppo`` (the rl-zoo3 / SB3 algorithm name)."""
    if name not in ZOO_ALGOS:
        raise ValueError(f"unknown rl-zoo3 algorithm {name!r}; choose from {', '.join(ZOO_ALGOS)}")
    return name[len(ZOO_PREFIX):]


def hyperparams(algo: str = "ppo") -> Path:
    """The hyper-parameter file shipped for ``algo`` (``thick_agents/zoo/<algo>.yml``)."""
    path = Path(__file__).with_name(f"{algo}.yml")
    if not path.is_file():
        raise FileNotFoundError(f"no rl-zoo3 hyper-parameter file for {algo!r} in {path.parent}")
    return path


def require() -> None:
    """``MissingExtra`` naming the extra when rl_zoo3 is missing."""
    require_extra("rl_zoo3", "zoo", "the zoo:ppo algorithm (rl-zoo3)")


def _yaml_loader():
    """A safe loader that also reads the zoo's ``!!python/object/apply:collections.OrderedDict``
    (config.yml and args.yml are dumped OrderedDicts) as plain dicts."""
    import yaml

    class ZooLoader(yaml.SafeLoader):
        pass

    def ordered(loader, node):
        if isinstance(node, yaml.MappingNode):                # the long form: {args: [[[key, value], ...]]}
            args = loader.construct_mapping(node, deep=True).get("args", [])
        else:                                                 # the short form: [[[key, value], ...]]
            args = loader.construct_sequence(node, deep=True)
        return dict(args[0]) if args else {}

    ZooLoader.add_constructor("tag:yaml.org,2002:python/object/apply:collections.OrderedDict", ordered)
    return ZooLoader


def read_yaml(path: str | Path) -> dict:
    import yaml

    with open(path) as f:
        return yaml.load(f, Loader=_yaml_loader()) or {}  # noqa: S506 - a SafeLoader subclass


def check_entry(hp: dict, env_id: str, where: str) -> dict:
    """``hp`` if ``evaluate_model`` can evaluate what it trains, else a ValueError saying why."""
    bad = [k for k in WRAPPING_KEYS if hp.get(k)]
    if bad:
        raise ValueError(f"{where}: the rl-zoo3 entry for {env_id} sets {', '.join(bad)}; thick compare evaluates "
                         "every row on the bare env, so remove them (or evaluate that model with rl_zoo3.enjoy)")
    return hp


def entry(env_id: str, conf: str | Path) -> dict:
    """The hyper-parameters rl-zoo3 would use for ``env_id`` from ``conf`` (its ``default``
    entry if the task has none), checked by ``check_entry``."""
    table = read_yaml(conf)
    if env_id not in table and "default" not in table:
        raise ValueError(f"{conf} has no entry for {env_id} (and no 'default'): add one, or pass another "
                         "hyper-parameter file as zoo_conf=...")
    return check_entry(table.get(env_id, table.get("default")), env_id, str(conf))


def env_folder(env_id: str) -> str:
    """rl-zoo3's folder and file name for a task (huggingface_sb3's EnvironmentName: '/' -> '-')."""
    return env_id.replace("/", "-")


def runs_in(log_dir: str | Path, env_id: str, algo: str = "ppo") -> list[dict]:
    """The finished rl-zoo3 runs of ``algo`` on ``env_id`` in the log folder ``log_dir`` (what
    ``-f log_dir`` wrote), oldest first: ``{"seed", "model", "run_id", "n_timesteps", "config"}``."""
    name = env_folder(env_id)
    out = []
    for folder in Path(log_dir, algo).glob(f"{name}_*"):
        run_id = folder.name[len(name) + 1:]
        model, args_yml = folder / f"{name}.zip", folder / name / "args.yml"
        if not run_id.isdigit() or not model.is_file() or not args_yml.is_file():
            continue                                           # unfinished (no final model) or not a zoo run
        args = read_yaml(args_yml)
        if args.get("env") != env_id:
            continue
        config = folder / name / "config.yml"
        out.append({"seed": args.get("seed"), "model": str(model), "run_id": int(run_id),
                    "n_timesteps": args.get("n_timesteps"), "config": read_yaml(config) if config.is_file() else {}})
    return sorted(out, key=lambda r: r["run_id"])


def find_run(log_dir: str | Path, env_id: str, seed: int, algo: str = "ppo") -> dict:
    """The newest finished run with ``seed`` in ``log_dir``; a ValueError saying how to make one."""
    mine = [r for r in runs_in(log_dir, env_id, algo) if r["seed"] == seed]
    if not mine:
        raise ValueError(f"no finished rl-zoo3 {algo} run of {env_id} with seed {seed} in {log_dir}; train one with "
                         f"python -m rl_zoo3.train --algo {algo} --env {env_id} --gym-packages thick_agents "
                         f"-conf {hyperparams(algo) if Path(__file__).with_name(f'{algo}.yml').is_file() else 'FILE'} "
                         f"--seed {seed} -f {log_dir}")
    run = mine[-1]
    check_entry(run["config"], env_id, str(Path(run["model"]).parent / env_folder(env_id) / "config.yml"))
    return run


def train_command(env_id: str, steps: int, seed: int, log_dir: str | Path, conf: str | Path, algo: str = "ppo",
                  device: str = "cpu") -> list[str]:
    """``python -m rl_zoo3.train`` for one run (the zoo's own evaluation callback off: compare evaluates)."""
    return [sys.executable, "-m", "rl_zoo3.train", "--algo", algo, "--env", env_id, "--gym-packages", "thick_agents",
            "-conf", str(conf), "-n", str(int(steps)), "--seed", str(int(seed)), "--device", device,
            "-f", str(log_dir), "--eval-freq", "-1", "--verbose", "0"]


def train(env_id: str, steps: int, seed: int, log_dir: str | Path, conf: str | Path | None = None,
          algo: str = "ppo", device: str = "cpu") -> dict:
    """Train one rl-zoo3 run; returns ``find_run``'s record of it."""
    require()
    conf = Path(conf) if conf is not None else hyperparams(algo)
    entry(env_id, conf)                                        # a clear error before a subprocess starts
    before = {r["run_id"] for r in runs_in(log_dir, env_id, algo)}
    done = subprocess.run(train_command(env_id, steps, seed, log_dir, conf, algo, device), capture_output=True,
                          text=True)
    if done.returncode != 0:
        tail = "\n".join((done.stderr or done.stdout).strip().splitlines()[-8:])
        raise RuntimeError(f"python -m rl_zoo3.train failed (exit {done.returncode}) on {env_id}, seed {seed}:\n{tail}")
    new = [r for r in runs_in(log_dir, env_id, algo) if r["run_id"] not in before and r["seed"] == seed]
    if not new:
        raise RuntimeError(f"rl_zoo3.train exited 0 but left no model for {env_id} in {log_dir}/{algo}")
    return new[-1]


def load(run: dict, algo: str = "ppo"):
    """The SB3 model of a run (``train`` / ``find_run``), on the CPU."""
    from stable_baselines3 import A2C, DQN, PPO

    classes = {"ppo": PPO, "a2c": A2C, "dqn": DQN}
    if algo not in classes:
        raise ValueError(f"loading rl-zoo3 {algo!r} runs is not supported; choose from {', '.join(classes)}")
    return classes[algo].load(run["model"], device="cpu")


def model_for(name: str, env_id: str, steps: int, seed: int, log_dir: str | Path = "runs/zoo",
              logs: str | Path | None = None, conf: str | Path | None = None, device: str = "cpu"):
    """``(model, run)`` for ``thick compare --algo zoo:<algo>``: with ``logs`` the user's finished
    run with ``seed`` (``find_run``), else a new one trained for ``steps`` under ``log_dir``."""
    algo = zoo_algo(name)
    run = find_run(logs, env_id, seed, algo) if logs else train(env_id, steps, seed, log_dir, conf, algo, device)
    return load(run, algo), run


def check_options(env_id: str, logs: str | Path | None = None, conf: str | Path | None = None) -> None:
    """Before anything runs: ``logs`` is a folder, ``conf`` a file with a usable entry for
    ``env_id``, and (when training, without ``logs``) rl_zoo3 imports. ValueErrors say what to do."""
    if logs is not None and not Path(logs).is_dir():
        raise ValueError(f"zoo_logs={logs} is not a folder; give the -f folder of python -m rl_zoo3.train")
    if conf is not None and not Path(conf).is_file():
        raise ValueError(f"zoo_conf={conf} is no such file; give an rl-zoo3 hyper-parameter YAML file")
    if logs is None:
        require()
        entry(env_id, conf if conf is not None else hyperparams("ppo"))
