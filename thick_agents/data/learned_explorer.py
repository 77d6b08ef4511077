"""Datasets from an explorer that learns while it collects (``thick collect --explorer plan2explore``).

The paper's offline datasets come from Plan2Explore (Sec. 3.3), an agent that learns while it
explores. Such an explorer is a ``LearningExplorer``: ``collect_dataset`` hands it the task and
the folder, and it learns for ``steps`` env steps with its replay *as* the dataset: the replay
is attached to the dataset folder, so every episode it sees is written there the moment it ends,
in the same format as the other explorers' (``<index>-<length>.npz`` + ``dataset.json``; the
unfinished episode as ``ongoing-0.npz``). The model's image size is the dataset's
(``image_size``). Which agent learns is the subclass's choice (``new_agent`` / ``load_agent``):
this layer imports no algorithm; ``thick_agents.algorithms.plan2explore.Plan2ExploreExplorer``
is the one the toolkit ships.

Resuming (the same collection again on the same folder) continues the agent, not only the
dataset: the agent is saved beside the episodes as ``explorer-agent.zip`` every
``checkpoint_every`` steps and at the end (or Ctrl-C); a resumed collect loads it, reads every
episode in the folder into its replay (those written after its last checkpoint too: data it
saw, so nothing is thrown away) and learns ``steps`` more env steps. A folder of another
explorer's episodes is appended to by a fresh agent whose replay starts with them (they count
toward its random prefill).

Action repeat (``action_repeat`` R > 1, npz only): the agent acts every R env steps through
``thick_envs.wrappers.ActionRepeat``, so its own replay holds R-step transitions; those live in
``out/.agent-replay/``, while the dataset in ``out`` is recorded below the repeat
(``thick_agents.data.collect.RecordSteps``) one env step per transition, as every other
explorer's: a dataset any agent of the task can start from. ``steps`` env steps are ``steps // R``
agent steps. A fresh agent appending to another explorer's folder starts with an empty replay
(those data have another step size).
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from pathlib import Path

import gymnasium as gym
import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from thick_envs import check_env_id

from thick_agents.atomic import write_json
from thick_agents.data.collect import action_dim
from thick_agents.data.datasets import FORMATS, check_appendable, check_not_minari, read_metadata
from thick_agents.data.minari_format import MinariCollection

AGENT_FILE = "explorer-agent.zip"
AGENT_REPLAY = ".agent-replay"          # the repeating agent's own replay (module docstring)


class LearningExplorer(ABC):
    """An explorer that learns while it collects (module docstring). A subclass says which agent
    learns; the agent is one of the toolkit's SB3 algorithms (``learn``, ``save``,
    ``num_timesteps``, ``_n_updates``, ``preset``, its ``SequenceReplay`` as ``replay``,
    ``load_replay_buffer(path, attach=True)`` and ``count_replay_toward_prefill()``).

    ``name`` is recorded as the dataset's ``explorer``; the agent is saved every
    ``checkpoint_every`` env steps."""

    name = "learning-explorer"
    checkpoint_every = 5000
    action_repeat = 1               # the agent acts every ``action_repeat`` env steps (module docstring)

    @abstractmethod
    def new_agent(self, env, env_id: str, seed: int, image_size: int):
        """A fresh agent on the VecEnv ``env`` of ``env_id`` whose model sees ``image_size`` px frames."""

    @abstractmethod
    def load_agent(self, path: Path, env):
        """The agent saved at ``path``, on the VecEnv ``env``."""

    def collect_into(self, env_id: str, steps: int, out: str | Path, image_size: int = 64, seed: int = 0,
                     progress: bool = True, format: str = "npz") -> dict:
        """Collect ``steps`` env steps of ``env_id`` into ``out`` while the agent learns (module
        docstring); ``collect_dataset`` calls it. ``format`` ``"minari"``: the env is recorded into
        a Minari dataset as the other explorers' (its working copy in ``out/.thick-episodes/``, the
        agent saved there too). Returns the dataset's metadata fields plus ``path``."""
        return _collect_learning(self, env_id, steps, out, image_size, seed, progress, format)


