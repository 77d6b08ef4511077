"""``thick bench plan-diagnosis``: why a trained planner acts as it does, on a MiniHack task.

For a trained PlaNet or THICK PlaNet (``model.zip``) and the dataset it learnt from:

* ``reward_head``: the reward head's prediction r̂_t on the dataset's posterior states, grouped
  by the true reward (the step penalty −0.01, 0, +1): whether imagined no-ops cost anything;
* ``episodes``: traced zero-shot episodes (``trace``: per step the action, reward, the agent's
  cell, the task item carried, the door open; for THICK PlaNet its high-level plans with MCTS's
  visit counts and Q-values, Â, â_{τ-1}, whether â_{τ-1} was taken), with ``noop_fraction``
  (steps that drew the penalty) and the action counts;
* ``start``: from each traced episode's first state, the imagined return of the scripted
  solution's first H actions (and its r̂ per step) against CEM's best candidate, the same actions
  without their PICKUP (``scripted_without_pickup``: a model that cannot tell standing on the
  item from taking it imagines the exit's reward for them too), CEM's mean score per first action
  split into Σr̂ and κ·Σsim, and (THICK) the high level's prediction per high-level action:
  prior, Δτ̂, r̂^γ, r̂^c, â_{τ-1}.

Everything is plain JSON (``--json``); nothing is trained.
"""
from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np
import torch

REWARD_GROUPS = {"penalty": lambda r: r < -0.005, "zero": lambda r: np.abs(r) <= 0.005, "positive": lambda r: r > 0.5}


@torch.no_grad()
def reward_head_by_group(agent, dataset, max_episodes: int = 100) -> dict:
    """Mean / std / count of r̂_t per true-reward group over the dataset's posterior states."""
    from thick_agents.data.datasets import open_dataset

    wm = agent.world_model
    replay = dataset if hasattr(dataset, "all_episodes") else open_dataset(Path(dataset), seed=0)
    preds, trues = [], []
    for ep in replay.all_episodes()[:max_episodes]:
        batch = {k: np.asarray(v)[None] for k, v in ep.items() if k in ("image", "action", "reward", "is_first", "is_terminal")}
        posts, _ = wm.observe(batch, sample=False, noise=False)
        r_hat = wm.heads.reward(wm.rssm.features(posts)).squeeze(-1)[0]
        preds.append(r_hat.cpu().numpy())
        trues.append(np.asarray(ep["reward"], np.float32))
    pred, true = np.concatenate(preds), np.concatenate(trues)
    out = {}
    for name, rule in REWARD_GROUPS.items():
        m = rule(true)
        out[name] = {"count": int(m.sum()), "true": float(true[m].mean()) if m.any() else None,
                     "pred_mean": round(float(pred[m].mean()), 4) if m.any() else None,
                     "pred_std": round(float(pred[m].std()), 4) if m.any() else None}
    return out


def _task_state(env) -> dict:
    ps = env.unwrapped.privileged_state()
    return {"cell": list(ps["agent"]), "items": list(ps["inventory"]), "door_open": bool(ps["open_doors"])}


@torch.no_grad()
def start_analysis(agent, env, obs, seed: int, kappa: float | None = None) -> dict:
    """Planning problem at an episode's first state (see the module docstring)."""
    from thick_agents.planning.cem import cem_plan
    from thick_agents.planning.mpc import imagined_returns
    from thick_agents.world_model.abstract import abstract_step_all
    from thick_envs.minihack.scripted import make_scripted_policy

    policy, wm = agent.policy, agent.world_model
    pc = policy.cfg.planner
    H, A = pc.cem_horizon, wm.action_dim
    post = policy.filter(obs[None], None, np.ones(1, bool), deterministic=True)
    goal, kappa = None, (pc.long_horizon_scale if kappa is None else kappa)
    out: dict = {}
    if policy.thick:
        hl = abstract_step_all(wm, post["c"], post["z"], sample=False)
        best, goal_logits, info = policy.planner.plan_subgoal(post["c"][0], post["z"][0], noise=False)
        goal = goal_logits[None]
        names = env.unwrapped.ACTIONS
        out["high_level"] = [{"A": k, "prior": round(float(hl["prior"][0, k]), 3),
                              "delta": round(float(hl["delta"][0, k]), 2),
                              "reward_gamma": round(float(hl["reward_gamma"][0, k]), 3),
                              "coarse_reward": round(float(hl["reward"][0, k]), 3) if "reward" in hl else None,
                              "a_before": names[int(hl["a_before"][0, k].argmax())],
                              "visits": int(info["visit_counts"][k])} for k in range(hl["prior"].shape[1])]
        out["mcts_best"] = int(best)
    # the scripted solution's first H actions from the same start (a copy of the env, same seed)
    script = make_scripted_policy(env.unwrapped.spec.id if env.unwrapped.spec else env.spec.id, noise=0.0, seed=0)
    import gymnasium as gym

    twin = gym.make(env.spec.id, image_size=env.unwrapped.image_size)
    twin.reset(seed=seed)
    acts = []
    for _ in range(H):
        a = script(None, twin)
        acts.append(a)
        _, _, term, trunc, _ = twin.step(a)
        if term or trunc:
            break
    twin.close()
    def one_hot(actions):
        seq = torch.zeros(1, 1, H, A)
        for t, a in enumerate(actions):
            seq[0, 0, t, a] = 1.0
        if len(actions) < H:                            # after the exit: repeat the last action
            seq[0, 0, len(actions):, actions[-1]] = 1.0
        return seq

    def score(actions, with_goal=True):
        return imagined_returns(wm, post, actions, goal if with_goal else None, kappa, sample=False,
                                continuation=pc.cem_continuation, similarity=pc.subgoal_similarity)

    names = env.unwrapped.ACTIONS
    seq = one_hot(acts)
    out["scripted_solution"] = {"actions": [names[a] for a in acts], "length": len(acts),
                                "imagined_return": round(float(score(seq)[0, 0]), 4),
                                "imagined_reward_sum": round(float(score(seq, False)[0, 0]), 4),
                                "imagined_rewards": imagined_rewards(wm, post, seq[0, 0])}
    if "PICKUP" in names and names.index("PICKUP") in acts:
        # the same actions without the PICKUP: a model that tells standing on the item from taking it
        # imagines no exit reward for them (on a grid the item hides under the hero either way)
        skip = list(acts)
        skip.remove(names.index("PICKUP"))
        skip_seq = one_hot(skip)
        out["scripted_without_pickup"] = {"actions": [names[a] for a in skip],
                                          "imagined_reward_sum": round(float(score(skip_seq, False)[0, 0]), 4),
                                          "imagined_rewards": imagined_rewards(wm, post, skip_seq[0, 0])}
    gen = torch.Generator().manual_seed(seed)
    _, info = cem_plan(lambda a: score(a), A, H, pc.cem_candidates, pc.cem_top_k, pc.cem_iterations, discrete=A,
                       generator=gen, batch=1)
    best_seq = info["best_actions"][0]
    out["cem_best"] = {"actions": [env.unwrapped.ACTIONS[int(i)] for i in best_seq.argmax(-1)],
                       "imagined_return": round(float(info["best_return"][0]), 4),
                       "imagined_reward_sum": round(float(score(best_seq[None, None], False)[0, 0]), 4)}
    # each first action: mean score of 200 random continuations, split into Σr̂ and κ·Σsim
    idx = torch.randint(A, (1, 200, H), generator=gen)
    per_first = []
    for a in range(A):
        idx[..., 0] = a
        cand = torch.nn.functional.one_hot(idx, A).float()
        total, rew = score(cand), score(cand, False)
        per_first.append({"action": env.unwrapped.ACTIONS[a], "reward_sum": round(float(rew.mean()), 4),
                          "kappa_sim_sum": round(float((total - rew).mean()), 4) if goal is not None else 0.0})
    out["first_action_scores"] = per_first
    return out


