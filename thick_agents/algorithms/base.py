"""SB3 ``BaseAlgorithm`` glue shared by the world-model agents (Alg. 3).

The loop, one VecEnv step at a time: filter the observation with the world model ->
act (random during ``prefill``, then the actor) -> step the envs -> store the step in the
sequence replay -> every ``train_every`` env steps, ``train_steps`` updates of world model
(both levels) and actor-critic. SB3 callbacks, logger outputs (stdout / csv /
tensorboard), ``progress_bar``, VecEnvs, ``set_random_seed`` and the zip format behave as
in SB3's own algorithms.

Checkpoints are SB3 zips whose ``data`` part this class reads as plain JSON: the
cloudpickled entries SB3 writes for its own use are skipped on load, spaces and config
are restored from JSON copies, and parameters are read with ``torch.load(weights_only=True)``.
Nothing in a checkpoint is unpickled.
"""
from __future__ import annotations

import json
import pickle
import time
import zipfile
from pathlib import Path
from typing import ClassVar

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.save_util import load_from_zip_file
from stable_baselines3.common.utils import safe_mean
from stable_baselines3.common.vec_env import VecEnv

from thick_agents.atomic import atomic_path, read_error, uninterrupted
from thick_agents.config import ThickConfig, config_from_saved, load_preset
from thick_agents.data.datasets import dataset_format, open_dataset, read_metadata
from thick_agents.data.replay import SequenceReplay
from thick_agents.sb3.policy import ThickPolicy
from thick_agents.sb3.spaces import space_from_json, space_to_json

AGENT_FORMAT = "thick-agent"
AGENT_VERSION = 1
# JSON-safe attributes restored on load (everything else is rebuilt from config + params).
_RESTORED = ("num_timesteps", "_n_updates", "_episode_num", "seed", "preset", "env_id", "_total_timesteps",
             "_dataset_steps", "_steps_since_train")


