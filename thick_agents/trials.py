"""One trial of a comparison: train one agent for a budget of env steps, then evaluate it.

The code that both backends of ``thick compare`` and ``thick sweep`` run for an (algo, seed,
grid point): the local backend (``compare.py``, one trial after another in this process) and
the Ray Tune backend (``ray_tune.py``, each trial in a Ray worker). Both import it from here, so
a row of ``compare.json`` is the same whichever backend wrote it.

Algorithms (``ALGOS``): the world-model agents of the registry's ``dreamer`` kind (preset +
``overrides``), ``ppo`` (``stable_baselines3.PPO("CnnPolicy")`` at SB3's defaults except
``PPO_KWARGS``: ``n_steps = 128`` and ``batch_size = 64``, so that it updates at all within
small budgets; it sees the env's default 64x64 images, NatureCNN's minimum is 36x36) and
``random`` (uniform actions, no training); ``ppo:features`` and ``ppo:subgoals`` (the same PPO,
``"MlpPolicy"``, on ``ThickFeatures`` / ``ThickSubgoals`` observations of a trained world model,
``wrapper["model"]``; ``thick_agents.sb3.wrappers``); ``zoo:ppo`` (``thick_agents.zoo``) trains through
rl-zoo3. Every trial is evaluated deterministically on the same episodes (seeds
``EVAL_SEED + k``).
"""
from __future__ import annotations

import copy
import time

import gymnasium as gym
import numpy as np

from thick_agents.evaluate import evaluate_agent
from thick_agents.registry import algo_class, algo_names
from thick_agents.zoo import ZOO_ALGOS, model_for

WORLD_MODEL_ALGOS = algo_names("dreamer")
WRAPPED_PPO = ("ppo:features", "ppo:subgoals")   # PPO on a trained world model's filter (and subgoals)
ALGOS = (*WORLD_MODEL_ALGOS, "ppo", *WRAPPED_PPO, "random")
WRAPPER_OPTIONS = ("subgoal_bonus", "reach_threshold", "simulations", "require_progress",   # ThickSubgoals' keywords
                   "subgoal_reward", "shaping_gamma")
EVAL_SEED = 10_000
PPO_KWARGS = dict(n_steps=128, batch_size=64)  # SB3's defaults otherwise (module docstring)


class UniformRandom:
    """The random baseline with SB3's ``predict``: uniform actions from ``space``, seeded."""

    def __init__(self, space, seed: int = 0):
        self.space = copy.deepcopy(space)
        self.space.seed(seed)

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = False):
        return np.asarray([self.space.sample()]), state


def recorded_wrapping(model):
    """``(image size, env -> wrapped env)`` of an SB3 model that records a THICK wrapper
    (``record_world_model``): the env as it was trained on; ``(None, None)`` for any other model."""
    if not isinstance(getattr(model, "thick_wrapper", None), dict):
        return None, None
    from thick_agents.sb3.wrappers import wrap_like

    return model.thick_wrapper["image_size"], lambda env: wrap_like(model, env)


def evaluate_model(model, env_id: str, episodes: int, image_size: int | None = None, seed: int = 0,
                   deterministic: bool = True) -> dict:
    """Returns and success rate of ``model`` (anything with SB3's ``predict``, or None for uniform
    random actions, drawn with ``seed``) on ``episodes`` episodes seeded ``EVAL_SEED + k`` (``thick
    eval``'s loop), its deterministic actions (``deterministic=False``: sampled, as in training). A model that records a THICK wrapper
    (``record_world_model``) plays the env wrapped as in training; its returns are the env's own."""
    if model is None:
        env = gym.make(env_id)
        model = UniformRandom(env.action_space, seed)
        env.close()
    recorded_size, wrap = recorded_wrapping(model)
    if wrap is not None:
        image_size = recorded_size
    r = evaluate_agent(model, env_id, episodes, EVAL_SEED, deterministic=deterministic, image_size=image_size, wrap=wrap)
    return {k: r[k] for k in ("returns", "mean_return", "success_rate")}


def wrapped_ppo_env(algo: str, env_id: str, wrapper: dict, seed: int | None = None, n_envs: int = 1):
    """The VecEnv ``ppo:features`` / ``ppo:subgoals`` learn on: ``n_envs`` envs (each in SB3's
    ``Monitor``, made at the world model's image size) under ``VecThickFeatures`` /
    ``VecThickSubgoals`` of ``wrapper["model"]`` (a path); ``ppo:subgoals`` passes the
    ``WRAPPER_OPTIONS`` that ``wrapper`` sets."""
    from stable_baselines3.common.env_util import make_vec_env

    from thick_agents.sb3.wrappers import ThickFeatures, ThickSubgoals, load_world_model

    if algo not in WRAPPED_PPO:
        raise ValueError(f"{algo!r} is not one of {WRAPPED_PPO}")
    if not (wrapper or {}).get("model"):
        raise ValueError(f"{algo} learns on a trained world model's features: pass wrapper={{'model': PATH}} "
                         "(a world_model.pt of thick train-world-model, its logdir or an agent zip)")
    wm, _ = load_world_model(wrapper["model"])
    venv = make_vec_env(env_id, n_envs=n_envs, seed=seed, env_kwargs={"image_size": wm.cfg.data.image_size})
    if algo == "ppo:features":
        return ThickFeatures(venv, wrapper["model"])
    return ThickSubgoals(venv, wrapper["model"], **{k: wrapper[k] for k in WRAPPER_OPTIONS if wrapper.get(k) is not None})