@torch.no_grad()
def imagined_rewards(wm, post: dict, actions: torch.Tensor) -> list[float]:
    """r̂ per step of the deterministic prior roll-out (the mode of z) of ``actions (H, A)`` from ``post``."""
    state = {k: post[k] for k in ("c", "h", "z")}
    rewards = []
    for action in actions:
        state = wm.rssm.img_step(state, action[None], False, coarse=False)
        rewards.append(round(float(wm.heads.reward(wm.rssm.features(state))[0, 0]), 4))
    return rewards


def trace_episode(agent, env_id: str, seed: int, max_steps: int | None = None, analyse_start: bool = True) -> dict:
    """One deterministic zero-shot episode, step by step (see the module docstring)."""
    import gymnasium as gym

    import thick_envs  # noqa: F401

    policy = agent.policy
    env = gym.make(env_id, image_size=policy.cfg.data.image_size)
    obs, _ = env.reset(seed=seed)
    names = env.unwrapped.ACTIONS
    result: dict = {"seed": seed}
    if analyse_start:
        result["start"] = start_analysis(agent, env, obs, seed)
    state, start, steps, ret, done = None, np.ones(1, bool), [], 0.0, False
    if policy.thick:
        policy.record_subgoals = True
        policy.subgoal_log.clear()
    limit = max_steps or env.spec.max_episode_steps or 200
    while not done and len(steps) < limit:
        n_logged = len(policy.subgoal_log) if policy.thick else 0
        action, state = agent.predict(obs, state=state, episode_start=start, deterministic=True)
        start = np.zeros(1, bool)
        obs, reward, term, trunc, info = env.step(int(action))
        done = term or trunc
        ret += reward
        row = {"t": len(steps), "action": names[int(action)], "reward": round(float(reward), 3), **_task_state(env)}
        if policy.thick:
            row["took_subgoal_action"] = bool(np.asarray(state.goal_passed)[0])
            for ev in policy.subgoal_log[n_logged:]:
                row["plan"] = {"A": int(ev["action"]), "a_before": names[int(np.asarray(ev["subgoal_action"]).argmax())],
                               "visits": [int(v) for v in ev["visit_counts"]],
                               "q": [None if np.isnan(q) else round(float(q), 3) for q in ev["q_values"]]}
        steps.append(row)
    env.close()
    if policy.thick:
        policy.record_subgoals = False
    noops = sum(1 for s in steps if -0.015 < s["reward"] < -0.005)
    result.update(steps=len(steps), success=bool(info.get("success", False)), episode_return=round(ret, 3),
                  noop_fraction=round(noops / max(len(steps), 1), 3),
                  action_counts=dict(Counter(s["action"] for s in steps)),
                  plans=sum(1 for s in steps if "plan" in s), trace=steps)
    return result


def run(model: str, dataset: str | None, env_id: str | None = None, episodes: int = 2, seed: int = 10_000,
        device: str = "auto", planner: dict | None = None) -> dict:
    from thick_agents.train import load_agent

    agent = load_agent(model, device=device)
    if planner:
        agent.set_planner(**planner)
    env_id = env_id or agent.env_id
    out = {"model": str(model), "env": env_id, "algo": "thick-planet" if agent.policy.thick else "planet",
           "planner": {k: getattr(agent.policy.cfg.planner, k) for k in agent.PLANNER_KEYS}}
    if dataset:
        out["reward_head"] = reward_head_by_group(agent, dataset)
    out["episodes"] = [trace_episode(agent, env_id, seed + k) for k in range(episodes)]
    return out
