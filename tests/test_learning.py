"""Learning is real: both agents beat a random policy on a task made to be learnable on CPU.

``TwoGoalCorridor(length=3)``: the agent starts in the middle cell, the goal is drawn left
or right each episode and shown in the image; the first move decides, so a random policy
and any constant action succeed 50 % of the time and only the state-dependent action
always. Fixed budget: 600 env steps (250 updates of a small model); seeds 0 and 1 of both
agents reached 100 % when this test was written (length 5 at 800 steps did not, reliably).
Entropy scale 0.1 (DreamerV2 uses 1e-3 over millions of steps): at this budget a smaller
one lets the actor collapse onto one action before the reward head has learned which side
pays, and it cannot recover within the budget.
"""
import pytest
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor

from thick_agents import DreamerV2, ThickDreamer
from toy_envs import TwoGoalCorridor

RANDOM_SUCCESS = 0.5  # by symmetry: the first (random) move decides
SMALL = dict(batch_size=8, seq_len=12, prefill=100, train_every=2, cnn_depth=8, deter_dim=64, hidden_dim=64,
          stoch_categoricals=8, stoch_classes=8, context_dim=4, head_units=64, head_layers=1,
          hl_ap_units=32, hl_ap_layers=1, hl_f_units=64, hl_f_layers=1, actor_units=64, actor_layers=1,
          critic_units=64, critic_layers=1, lh_critic_units=64, lh_critic_layers=1, imag_horizon=8,
          lr=1e-3, actor_lr=3e-4, actor_ent=0.1, critic_lr=1e-3, hl_lr=1e-3, slow_target_update=20)


@pytest.mark.parametrize("cls", [DreamerV2, ThickDreamer], ids=["dreamer", "thick"])
def test_agent_clearly_beats_random_within_a_fixed_budget(cls):
    agent = cls(TwoGoalCorridor(length=3), preset="cpu-small", seed=0, **SMALL)
    agent.learn(600)
    env = Monitor(TwoGoalCorridor(length=3))
    env.reset(seed=1000)
    success, _ = evaluate_policy(agent, env, n_eval_episodes=30, deterministic=True)
    assert success >= RANDOM_SUCCESS + 0.4, f"{cls.__name__} success {success:.2f} after 600 steps"