class WorldModelAgent(BaseAlgorithm):
    """Base of ``DreamerV2`` and ``ThickDreamer``; see the module docstring.

    :param env: env id (made with the preset's ``image_size``), ``gymnasium.Env`` or VecEnv
    :param preset: ``cpu-small``, ``minihack``, ``pinpad`` or ``multiworld``
    :param n_envs: parallel envs when ``env`` is an id
    :param overrides: any field of the preset (``sparsity_scale=5.0``, ``prefill=1000``, ...)
    """

    THICK: ClassVar[bool] = True
    # transitions a dataset put into the replay before learning (``load_replay_buffer``); they count
    # toward the random ``prefill`` as DreamerV2's prefill counts the steps its replay already holds
    _dataset_steps: int = 0
    policy_aliases: ClassVar[dict] = {"ThickPolicy": ThickPolicy}

    def __init__(self, env, preset: str = "cpu-small", *, policy: type[ThickPolicy] | str = ThickPolicy,
                 n_envs: int = 1, seed: int | None = None, device: torch.device | str = "auto",
                 tensorboard_log: str | None = None, verbose: int = 0, env_kwargs: dict | None = None,
                 stats_window_size: int = 100, _init_setup_model: bool = True, _config: dict | None = None,
                 **overrides):
        cfg = config_from_saved(_config) if _config is not None else load_preset(preset, **overrides)
        self.config = cfg.replace(use_context=self.THICK).to_dict()
        self.preset = preset
        self.env_id = env if isinstance(env, str) else getattr(getattr(env, "spec", None), "id", None)
        if isinstance(env, str):
            env = make_vec_env(env, n_envs=n_envs, seed=seed,
                               env_kwargs={"image_size": cfg.data.image_size, **(env_kwargs or {})})
        super().__init__(policy=policy, env=env, learning_rate=cfg.world_model.lr,
                         tensorboard_log=tensorboard_log,
                         verbose=verbose, device=device, support_multi_env=True, seed=seed,
                         stats_window_size=stats_window_size,
                         supported_action_spaces=(spaces.Discrete, spaces.Box))
        if _init_setup_model:
            self._setup_model()

    @staticmethod
    def _wrap_env(env, verbose: int = 0, monitor_wrapper: bool = True) -> VecEnv:
        """SB3's wrapping (Monitor, DummyVecEnv) without its channels-first transpose: the
        world model reads (H, W, 3) frames as the envs give them."""
        from stable_baselines3.common.env_util import is_wrapped
        from stable_baselines3.common.monitor import Monitor
        from stable_baselines3.common.vec_env import DummyVecEnv

        if not isinstance(env, VecEnv):
            if monitor_wrapper and not is_wrapped(env, Monitor):
                env = Monitor(env)
            env = DummyVecEnv([lambda: env])
        return env

    # ---- model --------------------------------------------------------------------------
    @property
    def cfg(self) -> ThickConfig:
        """The agent's config: its policy's (the one object ``set_planner`` changes); before the
        policy exists, the JSON copy ``config`` that SB3's zip stores."""
        policy = getattr(self, "policy", None)
        return policy.cfg if policy is not None else ThickConfig(**self.config)

    @property
    def world_model(self):
        return self.policy.world_model

    @property
    def actor_critic(self):
        return self.policy.actor_critic

    @property
    def train_metrics(self) -> dict[str, list[float]]:
        """Per-update metrics (``wm/change_rate``, losses, ...) since the last log dump, one value
        per update (``dump_logs`` averages and clears them; ``learn(log_interval=0)`` keeps all)."""
        return self._train_metrics

    def _setup_model(self) -> None:
        self._setup_lr_schedule()
        self.set_random_seed(self.seed)
        self.policy = self.policy_class(self.observation_space, self.action_space, self.config, thick=self.THICK)
        self.policy = self.policy.to(self.device)
        cfg = self.cfg
        self.replay = SequenceReplay(**cfg.data.replay_kwargs(), seed=self.seed)
        self._latent = None
        self._steps_since_train = getattr(self, "_steps_since_train", 0)   # restored by load(), else 0
        self._train_metrics: dict[str, list[float]] = {}

    # ---- acting ---------------------------------------------------------------------------
    def _start_episodes(self, obs: np.ndarray, which: np.ndarray) -> None:
        """Store the first step of a new episode for each env in ``which``."""
        images = self.policy.preprocess(obs)
        zero = np.zeros(self.world_model.action_dim, np.float32)
        for i in np.flatnonzero(which):
            self.replay.add_step({"image": images[i], "action": zero, "reward": 0.0, "is_first": True,
                                  "is_terminal": False}, worker=int(i))

    def _collect_step(self, callback) -> bool:
        """One VecEnv step: act, step, store. Returns False when a callback stops training."""
        policy, n = self.policy, self.env.num_envs
        policy.set_training_mode(False)
        post = policy.filter(self._last_obs, self._latent, self._last_episode_starts)
        if self.num_timesteps + self._dataset_steps < self.cfg.loop.prefill:
            env_actions = np.array([self.action_space.sample() for _ in range(n)])
            model_actions = policy.to_model_action(env_actions)
            self._latent = policy.pack_state(post, model_actions, self._latent)
        else:
            model_actions, self._latent = policy.act_and_pack(post, self._latent, self._last_episode_starts)
            model_actions = self._explore(model_actions).cpu().numpy()
            env_actions = policy.to_env_action(torch.as_tensor(model_actions))
            self._latent = self._latent._replace(action=model_actions.astype(np.float32))
        with uninterrupted("env step"):     # stepped, stored and counted, or not at all
            new_obs, rewards, dones, infos = self.env.step(env_actions)
            self.num_timesteps += n
            self._update_info_buffer(infos, dones)
            for i in range(n):
                final = infos[i].get("terminal_observation") if dones[i] else None
                image = self.policy.preprocess((new_obs[i] if final is None else final)[None])[0]
                terminal = bool(dones[i]) and not infos[i].get("TimeLimit.truncated", False)
                self.replay.add_step({"image": image, "action": model_actions[i], "reward": float(rewards[i]),
                                      "is_first": False, "is_terminal": terminal}, worker=i, last=bool(dones[i]))
            self._start_episodes(new_obs, dones)
            self._last_obs, self._last_episode_starts = new_obs, dones
            self._count_for_training(n)
        # Callbacks run once the step is stored and counted towards the next update, so a
        # checkpoint at step N holds the replay up to step N and the steps since the last update
        # (runs.py; the update due at step N runs after it, in _maybe_train, also after a resume).
        # SB3's off-policy loop calls them just before.
        callback.update_locals(locals())
        return bool(callback.on_step())

    def _explore(self, model_actions: torch.Tensor) -> torch.Tensor:
        """Exploration on top of the behaviour's actions while learning (none: the actor samples)."""
        return model_actions

    # ---- training -------------------------------------------------------------------------
    def train(self) -> dict[str, float]:
        """One update of world model (both levels) and behaviour on a replay batch."""
        self.policy.set_training_mode(True)
        batch = self.replay.sample()
        metrics, posts = self.world_model.train_step(batch, return_posts=True)
        is_terminal = torch.as_tensor(batch["is_terminal"], device=self.device)
        metrics.update(self.actor_critic.train_step(self.world_model, posts, is_terminal,
                                                    replay=self._replay_returns(batch, is_terminal)))
        self._n_updates += 1
        for key, value in metrics.items():
            self._train_metrics.setdefault(key, []).append(float(value))
        return metrics

    def _replay_returns(self, batch: dict, is_terminal: torch.Tensor) -> dict | None:
        """The window's rewards (transformed as the reward head's targets), ``is_first`` and
        ``is_terminal`` for the critic's replay loss; None when ``critic_replay_scale`` is 0."""
        if self.cfg.behavior.critic_replay_scale <= 0:
            return None
        reward = torch.as_tensor(np.asarray(batch["reward"]), dtype=torch.float32, device=self.device)
        return {"reward": self.world_model.reward_target(reward), "is_terminal": is_terminal,
                "is_first": torch.as_tensor(np.asarray(batch["is_first"]), device=self.device)}

    def _prefill_done(self) -> bool:
        return self.num_timesteps + self._dataset_steps >= self.cfg.loop.prefill and len(self.replay) > 0

    def _count_for_training(self, n_steps: int) -> None:
        """Count the env steps just stored towards the next update (once the prefill is done)."""
        if self._prefill_done():
            self._steps_since_train += n_steps

    def _maybe_train(self) -> None:
        """Run the updates that the counted steps have made due (Alg. 3: one every ``train_every``),
        none before the prefill is done."""
        cfg = self.cfg
        if not self._prefill_done():
            return
        if self._n_updates == 0 and cfg.loop.pretrain:   # the release's pretrain: updates right after the prefill
            with uninterrupted("update"):
                for _ in range(cfg.loop.pretrain):
                    self.train()
        while self._steps_since_train >= cfg.loop.train_every:
            # the updates and their counting-off as one: a Ctrl-C inside lets both finish first,
            # so the save that follows neither keeps half an update nor owes a finished one
            # (a kill -9 inside leaves the last checkpoint, which still owes it)
            with uninterrupted("update"):
                for _ in range(cfg.loop.train_steps):
                    self.train()
                self._steps_since_train -= cfg.loop.train_every

    # ---- logging --------------------------------------------------------------------------
    def dump_logs(self) -> None:
        elapsed = max((time.time_ns() - self.start_time) / 1e9, 1e-9)
        fps = int((self.num_timesteps - self._num_timesteps_at_start) / elapsed)
        if self.ep_info_buffer:
            self.logger.record("rollout/ep_rew_mean", safe_mean([ep["r"] for ep in self.ep_info_buffer]))
            self.logger.record("rollout/ep_len_mean", safe_mean([ep["l"] for ep in self.ep_info_buffer]))
        if self.ep_success_buffer:  # SB3's, filled from info["is_success"] (every thick/* env reports it)
            self.logger.record("rollout/success_rate", safe_mean(list(self.ep_success_buffer)))
        self.logger.record("time/episodes", self._episode_num, exclude="tensorboard")
        self.logger.record("time/fps", fps)
        self.logger.record("time/time_elapsed", int(elapsed), exclude="tensorboard")
        self.logger.record("time/total_timesteps", self.num_timesteps, exclude="tensorboard")
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        for key, values in self._train_metrics.items():
            self.logger.record(f"train/{key}", float(np.mean(values)))
        self._train_metrics = {}
        self.logger.dump(step=self.num_timesteps)

    # ---- SB3 learn ----------------------------------------------------------------------------
    def learn(self, total_timesteps: int, callback=None, log_interval: int = 4, tb_log_name: str | None = None,
              reset_num_timesteps: bool = True, progress_bar: bool = False):
        """Collect ``total_timesteps`` env steps, training as Alg. 3 does (see the class
        docstring). ``log_interval``: dump logs every that many finished episodes."""
        fresh_episodes = reset_num_timesteps or self._last_obs is None
        total_timesteps, callback = self._setup_learn(total_timesteps, callback, reset_num_timesteps,
                                                      tb_log_name or type(self).__name__, progress_bar)
        if fresh_episodes:
            self._latent = None
            self._start_episodes(self._last_obs, np.ones(self.env.num_envs, bool))
        callback.on_training_start(locals(), globals())
        episodes_at_dump = self._episode_num
        while self.num_timesteps < total_timesteps:
            if not self._collect_step(callback):
                break
            self._episode_num += int(np.sum(self._last_episode_starts))
            self._maybe_train()
            if log_interval and self._episode_num - episodes_at_dump >= log_interval:
                episodes_at_dump = self._episode_num
                self.dump_logs()
        callback.on_training_end()
        return self

    # ---- save / load --------------------------------------------------------------------------
    def _excluded_save_params(self) -> list[str]:
        return super()._excluded_save_params() + ["replay", "_latent", "_train_metrics",
                                                  "_last_obs", "_last_original_obs", "_last_episode_starts"]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        names = ["policy", "policy.world_model.opt_low", "policy.actor_critic.actor_opt",
                 "policy.actor_critic.critic_opt"]
        if self.THICK:
            names += ["policy.world_model.opt_high", "policy.actor_critic.long_critic_opt"]
        return names, []

    def save(self, path, exclude=None, include=None) -> None:
        # JSON copies of what SB3 would otherwise only store pickled
        self._thick_format = {"format": AGENT_FORMAT, "version": AGENT_VERSION, "algo": type(self).__name__}
        self.config = self.cfg.to_dict()  # the JSON copy SB3 stores follows the policy's config
        self._observation_space_json = space_to_json(self.observation_space)
        self._action_space_json = space_to_json(self.action_space)
        if not isinstance(path, (str, Path)):  # a file object: SB3 writes into it
            return super().save(path, exclude=exclude, include=include)
        path = Path(path)
        if not path.suffix:
            path = path.with_suffix(".zip")  # SB3's convention
        # a kill mid-save leaves the previous file whole; the file is ours to close, so that a
        # write that fails (a full disk) leaves no open handle for SB3's zip to flush at exit
        with atomic_path(path) as tmp, open(tmp, "wb") as f:
            super().save(f, exclude=exclude, include=include)

    def set_env(self, env, force_reset: bool = True) -> None:
        """SB3's ``set_env``; the number of envs may differ from the one trained with (the
        replay keeps one stream per env, the recurrent state is rebuilt at the next reset)."""
        env = self._wrap_env(env, self.verbose)
        self.n_envs = env.num_envs
        super().set_env(env, force_reset=force_reset)

    def save_replay_buffer(self, path: str | Path) -> None:
        """Write the replay as a folder of ``.npz`` episodes (resumable, see ``replay.py``)."""
        self.replay.save(Path(path))

    @property
    def dataset_steps(self) -> int:
        """Transitions a dataset put into the replay before learning (they count toward ``prefill``)."""
        return self._dataset_steps

    def count_replay_toward_prefill(self) -> None:
        """Count the transitions the replay holds now as data from elsewhere: the random
        ``prefill`` is shortened by them, as DreamerV2's prefill counts what its replay holds."""
        self._dataset_steps = sum(len(e["image"]) - 1 for e in self.replay.all_episodes())

    def load_replay_buffer(self, path: str | Path, truncate_last_traj: bool = True, snapshot: dict | None = None,
                           attach: bool | None = None) -> None:
        """Read a replay folder (``save_replay_buffer``, a ``thick train`` run's ``replay/`` or a
        ``thick collect`` dataset, npz or Minari). ``truncate_last_traj`` closes the unfinished
        episodes where they stopped (the envs restart anyway); ``snapshot`` restricts the folder
        to a checkpoint's state (``runs.py``); ``attach`` writes new episodes into that folder as
        they finish (npz folders only: a Minari dataset is read, never written into)."""
        # attach=None: attach a replay folder, never a `thick collect` dataset (it has dataset.json):
        # initialising an agent's replay from a dataset (the paper's PinPad protocol) leaves the
        # dataset as it is; the agent's new episodes go where its replay is attached next (the run's
        # replay/ under `thick train --dataset`), or nowhere
        if attach is None:
            attach = not (Path(path) / "dataset.json").is_file()
        cfg = self.cfg
        replay = open_dataset(Path(path), **cfg.data.replay_kwargs(), seed=self.seed, snapshot=snapshot)
        if len(replay):
            shape = replay.all_episodes()[0]["image"].shape[1:]
            expected = (cfg.data.image_size, cfg.data.image_size, 3)
            if shape != expected:
                raise ValueError(f"{path} holds {shape[0]} px images; this agent's preset uses {cfg.data.image_size} px "
                                 f"(collect with image_size={cfg.data.image_size} or override the preset with "
                                 f"overrides={{'image_size': {shape[0]}}})")
        if truncate_last_traj:
            replay.finish_ongoing()
        if attach and dataset_format(path) == "npz":
            replay.attach(path)
        self._check_replay_actions(path, replay)
        self.replay = replay
        if replay.directory is None:  # data from elsewhere: its transitions count toward the random prefill
            self.count_replay_toward_prefill()

    def _check_replay_actions(self, path, replay: SequenceReplay) -> None:
        """A replay folder or dataset must hold this agent's task: its env id (``dataset.json``)
        and its action width."""
        env_id = read_metadata(path).get("env_id")
        if env_id and self.env_id and env_id != self.env_id:
            raise ValueError(f"{path} holds episodes of {env_id}, but this agent learns {self.env_id}: "
                             f"collect a dataset of {self.env_id}")
        if len(replay):
            width = replay.all_episodes()[0]["action"].shape[-1]
            if width != self.world_model.action_dim:
                raise ValueError(f"{path} holds {width}-wide actions, but this agent's action space "
                                 f"{self.action_space} needs {self.world_model.action_dim}: another task's data?")

    @classmethod
    def load(cls, path, env=None, device: torch.device | str = "auto", custom_objects: dict | None = None,
             print_system_info: bool = False, force_reset: bool = True, **kwargs):
        """Load an agent saved by ``save``, without unpickling anything (module docstring).

        ``env`` may differ in image size from the one trained on (the policy resizes);
        its action space must match.
        """
        path = Path(path)
        if not path.exists() and path.with_suffix(".zip").exists():
            path = path.with_suffix(".zip")
        if not path.is_file():
            raise FileNotFoundError(f"no agent checkpoint at {path}")
        try:
            with zipfile.ZipFile(path) as archive:
                raw = json.loads(archive.read("data"))
        except (zipfile.BadZipFile, KeyError, json.JSONDecodeError, OSError, EOFError) as exc:
            raise ValueError(f"{path} is not a readable agent checkpoint (truncated, or not an SB3 zip): {exc}") from exc
        fmt = raw.get("_thick_format") if isinstance(raw.get("_thick_format"), dict) else {}
        if fmt.get("format") != AGENT_FORMAT:
            raise ValueError(f"{path} is an SB3 zip but not a THICK toolkit agent (saved by another algorithm?)")
        if fmt.get("algo") != cls.__name__:
            raise ValueError(f"{path} holds a {fmt.get('algo')} agent; load it with {fmt.get('algo')}.load")
        if fmt.get("version") != AGENT_VERSION:
            raise ValueError(f"{path}: agent format version {fmt.get('version')} unsupported (expected {AGENT_VERSION})")
        skip = {k: None for k, v in raw.items() if isinstance(v, dict) and ":serialized:" in v}
        try:
            data, params, _ = load_from_zip_file(path, device=device, custom_objects={**skip, **(custom_objects or {})},
                                                 print_system_info=print_system_info)
        except (RuntimeError, ValueError, zipfile.BadZipFile, EOFError, pickle.UnpicklingError) as exc:
            raise read_error(path, "THICK toolkit agent's parameters", exc) from exc
        observation_space = space_from_json(data["_observation_space_json"])
        action_space = space_from_json(data["_action_space_json"])
        if env is not None:
            env = cls._wrap_env(env, data.get("verbose", 0))
            if env.action_space != action_space:
                raise ValueError(f"the env's action space {env.action_space} differs from the agent's {action_space}")
        model = cls(env, data.get("preset", "cpu-small"), device=device, _init_setup_model=False,
                    _config=data["config"], verbose=data.get("verbose", 0))
        if env is None:
            model.observation_space, model.action_space = observation_space, action_space
        else:
            model.observation_space = observation_space  # the policy resizes other image sizes
        for key in _RESTORED:
            if key in data:
                setattr(model, key, data[key])
        model.__dict__.update(kwargs)
        model._setup_model()
        try:
            model.set_parameters(params, exact_match=True, device=device)
        except (RuntimeError, ValueError, KeyError) as exc:
            raise ValueError(f"{path}: parameters do not fit this agent's configuration: {exc}") from exc
        return model