def new_wrapped_ppo(algo: str, env_id: str, seed: int, wrapper: dict):
    """An untrained SB3 PPO (``"MlpPolicy"``, ``PPO_KWARGS``) on ``wrapped_ppo_env``'s
    observations; the model records its wrapper and world model (``record_world_model``)."""
    from stable_baselines3 import PPO

    from thick_agents.sb3.wrappers import record_world_model

    venv = wrapped_ppo_env(algo, env_id, wrapper, seed)
    model = PPO("MlpPolicy", venv, seed=seed, device="cpu", verbose=0, **PPO_KWARGS)
    record_world_model(model)
    return model


def train_wrapped_ppo(algo: str, env_id: str, steps: int, seed: int, wrapper: dict, callback=None):
    """:func:`new_wrapped_ppo` trained for ``steps`` env steps."""
    return new_wrapped_ppo(algo, env_id, seed, wrapper).learn(steps, callback=callback)


def train_one(algo: str, env_id: str, steps: int, seed: int, preset: str, overrides: dict, device: str = "auto",
              zoo: dict | None = None, dataset: str | None = None, wrapper: dict | None = None):
    """Train one agent for ``steps`` env steps; returns ``(model, image_size)`` (None for random).
    ``zoo:ppo``: ``thick_agents.zoo.model_for(**zoo)`` (``log_dir``, ``logs``, ``conf``) trains it
    through rl-zoo3 or reads a finished zoo run; the model carries that run as ``zoo_run``.
    ``dataset``: a world-model agent's replay starts with it (``load_replay_buffer``, the paper's
    PinPad protocol); PPO (on-policy) and random cannot use offline data and ignore it.
    ``wrapper``: ``ppo:features`` / ``ppo:subgoals``' world model (``model``) and options."""
    if algo == "random":
        return None, None
    if algo in ZOO_ALGOS:
        model, run = model_for(algo, env_id, steps, seed, **(zoo or {}))
        model.zoo_run = {k: run[k] for k in ("model", "seed", "n_timesteps")}
        return model, None
    if algo == "ppo":
        from stable_baselines3 import PPO

        model = PPO("CnnPolicy", env_id, seed=seed, device="cpu", verbose=0, **PPO_KWARGS)
        return model.learn(steps), None
    if algo in WRAPPED_PPO:
        return train_wrapped_ppo(algo, env_id, steps, seed, wrapper or {}), None
    agent = algo_class(algo)(env_id, preset=preset, seed=seed, device=device, verbose=0, **overrides)
    if dataset is not None:
        agent.load_replay_buffer(dataset, attach=False)
    agent.learn(steps)
    return agent, agent.cfg.data.image_size


def run_one(algo: str, env_id: str, steps: int, seed: int, preset: str, overrides: dict, episodes: int,
            device: str = "auto", point: dict | None = None, zoo: dict | None = None,
            dataset: str | None = None, wrapper: dict | None = None) -> dict:
    """One row of compare.json: train (``overrides``: preset + recipe + grid point) and evaluate.
    ``zoo``, ``dataset``, ``wrapper``: ``train_one``'s."""
    start = time.perf_counter()
    model, size = train_one(algo, env_id, steps, seed, preset, overrides, device, zoo, dataset, wrapper)
    train_s = time.perf_counter() - start
    return result_row(algo, seed, point, train_s, evaluate_model(model, env_id, episodes, size, seed), model, dataset)


def result_row(algo: str, seed: int, point: dict | None, train_s: float, result: dict, model,
               dataset: str | None = None) -> dict:
    """One row of compare.json (both backends): the trial, its training time, its evaluation and,
    where they apply, the rl-zoo3 run it evaluated and the dataset transitions it started with."""
    row = {"algo": algo, "seed": seed, "overrides": dict(point or {}), "train_s": round(train_s, 1), **result}
    if getattr(model, "zoo_run", None):
        row["zoo"] = model.zoo_run           # which rl-zoo3 model this row evaluated, and its budget
    if dataset is not None:                  # 0 for ppo and random: they cannot use offline data
        row["dataset_steps"] = int(getattr(model, "dataset_steps", 0) or 0)
    return row
