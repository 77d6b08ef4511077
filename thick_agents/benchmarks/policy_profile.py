"""What an SB3 policy does on its own episodes: the entropy of its action distribution and how
often it takes each action.

A model-free agent that never solves a task usually has a simple reason visible here: its
distribution has collapsed (entropy far below the uniform log |A|), or it never takes an action
the task needs (MiniHack's PICKUP and APPLY, which cost the no-op penalty wherever they do
nothing). :func:`action_profile` plays ``episodes`` episodes with the policy's actions sampled
(as it acts while learning) and averages over every step.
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
    "success_rate"}`` of the SB3 ``model`` (a discrete-action policy) on ``episodes`` episodes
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
            successes.append(bool(info.get("success", False)))
        names = [action_name(env, a) for a in range(n)]
    finally:
        env.close()
    return {"episodes": episodes, "steps": int(counts.sum()), "entropy": round(float(np.mean(entropies)), 4),
            "uniform_entropy": round(float(np.log(n)), 4),
            "action_share": {name: round(float(c / counts.sum()), 4) for name, c in zip(names, counts, strict=True)},
            "success_rate": float(np.mean(successes))}
