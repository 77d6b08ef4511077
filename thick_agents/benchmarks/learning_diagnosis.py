"""Why a Dreamer-style agent does or does not learn a task from a dataset: measured on the
dataset's solved episodes (``thick bench horizon`` adds it to every world-model run).

* ``on_path``: along each solved episode, by the number of steps left to the goal (1, 2, 3, 5, 8,
  10, 12, 15), the actor's probability of the action the episode took next (``p_next``; uniform is 1/A)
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

* ``p_scripted`` (in ``on_path``, where the task has a scripted policy): the actor's probability
  of the action the scripted policy itself (no noise, no detour) takes in that state, found by
  replaying the episode's actions in the env (:func:`scripted_annotations`; an episode whose
  replay does not reproduce its recorded frames and rewards is left out, ``scripted_episodes``
  says how many were kept). The dataset's own next action is a noisy one (``p_next``); this is the
  task's solution.
* ``pickup`` (THICK Dreamer, where the replay marks the item pickups): ``{"count", "change_pct",
  "chance_pct", "change_rate"}``, the % of pickups with a context change within ±1 step and its
  chance level, as ``thick bench contexts`` scores them (``contexts_bench.score``), on the same
  episodes.
* ``p_pickup`` (where the replay marks item pickups): the actor's probability of PICKUP in the
  states where the episode took the item (the hero on it), mean over the pickups; None without.
* ``pickup_attribution`` (None where no episode has a pickup to replace): does the world model know that the
  goal's reward needs the PICKUP? On up to ``ATTRIBUTION_EPISODES`` annotated episodes, the reward
  the model imagines open loop from the episode's first frame under the episode's own actions
  (``imagined_with``) and under the same actions with the PICKUP replaced by a no-op, an action
  that replayed in the env from the same state changes nothing (a bump into a wall; ``imagined_without``),
  summed over the episode's steps, beside both sequences' true sums (``true_with``,
  ``true_without``; transformed as the reward head learns them) and ``episodes``. A model that
  imagines the goal's reward without the key (``imagined_without`` near ``imagined_with``) gives
  PICKUP no advantage: its actor has no reason to learn it (KeyCorridor from N = 6,
  docs/results/horizon-series.md).

Plain JSON, nothing trained; ``episodes`` bounds the cost (about a second on a CPU at cpu-small).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

STEPS_TO_GO = (1, 2, 3, 5, 8, 10, 12, 15)
ATTRIBUTION_EPISODES = 10
KEYS = ("image", "action", "reward", "is_first", "is_terminal")


def _solved(dataset, episodes: int) -> list[dict]:
    from thick_agents.data.datasets import open_dataset

    replay = dataset if hasattr(dataset, "all_episodes") else open_dataset(Path(dataset), seed=0)
    return [ep for ep in replay.all_episodes() if np.asarray(ep["reward"]).max() > 0.5][:episodes]


def scripted_annotations(env_id: str, episodes: list[dict]) -> list[dict | None]:
    """Per episode, its actions replayed in a fresh ``env_id`` (reset with seed 0) next to the
    task's scripted policy: ``{"scripted": (T,) int, the noise-free scripted action from state t
    (-1 at the last state), "pickup": (T,) bool, True at the state reached by the step that took a
    task item (``info["item_picked_up"]``; False at state 0)}``; None for an episode whose replay
    does not reproduce its recorded frames and rewards (a level that is not the same on every
    reset). All None for a task without a scripted policy."""
    import gymnasium as gym

    import thick_envs  # noqa: F401
    from thick_envs.minihack.scripted import SUPPORTED_IDS, make_scripted_policy

    if env_id not in SUPPORTED_IDS or not episodes:
        return [None] * len(episodes)
    policy = make_scripted_policy(env_id, seed=0)      # noise 0; the seed only breaks ties
    env = gym.make(env_id, image_size=int(np.asarray(episodes[0]["image"]).shape[1]))
    out: list[dict | None] = []
    try:
        for ep in episodes:
            images, rewards = np.asarray(ep["image"]), np.asarray(ep["reward"], np.float32)
            actions = _episode_actions(ep)
            obs, _ = env.reset(seed=0)
            policy.reset()
            T = len(images)
            scripted, pickup, same = np.full(T, -1, int), np.zeros(T, bool), np.array_equal(obs, images[0])
            for t in range(1, T):
                if not same:
                    break
                scripted[t - 1] = policy.act(env.unwrapped.privileged_state())
                obs, r, *_, info = env.step(int(actions[t]))
                pickup[t] = bool(info.get("item_picked_up", False))
                same = np.array_equal(obs, images[t]) and bool(np.isclose(r, rewards[t], atol=1e-6))
            out.append({"scripted": scripted, "pickup": pickup} if same else None)
    finally:
        env.close()
    return out


def _episode_actions(ep: dict) -> np.ndarray:
    act = np.asarray(ep["action"])
    return act.argmax(-1) if act.ndim == 2 else act.astype(int)        # action[t]: the one that led to t


def pickup_counterfactuals(env_id: str, episodes: list[dict], notes: list[dict | None],
                           limit: int = ATTRIBUTION_EPISODES) -> list[dict]:
    """For the first ``limit`` annotated episodes with exactly one pickup: ``{"episode": index,
    "actions": (T,) the episode's actions with the PICKUP's replaced by a no-op, "rewards": (T,) the
    env's rewards under them}``. The no-op is the first action that, replayed in a fresh ``env_id``
    (reset with seed 0) from the state before the pickup, leaves the frame as it was with
    ``info["noop"]`` set; an episode where no action does is left out."""
    import gymnasium as gym

    import thick_envs  # noqa: F401

    picked = [(i, ep, int(np.flatnonzero(n["pickup"])[0])) for i, (ep, n) in enumerate(zip(episodes, notes, strict=True))
              if n is not None and int(n["pickup"].sum()) == 1][:limit]
    if not picked:
        return []
    env = gym.make(env_id, image_size=int(np.asarray(episodes[0]["image"]).shape[1]))
    out = []
    try:
        n_actions = int(env.action_space.n)
        for index, ep, t_pick in picked:
            actions = _episode_actions(ep)
            for candidate in range(n_actions):
                if candidate == actions[t_pick]:
                    continue
                obs, _ = env.reset(seed=0)
                rewards = np.zeros(len(actions), np.float32)
                for t in range(1, t_pick):
                    obs, rewards[t], *_ = env.step(int(actions[t]))
                before = obs
                obs, rewards[t_pick], term, trunc, info = env.step(candidate)
                if not (info.get("noop") and np.array_equal(obs, before)):
                    continue
                changed = actions.copy()
                changed[t_pick] = candidate
                for t in range(t_pick + 1, len(actions)):
                    if term or trunc:
                        break
                    obs, rewards[t], term, trunc, _ = env.step(int(actions[t]))
                out.append({"episode": index, "actions": changed, "rewards": rewards})
                break
    finally:
        env.close()
    return out


@torch.no_grad()
def imagined_open_loop(wm, first_image: np.ndarray, actions: np.ndarray) -> torch.Tensor:
    """The reward head's outputs ``(T,)`` (0 at step 0) along the model's own prior roll-out from
    the posterior of ``first_image`` under the action indices ``actions`` (``actions[t]`` leads to
    step t; ``actions[0]`` unused), mode latents, no gate noise."""
    batch = {"image": first_image[None, None], "action": np.zeros((1, 1, wm.action_dim), np.float32),
             "reward": np.zeros((1, 1), np.float32), "is_first": np.ones((1, 1), bool),
             "is_terminal": np.zeros((1, 1), bool)}
    posts, _ = wm.observe(batch, sample=False, noise=False)
    state = {k: v[:, 0] for k, v in posts.items() if k in ("c", "h", "z")}
    rewards = [torch.zeros(())]
    for a in actions[1:]:
        onehot = torch.zeros(1, wm.action_dim)
        onehot[0, int(a)] = 1.0
        state = wm.rssm.img_step(state, onehot, sample=False, noise=False, coarse=False)
        rewards.append(wm.heads.reward(wm.rssm.features(state)).reshape(()))
    return torch.stack(rewards)


def pickup_attribution(wm, episodes: list[dict], counterfactuals: list[dict]) -> dict | None:
    """``{"episodes", "imagined_with", "imagined_without", "true_with", "true_without"}``: see
    the module docstring. None without counterfactuals."""
    if not counterfactuals:
        return None
    def target(rewards) -> float:          # the true rewards as the reward head learns them, summed
        return float(wm.reward_target(torch.as_tensor(rewards, dtype=torch.float32))[1:].sum())

    sums = {k: [] for k in ("imagined_with", "imagined_without", "true_with", "true_without")}
    for cf in counterfactuals:
        ep = episodes[cf["episode"]]
        image = np.asarray(ep["image"])[0]
        sums["imagined_with"].append(float(imagined_open_loop(wm, image, _episode_actions(ep)).sum()))
        sums["imagined_without"].append(float(imagined_open_loop(wm, image, cf["actions"]).sum()))
        sums["true_with"].append(target(np.asarray(ep["reward"], np.float32)))
        sums["true_without"].append(target(cf["rewards"]))
    return {"episodes": len(counterfactuals), **{k: round(float(np.mean(v)), 4) for k, v in sums.items()}}


_ANNOTATED: dict[tuple, tuple[list[dict], list[dict | None], list[dict]]] = {}


def annotated_episodes(dataset, episodes: int,
                       env_id: str | None) -> tuple[list[dict], list[dict | None], list[dict]]:
    """The dataset's first ``episodes`` solved episodes, their :func:`scripted_annotations` and
    their :func:`pickup_counterfactuals` (a dataset folder's are replayed once per process)."""
    def annotate(eps, env_id):
        notes = scripted_annotations(env_id, eps) if env_id else [None] * len(eps)
        return eps, notes, pickup_counterfactuals(env_id, eps, notes) if env_id else []

    if not hasattr(dataset, "all_episodes"):
        from thick_agents.data.datasets import read_metadata

        env_id = read_metadata(dataset).get("env_id") or env_id
        key = (str(Path(dataset).resolve()), episodes, env_id)
        if key not in _ANNOTATED:
            _ANNOTATED[key] = annotate(_solved(dataset, episodes), env_id)
        return _ANNOTATED[key]
    return annotate(_solved(dataset, episodes), env_id)


def pickup_contexts(changes: list[np.ndarray], annotations: list[dict | None]) -> dict | None:
    """``{"count", "change_pct", "chance_pct", "change_rate"}`` of the annotated episodes'
    pickups: ``contexts_bench.score`` of the context changes ``changes`` (one bool array per
    episode) at the marked pickups, window ±1 step. None where no episode is annotated."""
    from thick_agents.benchmarks.contexts_bench import score

    pairs = [(ch, a["pickup"]) for ch, a in zip(changes, annotations, strict=True) if a is not None]
    if not pairs:
        return None
    s = score([c for c, _ in pairs], [m for _, m in pairs], window=1, kind="pickup")
    return {"count": s["pickups"], "change_pct": s["pickup_change_pct"], "chance_pct": s["pickup_chance_pct"],
            "change_rate": s["change_rate"]}


@torch.no_grad()
def diagnose(agent, dataset, episodes: int = 40, env_id: str | None = None) -> dict | None:
    """See the module docstring. ``agent``: a world-model agent with ``actor_critic``;
    ``dataset``: a dataset folder (or a replay) with solved episodes; ``env_id``: its task (default:
    the dataset's own, else the agent's), whose scripted policy gives ``p_scripted``. None for an
    agent without a discrete actor-critic of its own (PPO, Director's manager and worker,
    continuous actions)."""
    from thick_agents.behavior.actor_critic import Actor, ActorCritic
    from thick_agents.world_model.gatel0rd import context_changed

    ac = getattr(agent, "actor_critic", None)
    if not (isinstance(ac, ActorCritic) and isinstance(ac.actor, Actor) and ac.discrete):
        return None
    wm = agent.world_model
    p_next: dict[int, list[float]] = {k: [] for k in STEPS_TO_GO}
    p_scripted: dict[int, list[float]] = {k: [] for k in STEPS_TO_GO}
    value: dict[int, list[float]] = {k: [] for k in STEPS_TO_GO}
    imagined, rewards, changes, p_pickup = [], [], [], []
    long_v: dict[int, list[float]] = {k: [] for k in STEPS_TO_GO}
    change: dict[int, list[float]] = {k: [] for k in STEPS_TO_GO}
    eps, notes, counterfactuals = annotated_episodes(dataset, episodes, env_id or getattr(agent, "env_id", None))
    for ep, note in zip(eps, notes, strict=True):
        batch = {k: np.asarray(ep[k])[None] for k in KEYS}
        posts, _ = wm.observe(batch, sample=False, noise=False)
        feat = wm.rssm.features(posts)[0]                                  # (T, F)
        probs = ac.actor(feat).logits.exp()                                # (T, A), discrete actors
        v = ac.critic(feat).squeeze(-1)
        act = torch.as_tensor(batch["action"][0])
        actions = act.argmax(-1) if act.ndim == 2 else act.long()          # action[t]: the one that led to t
        T = feat.shape[0]
        if note is not None:                                               # on the item, before its PICKUP
            p_pickup.extend(float(probs[t - 1, actions[t]]) for t in np.flatnonzero(note["pickup"]))
        if ac.thick:
            last = lambda x: torch.cat([x, x[:, -1:]], 1)  # noqa: E731  (long_value drops the last state)
            v_long = ac.long_value(wm, {"c": last(posts["c"]), "z": last(posts["z"])})[0][0]
            changed = context_changed(posts["gate"])[0]
            changes.append(changed.cpu().numpy().astype(bool))
        for k in STEPS_TO_GO:                                              # state t = T-1-k, next action a_{t+1}
            t = T - 1 - k
            if t >= 0:
                p_next[k].append(float(probs[t, actions[t + 1]]))
                value[k].append(float(v[t]))
                if note is not None:
                    p_scripted[k].append(float(probs[t, int(note["scripted"][t])]))
                if ac.thick:
                    long_v[k].append(float(v_long[t]))
                    change[k].append(float(changed[t]) if t > 0 else 0.0)
        traj = ac.imagine(wm, posts)
        imagined.append(float(traj["reward"][:, 1:].mean()))
        r = torch.as_tensor(batch["reward"][0], dtype=torch.float32)
        rewards.append(wm.reward_target(r)[1:].mean().item())
    mean = lambda xs: round(float(np.mean(xs)), 4) if xs else None  # noqa: E731
    out = {"episodes": len(imagined), "scripted_episodes": sum(n is not None for n in notes),
           "uniform_p": round(1.0 / ac.action_dim, 4),
           "on_path": {str(k): {"p_next": mean(p_next[k]), "p_scripted": mean(p_scripted[k]), "value": mean(value[k]),
                                "n": len(p_next[k]), "n_scripted": len(p_scripted[k]),
                                **({"v_long": mean(long_v[k]), "context_change": mean(change[k])} if ac.thick else {})}
                       for k in STEPS_TO_GO},
           "imagined_reward": mean(imagined), "replay_reward": mean(rewards), "p_pickup": mean(p_pickup)}
    if ac.thick:
        out["pickup"] = pickup_contexts(changes, notes)
    out["pickup_attribution"] = pickup_attribution(wm, eps, counterfactuals)
    return out
