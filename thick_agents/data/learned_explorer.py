"""``thick collect --explorer plan2explore``: a dataset written by a Plan2Explore agent learning online.

The paper's offline datasets come from Plan2Explore (Sec. 3.3). Here a ``Plan2Explore`` agent
(``algorithms/plan2explore.py``; preset ``cpu-small`` unless ``preset``, fields by ``overrides``)
learns for ``steps`` env steps, and its replay *is* the dataset: the replay is attached to the
dataset folder, so every episode it sees is written there the moment it ends, in the same
format as the other explorers' (``<index>-<length>.npz`` + ``dataset.json``; the unfinished
episode as ``ongoing-0.npz``). The model's image size is the dataset's (``image_size``).

Resuming (the same command again on the same folder) continues the agent, not only the
dataset: the agent is saved beside the episodes as ``explorer-agent.zip`` every
``checkpoint_every`` steps and at the end (or Ctrl-C); a resumed collect loads it, reads every
episode in the folder into its replay (those written after its last checkpoint too: data it
saw, so nothing is thrown away) and learns ``steps`` more env steps. A folder of another
explorer's episodes is appended to by a fresh agent whose replay starts with them (they count
toward its random prefill).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from thick_agents.atomic import write_json

AGENT_FILE = "explorer-agent.zip"


def collect_plan2explore(env_id: str, steps: int, out: str | Path, image_size: int = 64, seed: int = 0,
                         preset: str = "cpu-small", overrides: dict | None = None, device: str = "auto",
                         progress: bool = True, checkpoint_every: int = 5000, format: str = "npz") -> dict:
    """Collect ``steps`` env steps of ``env_id`` into ``out`` with a learning Plan2Explore agent
    (module docstring). ``format`` ``"minari"``: the env is recorded into a Minari dataset as the
    other explorers' (its working copy in ``out/.thick-episodes/``, the agent saved there too).
    Returns the dataset's metadata fields plus ``path``."""
    import gymnasium as gym
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env

    import thick_envs  # noqa: F401
    from thick_agents.algorithms.plan2explore import Plan2Explore
    from thick_agents.data.collect import action_dim
    from thick_agents.data.datasets import FORMATS, check_appendable, check_not_minari, read_metadata
    from thick_agents.train import check_env_id

    if steps < 1:
        raise ValueError(f"steps must be positive, got {steps}")
    if format not in FORMATS:
        raise ValueError(f"unknown dataset format {format!r}; choose one of {', '.join(FORMATS)}")
    check_env_id(env_id)
    out = Path(out)
    overrides = {**(overrides or {}), "image_size": image_size}
    minari_out = spec_env = None
    if format == "minari":
        from thick_agents.data.minari_format import MinariCollection

        spec_env = gym.make(env_id, image_size=image_size)   # its spec and spaces (Minari records them)
        try:
            minari_out = MinariCollection(out, env_id, image_size, "plan2explore", spec_env.action_space)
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
            agent = Plan2Explore.load(agent_path, env=env, device=device)
        else:
            agent = Plan2Explore(env, preset=preset, seed=seed, device=device, **overrides)
            agent.env_id = env_id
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
            if self.n_calls % max(checkpoint_every, 1) == 0:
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
    replay = agent.replay
    new = replay.episodes[before:]
    returns = [float(e["reward"].sum()) for e in new]
    old = read_metadata(out) if minari_out is None else minari_out.info
    meta = {"env_id": env_id, "explorer": "plan2explore", "image_size": image_size, "seed": seed,
            "repeat_prob": None, "noise": None,
            "episodes": replay.num_episodes, "frames": replay.num_steps,
            "steps": replay.num_steps - replay.num_episodes,
            "new_episodes": len(new), "mean_return": float(np.mean(returns)) if returns else None,
            "interrupted": interrupted, "format": format,
            "preset": agent.preset, "agent": AGENT_FILE, "agent_steps": int(agent.num_timesteps),
            "agent_updates": int(agent._n_updates), **written}
    if old.get("explorer") and "plan2explore" not in old["explorer"]:
        meta["explorer"] = f"{old['explorer']}+plan2explore"   # appended to another explorer's data
    write_json(out / "dataset.json" if minari_out is None else minari_out.work / "collection.json", meta)
    return {**meta, "path": str(out)}
