"""``action_profile``: an SB3 policy's entropy and action shares on its own sampled episodes,
checked against policies whose answer is known by hand."""
import numpy as np
import pytest
import torch
from stable_baselines3 import PPO

from thick_agents.benchmarks.policy_profile import action_profile

ENV = "thick/KeyCorridor-L2-v0"


@pytest.fixture(scope="module")
def ppo():
    import thick_envs  # noqa: F401

    return PPO("CnnPolicy", ENV, seed=0, device="cpu", n_steps=64, batch_size=32)


def _force(model, logits):
    """Make the policy's logits ``logits`` whatever it sees: zero weights, bias = logits."""
    with torch.no_grad():
        model.policy.action_net.weight.zero_()
        model.policy.action_net.bias.copy_(torch.tensor(logits, dtype=torch.float32))


def test_a_uniform_policy_has_log_n_entropy_and_even_shares(ppo):
    _force(ppo, [0.0] * 6)
    profile = action_profile(ppo, ENV, episodes=1)
    assert profile["entropy"] == pytest.approx(np.log(6), abs=1e-4)
    assert profile["uniform_entropy"] == pytest.approx(np.log(6), abs=1e-4)
    shares = profile["action_share"]
    assert set(shares) >= {"PICKUP", "APPLY"} and sum(shares.values()) == pytest.approx(1.0, abs=1e-3)
    assert profile["steps"] > 50 and all(0.05 < v < 0.3 for v in shares.values())   # ~1/6 each


def test_a_policy_that_never_picks_up(ppo):
    logits = [0.0, 0.0, 0.0, 0.0, -30.0, -30.0]          # PICKUP and APPLY: probability ~1e-13
    _force(ppo, logits)
    profile = action_profile(ppo, ENV, episodes=1)
    assert profile["action_share"]["PICKUP"] == profile["action_share"]["APPLY"] == 0.0
    assert profile["entropy"] == pytest.approx(np.log(4), abs=1e-4)   # uniform over the four moves
    assert profile["success_rate"] == 0.0                              # the door needs the key
