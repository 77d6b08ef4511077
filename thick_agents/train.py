"""``thick train`` and ``thick enjoy``: rl-zoo-like entry points for the agents.

``train`` builds an agent from a preset (``--set key=value`` overrides any field), trains
it with SB3 callbacks (periodic evaluation, checkpoints with replay) and a progress bar,
and writes into ``logdir``::

    model.zip            the agent (SB3 zip, loads without pickle)
    replay/              its replay, resumable
    checkpoints/         periodic agent checkpoints
    evaluations.npz      SB3 EvalCallback results; learning_curve.png drawn from them
    <algo>_1/            TensorBoard logs (SB3 logger; stdout and tensorboard, no csv)

Ctrl-C saves the agent and its replay before stopping; ``--resume`` continues a run.
"""
from __future__ import annotations

import json
import sys
import zipfile
from pathlib import Path

import numpy as np
from thick_envs import check_env_id  # noqa: F401  (also re-exported as thick_agents.train.check_env_id)

from thick_agents.atomic import deferred_interrupt, save_figure, write_json
from thick_agents.config import load_preset
from thick_agents.data.datasets import read_metadata
from thick_agents.errors import as_disk_full, finish_after
from thick_agents.registry import ALGORITHMS, algo_class, class_by_name, spec  # noqa: F401 (algo_class re-exported)
from thick_agents.runs import RUN_FORMAT, RUN_VERSION, ResumableEvalCallback, RunCheckpoint, RunDir, warn

ALGOS = {name: s.class_name for name, s in ALGORITHMS.items()}  # kept for scripts that read it


def status(message: str) -> None:
    """A line about the run (resumed, replay initialised, interrupted) on stderr, so that a
    command's --json output on stdout stays one JSON object."""
    print(message, file=sys.stderr)


def load_agent(path: str | Path, env=None, device: str = "auto"):
    """Load any THICK toolkit agent zip, whatever its class."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no agent checkpoint at {path}")
    try:
        with zipfile.ZipFile(path) as archive:
            fmt = json.loads(archive.read("data")).get("_thick_format") or {}
    except (zipfile.BadZipFile, KeyError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path} is not a readable agent checkpoint: {exc}") from exc
    name = fmt.get("algo") if isinstance(fmt, dict) else None
    if name not in ALGOS.values():
        raise ValueError(f"{path} is not a THICK toolkit agent (algo {name!r})")
    return class_by_name(name).load(path, env=env, device=device)


def plot_learning_curve(evaluations: Path, out: Path, title: str) -> Path | None:
    """Mean ± std of evaluation returns over env steps, from SB3's evaluations.npz."""
    if not evaluations.exists():
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data = np.load(evaluations)
    steps, results = data["timesteps"], data["results"]
    mean, std = results.mean(1), results.std(1)
    fig, ax = plt.subplots(figsize=(6, 3.5), dpi=100)
    ax.plot(steps, mean, marker="o", label="agent (deterministic)")
    ax.fill_between(steps, mean - std, mean + std, alpha=0.25)
    ax.set_xlabel("env steps")
    ax.set_ylabel("evaluation return")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    save_figure(fig, out)
    plt.close(fig)
    return out


