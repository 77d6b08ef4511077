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


def test_a_subgoal_policy_gets_the_wrappers_own_counts(tmp_path):
    """On ``ThickSubgoals`` observations the profile adds the wrapper's counts; here the policy only
    PICKUPs, so its episode is known and replayed by hand through the same wrapper."""
    import gymnasium as gym

    from thick_agents.config import load_preset
    from thick_agents.sb3.wrappers import ThickSubgoals
    from thick_agents.trials import new_wrapped_ppo
    from thick_agents.world_model.thick_world_model import ThickWorldModel

    torch.manual_seed(0)
    small = dict(gate_layers=0, context_dim=4, deter_dim=32, stoch_categoricals=4, stoch_classes=4, hidden_dim=32,
                 cnn_depth=4, head_layers=1, head_units=32, hl_ap_layers=1, hl_ap_units=32, hl_f_layers=1,
                 hl_f_units=32)
    path = tmp_path / "world_model.pt"
    ThickWorldModel(load_preset("cpu-small", **small), action_dim=6).save(path)
    options = {"model": str(path), "subgoal_bonus": 0.5, "simulations": 2}
    ppo = new_wrapped_ppo("ppo:subgoals", ENV, 0, options)
    _force(ppo, [-30.0, -30.0, -30.0, -30.0, 0.0, -30.0])            # PICKUP, always
    profile = action_profile(ppo, ENV, episodes=1)
    assert profile["action_share"]["PICKUP"] == 1.0

    env = ThickSubgoals(gym.make(ENV, image_size=32), str(path), subgoal_bonus=0.5, simulations=2)
    env.reset(seed=10_000)
    steps, changes, replans, reached, bonus, done = 0, 0, 0, 0, 0.0, False
    while not done:
        _, _, terminated, truncated, info = env.step(4)
        thick, steps = info["thick"], steps + 1
        changes, replans = changes + thick["context_changed"], replans + thick["replanned"]
        reached, bonus = reached + thick["subgoal_reached"], bonus + thick["bonus"]
        done = terminated or truncated
    assert profile["steps"] == steps == 200                              # standing still until the time limit
    assert profile["thick"] == {"context_change_rate": round(changes / steps, 4),
                                "replans_per_step": round(replans / steps, 4),
                                "reached_per_episode": float(reached), "bonus_per_episode": round(bonus, 4)}
    assert replans >= 1 and changes >= 1                                 # the untrained contexts change
    assert 0.5 * 0.9 * reached - 1e-9 <= bonus <= 0.5 * reached + 1e-9    # 0.5 x sim, sim >= the 0.9 to reach
