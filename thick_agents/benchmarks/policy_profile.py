"""What an SB3 policy does on its own episodes: the entropy of its action distribution and how
often it takes each action.

A model-free agent that never solves a task usually has a simple reason visible here: its
distribution has collapsed (entropy far below the uniform log |A|), or it never takes an action
the task needs (MiniHack's PICKUP and APPLY, which cost the no-op penalty wherever they do
nothing). :func:`action_profile` plays ``episodes`` episodes with the policy's actions sampled
(as it acts while learning) and averages over every step.

A policy on ``ThickFeatures`` / ``ThickSubgoals`` observations also gets the wrapper's own view of
those episodes (``info["thick"]``), under ``"thick"``: how often the contexts change and, with
subgoals, how many subgoals are planned and reached and what the bonus pays per episode -- a
bonus earned many times an episode without success is a farmed one.
"""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch

from thick_agents.evaluate import action_name
from thick_agents.trials import recorded_wrapping

PROFILE_EPISODES = 3


def action_profile(model, env_id: str, episodes: int = PROFILE_EPISODES, seed: int = 10_000) -> dict:
    """``{"episodes", "steps", "entropy", "uniform_entropy", "action_share": {name: share},
    "success_rate"}`` (and ``"thick"``: ``context_change_rate``, with subgoals ``replans_per_step``,
    ``reached_per_episode``, ``bonus_per_episode``; module docstring) of the SB3 ``model`` (a discrete-action policy) on ``episodes`` episodes
    seeded ``seed + k``, actions sampled from its distribution; ``entropy`` is the mean over the
    steps, in nats. A model that records a THICK wrapper plays the env wrapped as in training."""
    import thick_envs  # noqa: F401

    if not isinstance(model.action_space, gym.spaces.Discrete):
        raise ValueError(f"action_profile needs a discrete action space, the model has {model.action_space}")
    image_size, wrap = recorded_wrapping(model)
    env = gym.make(env_id, **({"image_size": image_size} if image_size else {}))
    if wrap is not None:
        env = wrap(env)
    n = int(model.action_space.n)
    counts, entropies, successes = np.zeros(n), [], []
    thick = {"context_changed": 0, "replanned": 0, "subgoal_reached": 0, "bonus": 0.0}
    wrapped = subgoals = False
    generator = torch.Generator().manual_seed(seed)
    try:
        for k in range(episodes):
            obs, _ = env.reset(seed=seed + k)
            done, info = False, {}
            while not done:
                with torch.no_grad():
                    tensor, _ = model.policy.obs_to_tensor(obs)        # transposes images as SB3 does
                    probs = model.policy.get_distribution(tensor).distribution.probs[0]
                entropies.append(float(-(probs * torch.log(probs.clamp_min(1e-12))).sum()))
                action = int(torch.multinomial(probs, 1, generator=generator))
                counts[action] += 1
                obs, _, terminated, truncated, info = env.step(action)
                done = terminated or truncated
                if "thick" in info:
                    wrapped, subgoals = True, subgoals or "bonus" in info["thick"]
                    for key in thick:
                        thick[key] += info["thick"].get(key, 0)
            successes.append(bool(info.get("success", False)))
        names = [action_name(env, a) for a in range(n)]
    finally:
        env.close()
    steps = int(counts.sum())
    profile = {"episodes": episodes, "steps": steps, "entropy": round(float(np.mean(entropies)), 4),
               "uniform_entropy": round(float(np.log(n)), 4),
               "action_share": {name: round(float(c / steps), 4) for name, c in zip(names, counts, strict=True)},
               "success_rate": float(np.mean(successes))}
    if wrapped:
        profile["thick"] = {"context_change_rate": round(thick["context_changed"] / steps, 4)}
        if subgoals:
            profile["thick"].update(replans_per_step=round(thick["replanned"] / steps, 4),
                                    reached_per_episode=round(thick["subgoal_reached"] / episodes, 2),
                                    bonus_per_episode=round(thick["bonus"] / episodes, 4))
    return profile
