"""Director: worker reward, manager timing in predict, save/load, and the
worker reaching a shown goal (slow; ``thick_agents.benchmarks.director_goal_bench`` covers it)."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from thick_agents.benchmarks.director_goal_bench import ShownGoalCorridor, random_walk_success, run
from thick_agents.behavior.director import cosine_max

# The smallest model that still runs the whole agent (a few seconds per test on CPU).
TINY = dict(deter_dim=16, stoch_categoricals=4, stoch_classes=4, hidden_dim=16, cnn_depth=4, head_units=16,
            head_layers=1, actor_units=16, actor_layers=1, critic_units=16, critic_layers=1, goal_vae_units=16,
            goal_vae_layers=1, batch_size=2, seq_len=16, prefill=20, train_every=5)


def tiny_director(env=None, **overrides):
    from thick_agents.algorithms.director import Director

    return Director(env if env is not None else ShownGoalCorridor(), seed=0, device="cpu", **{**TINY, **overrides})


def test_the_release_actor_options_reach_manager_and_worker():
    """``manager_ent_target`` / ``manager_actor_lr`` reach the manager only, ``worker_ent_target``
    the worker only, ``director_return_norm`` both; defaults: behaviour's fixed scale, lr, norm.
    The adaptive scale moves during training (it starts at 1)."""
    plain = tiny_director().hierarchy
    for ac in (plain.manager, plain.worker):
        assert not ac.entropy_bonus.adaptive and ac.return_norm.impl == "none"
    assert plain.manager.cfg.actor_lr == plain.worker.cfg.actor_lr
    agent = tiny_director(manager_ent_target=0.5, manager_actor_lr=2e-3, director_return_norm="advantage_std")
    h = agent.hierarchy
    assert h.manager.entropy_bonus.adaptive and not h.worker.entropy_bonus.adaptive
    assert h.manager.cfg.actor_lr == 2e-3 and h.worker.cfg.actor_lr == plain.worker.cfg.actor_lr
    assert h.manager.actor_opt.param_groups[0]["lr"] == 2e-3
    assert h.manager.return_norm.impl == h.worker.return_norm.impl == "advantage_std"
    assert h.manager.entropy_bonus.scale.shape == (agent.cfg.skill_categoricals,)   # one per categorical
    agent.learn(40)
    assert not torch.equal(h.manager.entropy_bonus.scale, torch.ones(agent.cfg.skill_categoricals))
    assert tiny_director(worker_ent_target=0.5).hierarchy.worker.entropy_bonus.adaptive


# ------------------------------------------------------------------------- (a) worker reward
def test_cosine_max_on_hand_computed_vectors():
    g = torch.tensor([3.0, 4.0])                               # |g| = 5
    cases = {(6.0, 8.0): 50 / 100,                               # same direction, |s| = 10: (g.s) / 10^2
             (3.0, 4.0): 1.0, (1.5, 2.0): 12.5 / 25,             # s = g; |s| = 2.5 < |g|: (g.s) / 5^2
             (4.0, -3.0): 0.0, (-3.0, -4.0): -1.0, (0.0, 5.0): 20 / 25}
    for s, want in cases.items():
        assert cosine_max(g, torch.tensor(s)).item() == pytest.approx(want, abs=1e-6)
    batch = cosine_max(g.expand(2, 3, 2), torch.tensor([6.0, 8.0]).expand(2, 3, 2))
    assert batch.shape == (2, 3) and torch.allclose(batch, torch.full((2, 3), 0.5))


def test_worker_pieces_reward_each_state_against_its_own_goal():
    """split_traj: K+1-state pieces, the piece's last state (where the next goal starts) is still
    rewarded against the piece's goal; the manager's abstract rewards are segment means."""
    agent = tiny_director(skill_duration=2, director_horizon=4, manager_expl_weight=0.0)
    hier = agent.hierarchy
    N, D, F = 1, 16, agent.world_model.rssm.feat_dim
    h = torch.tensor([[1.0], [2.0], [3.0], [4.0], [5.0]]).expand(5, D)[None] * torch.linspace(0.5, 1, D)
    goal_a, goal_b = torch.ones(D), -torch.ones(D)
    traj = {"feat": torch.zeros(N, 5, F), "h": h, "action": torch.zeros(N, 4, 2),
            "skill": torch.zeros(N, 2, 16), "goal": torch.stack([goal_a, goal_a, goal_b, goal_b])[None],
            "reward": torch.tensor([[0.0, 1.0, 3.0, 5.0, 7.0]]), "discount": torch.full((N, 5), 0.99),
            "weight": torch.ones(N, 5)}
    w = hier.worker_traj(traj)
    assert w["feat"].shape == (2, 3, F + D) and w["action"].shape == (2, 2, 2)
    want_a = torch.stack([cosine_max(goal_a, h[0, t]) for t in (0, 1, 2)])
    want_b = torch.stack([cosine_max(goal_b, h[0, t]) for t in (2, 3, 4)])
    assert torch.allclose(w["reward"], torch.stack([want_a, want_b]))
    assert torch.equal(w["feat"][0, :, F:], goal_a.expand(3, D)) and torch.equal(w["feat"][1, :, F:], goal_b.expand(3, D))
    m = hier.manager_traj(traj)                     # rewards of s_1, s_2 -> (1 + 3) / 2; s_3, s_4 -> (5 + 7) / 2
    assert torch.allclose(m["reward"], torch.tensor([[0.0, 2.0, 6.0]]))
    assert torch.allclose(m["discount"][:, :2], torch.full((1, 2), 0.99 * 1.0))  # γ · Π P(continue) = γ · 1
    assert m["action"].shape == (1, 2, 16) and m["feat"].shape == (1, 3, F)



def test_absorbing_termination_hand_computed():
    """s_1 ends the episode (P(continue) 0): 'absorbing' pays its reward again at s_2, keeps γ and
    stops cutting the weights; with it, reaching a goal that ends the episode is worth more than
    circling near it, which 'cut' (the release) prefers."""
    from thick_agents.behavior.director import absorbing_returns
    from thick_agents.behavior.returns import lambda_return

    g = 0.5
    r, d, w = absorbing_returns(torch.tensor([[1.0, 2.0, 3.0]]), torch.tensor([[g, 0.0, g]]),
                                torch.tensor([[0.8, 0.4, 0.0]]), g)
    assert torch.allclose(r, torch.tensor([[1.0, 2.0, 2.0]]))
    assert torch.allclose(d, torch.full((1, 3), g)) and torch.allclose(w, torch.tensor([[0.8, 0.4, 0.2]]))
    # the rewards keep their graph (dynamics gradients): dE/dr by hand, r_1 counted at t = 1 and 2
    rew = torch.tensor([[1.0, 2.0, 3.0]], requires_grad=True)
    absorbing_returns(rew, torch.tensor([[g, 0.0, g]]), torch.ones(1, 3), g)[0].sum().backward()
    assert torch.allclose(rew.grad, torch.tensor([[1.0, 2.0, 0.0]]))
    # reach the goal (reward 1, terminal) vs circle beside it (0.5 a step); 4 steps, γ 0.9, λ 1
    gamma, zero_v = 0.9, torch.zeros(1, 5)
    reach_r, reach_d = torch.tensor([[1.0, 1.0, 1.0, 1.0]]), torch.tensor([[0.0, 0.0, 0.0, 0.0]])
    circle_r, circle_d = torch.full((1, 4), 0.5), torch.full((1, 4), gamma)
    cut = [lambda_return(x, zero_v, y, 1.0)[0, 0] for x, y in ((reach_r, reach_d), (circle_r, circle_d))]
    assert cut[0] < cut[1]                                   # the release's worker avoids the goal
    ab_r, ab_d, _ = absorbing_returns(reach_r, reach_d, torch.ones(1, 4), gamma)
    assert lambda_return(ab_r, zero_v, ab_d, 1.0)[0, 0] > cut[1]

# ------------------------------------------------------------------- (b) manager every K steps
def test_manager_sets_a_goal_every_k_steps_and_at_episode_starts():
    agent = tiny_director()
    K = agent.cfg.skill_duration
    assert K == 8 and agent.cfg.director_horizon == 16 and agent.cfg.train_every == 5
    env = ShownGoalCorridor()
    obs = np.stack([env.reset(seed=0)[0], env.reset(seed=1)[0]])
    state, goals, ages = None, [], []
    restart_at = 11                                    # env 0 starts a new episode at step 11
    for t in range(26):
        starts = np.array([t == 0 or t == restart_at, t == 0])
        _, state = agent.predict(obs, state=state, episode_start=starts, deterministic=False)
        goals.append(state.goal.copy())
        ages.append(state.goal_age.copy())
    goals, ages = np.stack(goals), np.stack(ages)
    new0 = [0, 8, 11, 19]                              # env 0: K steps, reset, K steps after the reset
    new1 = [0, 8, 16, 24]
    for env_i, new in ((0, new0), (1, new1)):
        changed = [t for t in range(1, 26) if not np.array_equal(goals[t, env_i], goals[t - 1, env_i])]
        assert changed == new[1:], (env_i, changed)
        assert all(ages[t, env_i] == 1 for t in new)
        assert ages[:, env_i].max() == K
    assert goals.shape == (26, 2, agent.world_model.rssm.H)
    # the state is a plain tuple to SB3 and round-trips as one
    _, again = agent.predict(obs, state=tuple(state), episode_start=np.zeros(2, bool))
    assert tuple(again.goal_age) == tuple(np.where(state.goal_age >= K, 1, state.goal_age + 1))


def test_set_goal_holds_for_k_steps():
    agent = tiny_director()
    obs = ShownGoalCorridor().reset(seed=0)[0][None]
    _, state = agent.predict(obs, episode_start=np.array([True]))
    goal = np.full((1, agent.world_model.rssm.H), 0.25, np.float32)
    state = agent.policy.set_goal(state, goal)
    for _ in range(agent.cfg.skill_duration):
        _, state = agent.predict(obs, state=state, episode_start=np.array([False]))
        assert np.array_equal(state.goal, goal)
    _, state = agent.predict(obs, state=state, episode_start=np.array([False]))
    assert not np.array_equal(state.goal, goal)        # then the manager takes over again
    with pytest.raises(ValueError, match="h-space"):
        agent.policy.set_goal(state, np.zeros((1, 3)))


# --------------------------------------------------------------- (c) learn, save, load, evaluate
def test_learn_save_load_and_evaluate_policy(tmp_path):
    import gymnasium as gym
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.monitor import Monitor

    import thick_agents
    from thick_agents.compare import WORLD_MODEL_ALGOS
    from thick_agents.registry import algo_class

    assert "director" in WORLD_MODEL_ALGOS and algo_class("director") is thick_agents.Director
    agent = tiny_director(gym.make("thick/Corridor-v0", image_size=32))
    agent.learn(60)
    assert agent._n_updates == 1 + (60 - 20 + 1) // 5   # the pretrain update, then every 5 env steps from 20 on
    metrics = agent.train()
    for key in ("goal/rec", "goal/kl", "worker/actor_loss", "manager/actor_loss", "manager/goal_reward"):
        assert np.isfinite(metrics[key]), key
    assert 0 < metrics["goal/kl_scale"] <= 1
    agent.save(tmp_path / "director.zip")
    loaded = type(agent).load(tmp_path / "director.zip")
    for (k, a), (k2, b) in zip(agent.policy.state_dict().items(), loaded.policy.state_dict().items()):
        assert k == k2 and torch.equal(a, b), k
    assert loaded.hierarchy.goal_vae.opt.state_dict()["state"], "optimiser state restored"
    env = gym.make("thick/Corridor-v0", image_size=32)
    obs, _ = env.reset(seed=3)
    state = agent.policy.set_goal(agent.policy.initial_state(1), np.zeros((1, agent.world_model.rssm.H)))
    a1, s1 = agent.predict(obs, state=state, episode_start=np.array([False]), deterministic=True)
    a2, s2 = loaded.predict(obs, state=state, episode_start=np.array([False]), deterministic=True)
    assert a1 == a2 and np.allclose(s1.h, s2.h)
    returns = {}
    for name, model in (("agent", agent), ("loaded", loaded)):
        monitored = Monitor(gym.make("thick/Corridor-v0", image_size=32))
        monitored.reset(seed=4)                  # the same goals for both
        returns[name], _ = evaluate_policy(model, monitored, n_eval_episodes=6, return_episode_rewards=True)
    assert returns["loaded"] == returns["agent"] and len(returns["agent"]) == 6   # the loaded agent acts as the saved one
    agent.save_replay_buffer(tmp_path / "replay")
    fresh = tiny_director(gym.make("thick/Corridor-v0", image_size=32))
    fresh.load_replay_buffer(tmp_path / "replay", attach=False)
    # every stored step comes back, but the open episode's lone first frame (no transition yet) is not saved
    assert len(fresh.replay) > 0 and len(agent.replay) - len(fresh.replay) in (0, 1)


def test_random_walk_baseline_is_exact():
    assert random_walk_success(3, 0, budget=3) == pytest.approx(1 / 8)            # only left-left-left
    assert random_walk_success(3, 0, budget=2) == 0.0
    # budget 5 from 3 to 0: first passage at step 3 (1/8) or step 5 (3 paths of 32: RLLLL, LRLLL, LLRLL)
    assert random_walk_success(3, 0, budget=5) == pytest.approx(1 / 8 + 3 / 32)
    assert random_walk_success(6, 6, budget=1) == pytest.approx(0.5)              # clipped at the wall


# ----------------------------------------------------------- (d) the worker reaches a shown goal
@pytest.mark.slow
def test_worker_reaches_a_shown_goal_more_often_than_random():
    """~2-3 min on 2 cores: `python -m thick_agents.benchmarks.director_goal_bench` runs the same."""
    result = run(updates=300, seed=0)
    assert result["worker_success"] >= result["random_success"] + 0.4, result


def test_thick_bench_director_goal_reports_every_pair_against_the_exact_random_walk(capsys):
    """`thick bench director-goal` wiring (1 update: no claim about the worker; the slow test above makes it)."""
    import json

    from thick_agents.cli import main

    assert main(["bench", "director-goal", "--updates", "1", "--device", "cpu", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    pairs = [(s, g) for s in range(7) for g in range(7) if abs(s - g) >= 3]
    assert (result["pairs"], result["budget"], result["updates"]) == (len(pairs), 8, 1) == (20, 8, 1)
    assert result["random_success"] == pytest.approx(np.mean([random_walk_success(s, g) for s, g in pairs]))
    assert result["worker_success"] == pytest.approx(1 - len(result["failed_pairs"]) / 20)
    assert all(tuple(p) in pairs for p in result["failed_pairs"])


class ContinuousShownGoalCorridor(ShownGoalCorridor):
    """The same corridor with a ``Box(-1, 1, (1,))`` action: positive moves right, else left."""

    def __init__(self, **kw):
        super().__init__(**kw)
        import gymnasium as gym

        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def step(self, action):
        assert self.action_space.contains(np.asarray(action, np.float32)), action
        return super().step(1 if float(np.asarray(action).reshape(-1)[0]) > 0 else 0)


def test_continuous_actions_learn_act_save_load(tmp_path):
    """Director on a Box action space: the worker's actor is a truncated normal, actions stay in
    the box, the world model's action head is Gaussian, and save/load keeps the policy."""
    from thick_agents.behavior.actor_critic import TruncNormalDist

    agent = tiny_director(ContinuousShownGoalCorridor())
    assert not agent.world_model.discrete and agent.world_model.action_dim == 1
    agent.learn(60)
    metrics = agent.train()
    for key in ("goal/rec", "worker/actor_loss", "manager/actor_loss", "worker/actor_grad_norm"):
        assert np.isfinite(metrics[key]), key
    assert agent.hierarchy.worker.actor_grad == "dynamics"        # DreamerV2's rule for continuous actions
    feat = torch.zeros(1, agent.hierarchy.worker.actor.net.net[0].in_features)
    assert isinstance(agent.hierarchy.worker.actor(feat), TruncNormalDist)
    obs, _ = agent.env.envs[0].reset(seed=1) if hasattr(agent.env, "envs") else agent.env.reset()
    actions = [agent.predict(obs, deterministic=False)[0] for _ in range(20)]
    assert all(a.shape == (1,) and -1.0 <= float(a[0]) <= 1.0 for a in actions)
    assert len({round(float(a[0]), 4) for a in actions}) > 1       # sampled, not constant
    agent.save(tmp_path / "director.zip")
    loaded = type(agent).load(tmp_path / "director.zip", env=ContinuousShownGoalCorridor())
    state = agent.policy.set_goal(agent.policy.initial_state(1), np.zeros((1, agent.world_model.rssm.H)))
    a1, _ = agent.predict(obs, state=state, episode_start=np.array([False]), deterministic=True)
    a2, _ = loaded.predict(obs, state=state, episode_start=np.array([False]), deterministic=True)
    np.testing.assert_allclose(a1, a2, atol=1e-6)
