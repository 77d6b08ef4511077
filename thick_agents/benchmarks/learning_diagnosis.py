"""Why a Dreamer-style agent does or does not learn a task from a dataset: measured on the
dataset's solved episodes (``thick bench horizon`` adds it to every world-model run).

* ``on_path``: along each solved episode, by the number of steps left to the goal (1, 2, 3, 5, 8,
  12), the actor's probability of the action the episode took next (``p_next``; uniform is 1/A)
  and the critic's value v_ξ of the posterior state (``value``). A policy that learns the task
  from its goal backwards raises ``p_next`` near the goal first; a critic that has learnt the
  task's values rises towards the goal.
* ``imagined_reward``: the mean reward head output on the states the actor imagines from the
  dataset's posterior states (``imag_horizon`` steps), against ``replay_reward``, the mean of the
  same (transformed) rewards over the dataset's steps. A reward head that pays the dataset's
  reward rate everywhere in imagination makes every imagined step worth it and the episode's end
  a loss.

* THICK Dreamer only (an actor-critic with the long-horizon critic), on the same states:
  ``v_long``, V^long of Eq. 19 (one temporal abstract prediction with the slow v_χ, as its
  training uses it), and ``context_change``, the share of those states at which the context
  changed (deterministic gates). A V^long that rises towards the goal where v_ξ is still flat is
  the long-horizon signal the paper credits THICK Dreamer with; contexts that change at a fixed
  distance from the goal mark a subgoal (KeyRoom: the key, ~5-8 steps out).

Plain JSON, nothing trained; ``episodes`` bounds the cost (about a second on a CPU at cpu-small).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

STEPS_TO_GO = (1, 2, 3, 5, 8, 12)
KEYS = ("image", "action", "reward", "is_first", "is_terminal")


def _solved(dataset, episodes: int) -> list[dict]:
    from thick_agents.data.datasets import open_dataset

    replay = dataset if hasattr(dataset, "all_episodes") else open_dataset(Path(dataset), seed=0)
    return [ep for ep in replay.all_episodes() if np.asarray(ep["reward"]).max() > 0.5][:episodes]


@torch.no_grad()
def diagnose(agent, dataset, episodes: int = 40) -> dict | None:
    """See the module docstring. ``agent``: a world-model agent with ``actor_critic``;
    ``dataset``: a dataset folder (or a replay) with solved episodes. None for an agent without
    a discrete actor-critic of its own (PPO, Director's manager and worker, continuous actions)."""
    from thick_agents.behavior.actor_critic import Actor, ActorCritic
    from thick_agents.world_model.gatel0rd import context_changed

    ac = getattr(agent, "actor_critic", None)
    if not (isinstance(ac, ActorCritic) and isinstance(ac.actor, Actor) and ac.discrete):
        return None
    wm = agent.world_model
    p_next: dict[int, list[float]] = {k: [] for k in STEPS_TO_GO}
    value: dict[int, list[float]] = {k: [] for k in STEPS_TO_GO}
    imagined, rewards = [], []
    long_v: dict[int, list[float]] = {k: [] for k in STEPS_TO_GO}
    change: dict[int, list[float]] = {k: [] for k in STEPS_TO_GO}
    for ep in _solved(dataset, episodes):
        batch = {k: np.asarray(ep[k])[None] for k in KEYS}
        posts, _ = wm.observe(batch, sample=False, noise=False)
        feat = wm.rssm.features(posts)[0]                                  # (T, F)
        probs = ac.actor(feat).logits.exp()                                # (T, A), discrete actors
        v = ac.critic(feat).squeeze(-1)
        act = torch.as_tensor(batch["action"][0])
        actions = act.argmax(-1) if act.ndim == 2 else act.long()          # action[t]: the one that led to t
        T = feat.shape[0]
        if ac.thick:
            last = lambda x: torch.cat([x, x[:, -1:]], 1)  # noqa: E731  (long_value drops the last state)
            v_long = ac.long_value(wm, {"c": last(posts["c"]), "z": last(posts["z"])})[0][0]
            changed = context_changed(posts["gate"])[0]
        for k in STEPS_TO_GO:                                              # state t = T-1-k, next action a_{t+1}
            t = T - 1 - k
            if t >= 0:
                p_next[k].append(float(probs[t, actions[t + 1]]))
                value[k].append(float(v[t]))
                if ac.thick:
                    long_v[k].append(float(v_long[t]))
                    change[k].append(float(changed[t]) if t > 0 else 0.0)
        traj = ac.imagine(wm, posts)
        imagined.append(float(traj["reward"][:, 1:].mean()))
        r = torch.as_tensor(batch["reward"][0], dtype=torch.float32)
        rewards.append(wm.reward_target(r)[1:].mean().item())
    mean = lambda xs: round(float(np.mean(xs)), 4) if xs else None  # noqa: E731
    return {"episodes": len(imagined), "uniform_p": round(1.0 / ac.action_dim, 4),
            "on_path": {str(k): {"p_next": mean(p_next[k]), "value": mean(value[k]), "n": len(p_next[k]),
                                 **({"v_long": mean(long_v[k]), "context_change": mean(change[k])} if ac.thick else {})}
                        for k in STEPS_TO_GO},
            "imagined_reward": mean(imagined), "replay_reward": mean(rewards)}
