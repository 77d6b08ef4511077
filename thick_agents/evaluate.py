"""``thick eval``: zero-shot / deterministic evaluation of a saved agent, with subgoal pictures.

Any agent of the toolkit (Dreamer or planner) plays ``episodes`` episodes; the result holds the
returns (mean ± standard error), the success rate, seconds per executed action and, for THICK
PlaNet, every high-level plan: the frame when it was made and its subgoal ẑ_{τ-1} decoded
through the coarse image head, î^c = o^c(c_t, ẑ_{τ-1}) (paper Fig. 16). Those go to one PNG strip
per episode (``out/subgoals_ep<k>.png``) and, with ``tensorboard``, to TensorBoard.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch
from thick_envs import check_env_id

from thick_agents.atomic import write_json


def stderr(values) -> float:
    """Standard error of the mean (0 for fewer than two values)."""
    v = np.asarray(values, np.float64)
    return float(v.std(ddof=1) / np.sqrt(len(v))) if len(v) > 1 else 0.0


def decode_subgoal(wm, c: torch.Tensor, z: torch.Tensor) -> np.ndarray:
    """The subgoal ẑ_{τ-1} of a plan made in context ``c`` as an RGB uint8 image ``(S, S, 3)``."""
    from thick_agents.viz import decode_coarse

    return decode_coarse(wm, c.reshape(1, -1), z.reshape(1, *z.shape[-2:]))[0]


def subgoal_strip(frames: list[np.ndarray], subgoals: list[np.ndarray], steps: list[int], actions: list,
                  taken: list[str] | None = None) -> np.ndarray:
    """One labelled row per high-level plan: the frame when planning, then its decoded subgoal;
    the label names the step, the high-level action Â (``actions``) and, with ``taken``, the
    low-level action executed at that step."""
    from thick_agents.viz import contact_sheet

    taken = taken or [None] * len(frames)
    return contact_sheet([(f"t={t}: frame | subgoal (A={a})" + (f", took {k}" if k else ""), [f, g])
                          for f, g, t, a, k in zip(frames, subgoals, steps, actions, taken)], tile=96)


def action_name(env, action) -> str:
    """A readable name of an env action: the task's own name (MiniHack's ``ACTIONS``), else the index
    or the rounded vector."""
    names = getattr(env.unwrapped, "ACTIONS", None)
    a = np.asarray(action)
    if a.ndim == 0 or a.size == 1:
        i = int(a.reshape(-1)[0])
        return names[i] if names is not None and 0 <= i < len(names) else str(i)
    return "[" + ", ".join(f"{x:.1f}" for x in a.reshape(-1)) + "]"


def evaluate_agent(model, env_id: str | None = None, episodes: int = 5, seed: int = 0, out: str | Path | None = None,
                   deterministic: bool = True, device: str = "auto", max_steps: int | None = None,
                   tensorboard: str | Path | None = None, progress: bool = False, image_size: int | None = None,
                   wrap=None) -> dict:
    """Play ``episodes`` episodes (seeds ``seed + k``) with ``model``: a path, an agent of the
    toolkit or anything with SB3's ``predict`` (e.g. ``PPO``); see the module docstring.
    ``image_size``: make the env at that size (default: the env's own; agents resize).
    ``wrap``: env -> the env the model sees (e.g. a ``ThickFeatures``); the returns stay the env's
    own (``info["thick"]["extrinsic_reward"]`` where a subgoal bonus is added)."""
    import gymnasium as gym
    from tqdm import tqdm

    import thick_envs  # noqa: F401
    from thick_agents.train import load_agent

    agent = load_agent(model, device=device) if isinstance(model, (str, Path)) else model
    env_id = env_id or agent.env_id
    if env_id is None:
        raise ValueError("the agent does not name its env; pass env_id=ID")
    policy = getattr(agent, "policy", None)
    planner_thick = bool(getattr(policy, "subgoals", False))   # THICK PlaNet, unless it plans flat
    if planner_thick:
        policy.record_subgoals = True
        policy.subgoal_log.clear()
    check_env_id(env_id)
    env = gym.make(env_id, **({"image_size": image_size} if image_size else {}))
    if wrap is not None:
        env = wrap(env)
    expected = getattr(agent, "action_space", None)
    if expected is not None and env.action_space != expected:
        env.close()
        raise ValueError(f"{env_id}'s action space {env.action_space} differs from the agent's {expected}: "
                         f"evaluate the agent on the task it was trained for")
    out = Path(out) if out else None
    returns, successes, lengths, pngs, replans = [], [], [], [], []
    action_time, actions_taken = 0.0, 0
    noops, noop_reported = 0, False
    writer = None
    if tensorboard:
        from torch.utils.tensorboard import SummaryWriter

        writer = SummaryWriter(str(tensorboard))
    try:
        for ep in tqdm(range(episodes), desc=f"eval {env_id}", disable=not progress):
            obs, info = env.reset(seed=seed + ep)
            state, start, ret, t, success = None, np.ones(1, bool), 0.0, 0, False
            frames_at, goals, goal_steps, goal_actions, taken = [], [], [], [], []
            while True:
                n_before = len(policy.subgoal_log) if planner_thick else 0
                tic = time.perf_counter()
                batched = {k: v[None] for k, v in obs.items()} if isinstance(obs, dict) else obs[None]
                action, state = agent.predict(batched, state=state, episode_start=start, deterministic=deterministic)
                action_time += time.perf_counter() - tic
                actions_taken += 1
                if planner_thick:
                    for event in policy.subgoal_log[n_before:]:
                        frames_at.append(np.asarray(obs))
                        goals.append(decode_subgoal(agent.world_model, event["c"], event["subgoal_z"]))
                        goal_steps.append(t)
                        goal_actions.append(int(event["action"]))
                        taken.append(action_name(env, action[0]))
                obs, reward, terminated, truncated, info = env.step(action[0])
                start = np.zeros(1, bool)
                ret, t = ret + float(info.get("thick", {}).get("extrinsic_reward", reward)), t + 1
                success = success or bool(info.get("success", False))
                if "noop" in info:                      # MiniHack: the step did not advance the game clock
                    noop_reported = True
                    noops += bool(info["noop"])
                if terminated or truncated or (max_steps and t >= max_steps):
                    break
            returns.append(ret)
            successes.append(success)
            lengths.append(t)
            replans.append(len(goals))
            if planner_thick and goals and (out or writer):
                strip = subgoal_strip(frames_at, goals, goal_steps, goal_actions, taken)
                if out:
                    from thick_agents.viz import save_png

                    pngs.append(str(save_png(out / f"subgoals_ep{ep}.png", strip)))
                if writer:
                    writer.add_image("eval/subgoals", strip, global_step=ep, dataformats="HWC")
    finally:
        env.close()
        if writer:
            writer.close()
        if planner_thick:
            policy.record_subgoals = False
    r = np.asarray(returns, np.float64)
    result = {"env": env_id, "algo": type(agent).__name__, "episodes": episodes, "returns": returns,
              "mean_return": float(r.mean()), "stderr": stderr(r),
              "success_rate": float(np.mean(successes)), "mean_length": float(np.mean(lengths)),
              "s_per_action": action_time / max(actions_taken, 1), "subgoal_pngs": pngs,
              "noop_fraction": noops / max(actions_taken, 1) if noop_reported else None}
    if planner_thick:
        result["high_level_plans_per_episode"] = float(np.mean(replans))
    if out:
        out.mkdir(parents=True, exist_ok=True)
        write_json(out / "eval.json", result)
    return result