def train_agent(algo: str, env_id: str, preset: str = "cpu-small", steps: int = 10_000, seed: int = 0,
                logdir: str = "runs/train", device: str = "auto", overrides: dict | None = None, n_envs: int = 1,
                eval_every: int = 2000, eval_episodes: int = 5, checkpoint_every: int = 5000, resume: bool = False,
                progress_bar: bool = True, verbose: int = 1, overwrite: bool = False, dataset: str | None = None,
                callbacks: list | None = None) -> dict:
    """Train ``algo`` on ``env_id`` into the run folder ``logdir`` (``runs.py``): consistent
    checkpoints of agent and replay, ``resume`` from the newest after any kill, and a new run
    refused in a folder that holds another unless ``overwrite``.

    ``dataset`` (a ``thick collect`` folder): the replay starts with its episodes (the paper's
    PinPad protocol), copied into the run's ``replay/`` so that checkpoints and ``resume`` hold
    them too; the dataset folder is only read. Its transitions count toward the random prefill;
    then ``steps`` env steps are learned online. A resumed run's replay already holds them.
    ``callbacks``: SB3 callbacks run after the evaluation and checkpoint ones."""
    import gymnasium as gym
    from stable_baselines3.common.callbacks import CallbackList
    from stable_baselines3.common.monitor import Monitor

    _check_counts(steps=steps, n_envs=n_envs, eval_every=eval_every, eval_episodes=eval_episodes,
                  checkpoint_every=checkpoint_every)
    cls = algo_class(algo)
    check_env_id(env_id)  # an unknown id, preset or field fails here, before anything is written
    if not resume:
        load_preset(preset, **(overrides or {}))
    run = RunDir(logdir)
    settings = {"algo": algo, "env_id": env_id, "preset": preset, "overrides": overrides or {}, "seed": seed,
                "steps": steps}
    if dataset is not None:
        if not resume:            # a resumed run's replay/ holds the dataset already
            check_online_dataset(dataset, env_id, logdir)
        settings["dataset"] = str(dataset)
    # the lock is held for the run's life (a second run into this folder is refused); a full disk
    # anywhere in it is one line naming the checkpoint that was kept
    with run.locked(), run.on_full_disk():
        manifest = run.read_manifest() if resume else None
        agent = checkpoint = None
        if resume:
            run.remove_temporaries()
            if manifest is None:
                if not run.model_path.exists():
                    raise FileNotFoundError(f"resume=True: {logdir} holds no run (no run.json); start one without "
                                            f"resume=True")
                agent, checkpoint = _resume_legacy(cls, run, settings, n_envs, device)
            else:
                run.check_resume(manifest, settings)
                image_size = _config_image_size(manifest)
                agent, checkpoint, dropped = run.restore(
                    cls, manifest, lambda: _make_train_env(env_id, image_size, n_envs, seed), device)
                if agent is None:
                    status(f"resume: {logdir} has no checkpoint yet; starting its run again from step 0")
                    preset, overrides, seed = manifest["preset"], manifest["overrides"], manifest["seed"]
                    run.start({**settings, "preset": preset, "overrides": overrides, "seed": seed}, overwrite=True)
                else:
                    lost = f"; dropped {dropped['steps']} steps recorded after it" if dropped["steps"] else ""
                    status(f"resume: continuing {logdir} from its checkpoint at step {checkpoint['step']} "
                          f"({checkpoint['model']}){lost}")
        else:
            run.start(settings, overwrite=overwrite)
        if agent is None:
            agent = cls(env_id, preset=preset, n_envs=n_envs, seed=seed, device=device, tensorboard_log=str(logdir),
                        verbose=verbose, **(overrides or {}))
            if dataset is not None:      # read the dataset (never attached), then copy it into the run's replay/
                agent.load_replay_buffer(dataset, attach=False)
                status(f"replay initialised from {dataset}: {agent.replay.num_episodes} episodes, "
                      f"{agent.dataset_steps} transitions")
            agent.replay.attach(run.replay_dir)
        else:
            agent.tensorboard_log, agent.verbose = str(logdir), verbose
            if dataset is not None:
                status(f"resume: the run's replay/ already holds the dataset it started from; dataset={dataset} is not "
                      f"read again")
        if agent.num_timesteps >= steps:
            status(f"the run already has {agent.num_timesteps} of the {steps} steps asked for; nothing to do")
        remaining = max(steps - agent.num_timesteps, 0)
        eval_env = Monitor(gym.make(env_id, image_size=agent.cfg.data.image_size))
        callbacks = CallbackList([
            ResumableEvalCallback(eval_env, logdir, history_upto=agent.num_timesteps if checkpoint else None,
                                  n_eval_episodes=eval_episodes, eval_freq=max(eval_every // n_envs, 1),
                                  best_model_save_path=None, deterministic=True, verbose=0),
            RunCheckpoint(run, save_freq=max(checkpoint_every // n_envs, 1), name_prefix=algo),
            *(callbacks or []),
        ])
        interrupted, failure = False, None
        try:
            if remaining:
                agent.learn(remaining, callback=callbacks, progress_bar=progress_bar, reset_num_timesteps=checkpoint is None,
                            tb_log_name=algo)
        except KeyboardInterrupt:
            interrupted = True
            status(f"\ninterrupted at {agent.num_timesteps} steps: saving the agent and its replay")
        except BaseException as exc:
            failure = exc
        try:
            # the final save, also after a failure, except a full disk's: there the newest checkpoint
            # stays the run's, as it is (another save would only fail again)
            if failure is None or as_disk_full(failure) is None:
                with deferred_interrupt() as pending:       # a second Ctrl-C must not cut the final save short
                    run.save_checkpoint(agent, run.model_path)
                interrupted = interrupted or bool(pending)
            if failure is not None:
                raise failure
            curve = plot_learning_curve(run.evaluations, run.logdir / "learning_curve.png",
                                        f"{type(agent).__name__} on {env_id} ({agent.cfg.name})")
        finally:
            eval_env.close()
        return {"model": str(run.model_path), "replay": str(run.replay_dir), "steps": agent.num_timesteps,
                "updates": agent._n_updates, "learning_curve": str(curve) if curve else None,
                "interrupted": interrupted, "agent": agent}


def check_online_dataset(dataset, env_id: str, logdir=None) -> None:
    """``dataset`` for an online agent (``train_agent``, ``compare``): a dataset folder of
    ``env_id``, not the run's own replay (``logdir``'s)."""
    path = Path(dataset)
    if not path.is_dir():
        raise FileNotFoundError(f"dataset={path}: no dataset folder there (make one with `thick collect`)")
    if logdir is not None and path.resolve() == (Path(logdir) / "replay").resolve():
        raise ValueError(f"dataset={path} is this run's own replay folder; pass a `thick collect` dataset")
    meta = read_metadata(path)
    if meta.get("env_id") and meta["env_id"] != env_id:
        raise ValueError(f"dataset {path} was collected on {meta['env_id']}, not {env_id}")


def _config_image_size(manifest: dict) -> int:
    return load_preset(manifest["preset"], **(manifest.get("overrides") or {})).image_size


def _resume_legacy(cls, run, settings: dict, n_envs: int, device: str):
    """A run folder from before run.json: its model.zip and every episode in replay/."""
    warn(f"{run.logdir} has no run.json (an older run): resuming from model.zip with all of replay/")
    agent = cls.load(run.model_path, device=device)
    agent.set_env(_make_train_env(settings["env_id"], agent.cfg.data.image_size, n_envs, agent.seed or 0))
    if run.replay_dir.is_dir():
        agent.load_replay_buffer(run.replay_dir)
    else:
        agent.replay.attach(run.replay_dir)
    write_json(run.manifest_path, {"format": RUN_FORMAT, "version": RUN_VERSION, **settings, "preset": agent.preset,
                                   "checkpoint": None})
    return agent, {"step": agent.num_timesteps, "model": "model.zip"}


def _check_counts(**counts) -> None:
    """Counts the user gives must be at least 1: one line naming the parameter otherwise."""
    for name, value in counts.items():
        if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < 1:
            raise ValueError(f"{name} must be an integer of at least 1, got {value!r}")


def train_offline(algo: str, env_id: str, dataset: str, preset: str = "cpu-small", updates: int = 1000, seed: int = 0,
                  logdir: str = "runs/offline", device: str = "auto", overrides: dict | None = None,
                  checkpoint_every: int = 500, progress_bar: bool = True, verbose: int = 1,
                  overwrite: bool = False) -> dict:
    """Train a planner's world model on a dataset only (the paper's zero-shot set-up, Sec. 3.3).
    A ``logdir`` that already holds an agent is refused unless ``overwrite``."""
    from stable_baselines3.common.callbacks import BaseCallback

    cls = algo_class(algo)
    if spec(algo).kind != "planner":
        raise ValueError(f"dataset=... trains a planner offline; algo={algo!r} learns online (use thick-planet or "
                         f"planet)")
    meta = read_metadata(dataset)
    if meta.get("env_id") and meta["env_id"] != env_id:
        raise ValueError(f"dataset {dataset} was collected on {meta['env_id']}, not {env_id}")
    logdir = Path(logdir)
    model_path = logdir / "model.zip"
    with RunDir(logdir).locked():  # one process at a time in the folder
        if model_path.exists() and not overwrite:
            raise ValueError(f"{logdir} already holds an agent (model.zip); pass overwrite=True to replace it, or "
                             f"choose another logdir=...")
        (logdir / "checkpoints").mkdir(parents=True, exist_ok=True)
        agent = cls(env_id, preset=preset, seed=seed, device=device, tensorboard_log=str(logdir), verbose=verbose,
                    **(overrides or {}))

        class OfflineCheckpoint(BaseCallback):
            """Save the agent every ``checkpoint_every`` updates (SB3's CheckpointCallback names
            files by env steps, which stay 0 offline)."""

            def _on_step(self) -> bool:
                if checkpoint_every and self.n_calls % checkpoint_every == 0:
                    self.model.save(logdir / "checkpoints" / f"{algo}_{self.n_calls}_updates.zip")
                return True

        interrupted, failure = False, None
        try:
            agent.learn_offline(dataset, updates, callback=OfflineCheckpoint(), log_interval=max(min(updates // 20, 100), 1),
                                tb_log_name=f"{algo}_offline", progress_bar=progress_bar)
        except KeyboardInterrupt:
            interrupted = True
            status(f"\ninterrupted after {agent._n_updates} updates: saving the agent")
        except BaseException as exc:
            failure = exc
        def disk_full(full):                   # a full disk: the checkpoints stay as they are
            saved = sorted((logdir / "checkpoints").glob(f"{algo}_*_updates.zip"), key=lambda p: int(p.stem.split("_")[-2]))
            kept = f"the newest checkpoint, {saved[-1]}, whole" if saved else "no checkpoint yet"
            return full.with_context(kept=kept, then="free some space, then the same command with overwrite=True "
                                                     "trains again")

        finish_after(failure, lambda: agent.save(model_path), disk_full)
        return {"model": str(model_path), "updates": agent._n_updates, "dataset": str(dataset),
                "interrupted": interrupted, "agent": agent}


def _make_train_env(env_id: str, image_size: int, n_envs: int, seed: int):
    from stable_baselines3.common.env_util import make_vec_env

    return make_vec_env(env_id, n_envs=n_envs, seed=seed, env_kwargs={"image_size": image_size})


def enjoy(model: str, env_id: str | None = None, episodes: int = 1, out: str | None = None, seed: int = 0,
          deterministic: bool = True, device: str = "auto", max_steps: int | None = None) -> dict:
    """Play episodes with a saved agent; write them as an animated GIF (``out``)."""
    import gymnasium as gym

    agent = load_agent(model, device=device)
    env_id = env_id or agent.env_id
    if env_id is None:
        raise ValueError("the checkpoint does not name its env; pass env_id=ID")
    env = gym.make(env_id, render_mode="rgb_array")
    frames, returns = [], []
    for ep in range(episodes):
        obs, _ = env.reset(seed=seed + ep)
        state, start, ret, t = None, np.ones(1, bool), 0.0, 0
        frames.append(env.render())
        while True:
            action, state = agent.predict(obs[None], state=state, episode_start=start, deterministic=deterministic)
            obs, reward, terminated, truncated, _ = env.step(action[0])
            start = np.zeros(1, bool)
            ret, t = ret + float(reward), t + 1
            frames.append(env.render())
            if terminated or truncated or (max_steps and t >= max_steps):
                break
        returns.append(ret)
    env.close()
    gif = None
    if out:
        import imageio.v2 as imageio

        gif = Path(out)
        gif.parent.mkdir(parents=True, exist_ok=True)
        imageio.mimsave(gif, [np.asarray(f, np.uint8) for f in frames], duration=0.1, loop=0)
    return {"returns": returns, "gif": str(gif) if gif else None, "frames": len(frames)}
