"""Every world-model agent learns on a continuous-action task (a Box action space).

``BoxCorridor`` is the corridor of ``toy_envs`` with a ``Box(-1, 1, (1,))`` action: a positive
action moves right, any other left. Each agent takes a random prefill, then trains a few updates
while acting with its own behaviour (actor, planner or worker): the world model's action input is
the raw continuous action (no one-hot), the stored actions are continuous and lie in the box,
every update changes the world model and its losses stay finite, and a save/load round trip keeps
the deterministic actions. Tiny models: a few seconds per agent.
"""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces

from toy_envs import TwoGoalCorridor

STEPS, PREFILL, TRAIN_EVERY = 45, 25, 5
TINY = dict(batch_size=4, seq_len=8, prefill=PREFILL, train_every=TRAIN_EVERY, cnn_depth=4, deter_dim=16,
            hidden_dim=16, stoch_categoricals=2, stoch_classes=4, context_dim=2, head_units=16, head_layers=1,
            hl_ap_units=16, hl_ap_layers=1, hl_f_units=16, hl_f_layers=1, actor_units=16, actor_layers=1,
            critic_units=16, critic_layers=1, lh_critic_units=16, lh_critic_layers=1, imag_horizon=3,
            lr=1e-3)
EXTRA = {
    "Plan2Explore": dict(disag_models=3, disag_layers=1, disag_units=16),
    "Director": dict(goal_vae_units=16, goal_vae_layers=1, seq_len=16),
    # a planner small enough to plan every env step in milliseconds
    "PlaNet": dict(cem_horizon=3, cem_candidates=16, cem_top_k=4, cem_iterations=2),
    "ThickPlaNet": dict(cem_horizon=3, cem_candidates=16, cem_top_k=4, cem_iterations=2, mcts_simulations=4),
}
ALGOS = ["DreamerV2", "ThickDreamer", "PlaNet", "ThickPlaNet", "Plan2Explore", "Director"]


class BoxCorridor(gym.ActionWrapper):
    """The two-goal corridor with one continuous action: > 0 moves right, otherwise left."""

    def __init__(self):
        super().__init__(TwoGoalCorridor())
        self.action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)

    def action(self, action):
        action = np.asarray(action, np.float32).reshape(-1)
        assert action.shape == (1,) and -1.0 <= action[0] <= 1.0, action
        return int(action[0] > 0)


@pytest.mark.parametrize("algo", ALGOS)
def test_agent_learns_and_acts_on_a_box_action_space(algo, tmp_path):
    import thick_agents

    cls = getattr(thick_agents, algo)
    torch.manual_seed(0)
    agent = cls(BoxCorridor(), preset="cpu-small", seed=0, device="cpu", **{**TINY, **EXTRA.get(algo, {})})
    wm = agent.world_model
    assert not agent.policy.discrete and not wm.discrete and wm.action_dim == 1
    before = {k: v.clone() for k, v in wm.state_dict().items()}
    agent.learn(STEPS, log_interval=0)
    assert agent._n_updates == agent.cfg.pretrain + (STEPS - PREFILL + 1) // TRAIN_EVERY == 1 + 4
    changed = [k for k, v in wm.state_dict().items() if v.dtype.is_floating_point and not torch.equal(v, before[k])]
    assert any(k.startswith("encoder") for k in changed) and any("rssm" in k for k in changed), changed
    for key, values in agent.train_metrics.items():
        assert len(values) == agent._n_updates and np.all(np.isfinite(values)), key
    # the replay holds the raw actions in [-1, 1], not one-hot: continuous draws, no two alike
    # (PlaNet's exploration noise is clipped at the bounds, so only those may repeat)
    actions = np.concatenate([ep["action"][1:, 0] for ep in agent.replay.all_episodes()])
    assert len(actions) == STEPS and np.all(np.abs(actions) <= 1.0)
    inner = actions[np.abs(actions) < 1.0]
    assert len(np.unique(inner)) == len(inner) >= STEPS - 5
    obs = np.stack([BoxCorridor().reset(seed=s)[0] for s in range(3)])
    a, _ = agent.predict(obs, deterministic=True)
    assert a.shape == (3, 1) and a.dtype == np.float32 and np.all(np.abs(a) <= 1.0)
    agent.save(tmp_path / "agent.zip")
    loaded = cls.load(tmp_path / "agent.zip", env=BoxCorridor(), device="cpu")
    if algo in ("PlaNet", "ThickPlaNet"):       # CEM samples its candidates: the same draws for both
        torch.manual_seed(3)
        a, _ = agent.predict(obs, deterministic=True)
        torch.manual_seed(3)
    b, _ = loaded.predict(obs, deterministic=True)
    np.testing.assert_allclose(a, b, atol=1e-6)