def _collect_learning(explorer: LearningExplorer, env_id: str, steps: int, out: str | Path, image_size: int,
                      seed: int, progress: bool, format: str) -> dict:
    if steps < 1:
        raise ValueError(f"steps must be positive, got {steps}")
    if format not in FORMATS:
        raise ValueError(f"unknown dataset format {format!r}; choose one of {', '.join(FORMATS)}")
    check_env_id(env_id)
    out = Path(out)
    if explorer.action_repeat != 1:
        if format != "npz":
            raise ValueError(f"an explorer with action_repeat {explorer.action_repeat} writes npz datasets only; "
                             f"collect with format 'npz', or with action_repeat 1 for {format!r}")
        return _collect_repeated(explorer, env_id, steps, out, image_size, seed, progress)
    minari_out = spec_env = None
    if format == "minari":
        spec_env = gym.make(env_id, image_size=image_size)   # its spec and spaces (Minari records them)
        try:
            minari_out = MinariCollection(out, env_id, image_size, explorer.name, spec_env.action_space)
        except BaseException:
            spec_env.close()
            raise
        wrapper = minari_out.wrap                            # the VecEnv's env, recorded
    else:
        check_not_minari(out)
        wrapper = None
    env = make_vec_env(env_id, n_envs=1, seed=seed, env_kwargs={"image_size": image_size}, wrapper_class=wrapper)
    home = out if minari_out is None else minari_out.work    # where the agent is saved
    try:
        has_episodes = minari_out is None and out.is_dir() and any(out.glob("*.npz"))
        if has_episodes:
            check_appendable(out, env_id, image_size, action_dim(env.action_space))
        agent_path = home / AGENT_FILE
        resumed = agent_path.is_file()
        if resumed:
            agent = explorer.load_agent(agent_path, env)
        else:
            agent = explorer.new_agent(env, env_id, seed, image_size)
    except BaseException:
        env.close()
        if spec_env is not None:
            spec_env.close()
        raise
    before = 0
    if minari_out is not None:
        agent.replay.add_episodes(minari_out.replay_episodes())   # what it saw before (or another explorer's)
        before = agent.replay.num_episodes
        if before and not resumed:
            agent.count_replay_toward_prefill()
    elif has_episodes:
        agent.load_replay_buffer(out, attach=True)       # the dataset is this agent's replay
        agent.replay.save(out)                          # the closed unfinished episode replaces ongoing-*.npz
        before = agent.replay.num_episodes
        if not resumed:                                 # another explorer's data: part of the random prefill
            agent.count_replay_toward_prefill()
    else:
        agent.replay.attach(out)

    class Checkpoint(BaseCallback):
        def _on_step(self) -> bool:
            if minari_out is not None:
                minari_out.flush(every=20)
            if self.n_calls % max(explorer.checkpoint_every, 1) == 0:
                self.model.save(agent_path)
            return True

    interrupted = False
    written: dict = {}
    try:
        agent.learn(steps, callback=Checkpoint(), progress_bar=progress, reset_num_timesteps=not resumed,
                    log_interval=0)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        if minari_out is not None:
            written = minari_out.finish(spec_env)       # the unfinished episode too, then the Minari dataset
        else:
            agent.replay.save(out)                      # finished episodes + the unfinished one
        agent.save(agent_path)
        env.close()
        if spec_env is not None:
            spec_env.close()
    meta = _metadata(explorer, env_id, image_size, seed, agent.replay, before, interrupted, format, agent, written)
    old = read_metadata(out) if minari_out is None else minari_out.info
    return _write_metadata(meta, old, out / "dataset.json" if minari_out is None else minari_out.work / "collection.json",
                           out)


def _write_metadata(meta: dict, old: dict, path: Path, out: Path) -> dict:
    if old.get("explorer") and meta["explorer"] not in old["explorer"]:
        meta["explorer"] = f"{old['explorer']}+{meta['explorer']}"   # appended to another explorer's data
    write_json(path, meta)
    return {**meta, "path": str(out)}


def _metadata(explorer, env_id, image_size, seed, replay, before, interrupted, format, agent, written=None) -> dict:
    new = replay.episodes[before:]
    returns = [float(e["reward"].sum()) for e in new]
    return {"env_id": env_id, "explorer": explorer.name, "image_size": image_size, "seed": seed,
            "repeat_prob": None, "noise": None,
            "episodes": replay.num_episodes, "frames": replay.num_steps,
            "steps": replay.num_steps - replay.num_episodes,
            "new_episodes": len(new), "mean_return": float(np.mean(returns)) if returns else None,
            "interrupted": interrupted, "format": format, "action_repeat": explorer.action_repeat,
            "preset": agent.preset, "agent": AGENT_FILE, "agent_steps": int(agent.num_timesteps),
            "agent_updates": int(agent._n_updates), **(written or {})}


def _collect_repeated(explorer: LearningExplorer, env_id: str, steps: int, out: Path, image_size: int, seed: int,
                      progress: bool) -> dict:
    """The npz collection with ``explorer.action_repeat`` R > 1 (module docstring)."""
    from thick_envs.wrappers import ActionRepeat

    from thick_agents.data.collect import RecordSteps
    from thick_agents.data.replay import SequenceReplay

    check_not_minari(out)
    repeat = explorer.action_repeat
    dataset = SequenceReplay(capacity=10 ** 12, seed=seed)
    has_episodes = out.is_dir() and any(out.glob("*.npz"))
    env = make_vec_env(env_id, n_envs=1, seed=seed, env_kwargs={"image_size": image_size},
                       wrapper_class=lambda e: ActionRepeat(RecordSteps(e, dataset), repeat))
    agent_path, agent_replay = out / AGENT_FILE, out / AGENT_REPLAY
    try:
        if has_episodes:
            check_appendable(out, env_id, image_size, action_dim(env.action_space))
            dataset.load(out)
        before = dataset.num_episodes
        dataset.attach(out)                               # each finished episode written at once
        resumed = agent_path.is_file()
        if resumed:
            agent = explorer.load_agent(agent_path, env)
            if agent_replay.is_dir():
                agent.load_replay_buffer(agent_replay, attach=True)
            else:
                agent.replay.attach(agent_replay)
        else:
            agent = explorer.new_agent(env, env_id, seed, image_size)
            agent.replay.attach(agent_replay)
    except BaseException:
        env.close()
        raise

    class Checkpoint(BaseCallback):
        def _on_step(self) -> bool:
            if self.n_calls % max(explorer.checkpoint_every // repeat, 1) == 0:
                self.model.save(agent_path)
            return True

    interrupted = False
    try:
        agent.learn(max(steps // repeat, 1), callback=Checkpoint(), progress_bar=progress,
                    reset_num_timesteps=not resumed, log_interval=0)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        dataset.save(out)                                 # the unfinished episode too (ongoing-0.npz)
        agent.replay.save(agent_replay)
        agent.save(agent_path)
        env.close()
    meta = _metadata(explorer, env_id, image_size, seed, dataset, before, interrupted, "npz", agent)
    return _write_metadata(meta, read_metadata(out), out / "dataset.json", out)
