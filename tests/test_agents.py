"""DreamerV2 / ThickDreamer as SB3 algorithms: learn, callbacks, predict, evaluate, save/load."""
import numpy as np
import pytest
import torch
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor

from thick_agents import DreamerV2, ThickDreamer
from thick_agents.sb3 import ThickPolicy
from toy_envs import TwoGoalCorridor

# a very small model and loop, so a few hundred env steps train in seconds
TINY = dict(batch_size=4, seq_len=12, prefill=40, train_every=10, cnn_depth=8, deter_dim=32, hidden_dim=32,
            stoch_categoricals=4, stoch_classes=4, context_dim=4, head_units=32, head_layers=1,
            hl_ap_units=32, hl_ap_layers=1, hl_f_units=32, hl_f_layers=1, actor_units=32, actor_layers=1,
            critic_units=32, critic_layers=1, lh_critic_units=32, lh_critic_layers=1, imag_horizon=5)


class CountingCallback(BaseCallback):
    def __init__(self):
        super().__init__()
        self.started = self.ended = 0
        self.steps = 0

    def _on_training_start(self):
        self.started += 1

    def _on_step(self):
        self.steps += 1
        return True

    def _on_training_end(self):
        self.ended += 1


@pytest.fixture(scope="module", params=[DreamerV2, ThickDreamer], ids=["dreamer", "thick"])
def trained(request):
    agent = request.param(TwoGoalCorridor(), preset="cpu-small", seed=0, **TINY)
    callback = CountingCallback()
    agent.learn(total_timesteps=150, callback=callback)
    return agent, callback


def test_learn_honours_callbacks_and_trains(trained):
    agent, callback = trained
    assert callback.started == 1 and callback.ended == 1 and callback.steps == 150
    assert agent.num_timesteps == 150
    # the release's pretrain update(s) right after the prefill, then one update every train_every steps
    assert agent.cfg.loop.pretrain == 1
    assert agent._n_updates == agent.cfg.loop.pretrain + (150 - TINY["prefill"]) // TINY["train_every"]
    assert agent.replay.num_episodes > 5
    assert isinstance(agent.policy, ThickPolicy)
    assert (agent.world_model.high_level is not None) == isinstance(agent, ThickDreamer)


def _hand_rolled_returns(model, n_episodes: int, seed: int) -> list[float]:
    """evaluate_policy's loop written out: deterministic actions, the latent carried, reset per episode."""
    env = TwoGoalCorridor()
    env.reset(seed=seed)                          # seeds the goals of the episodes that follow
    returns = []
    for _ in range(n_episodes):
        obs, _ = env.reset()
        state, start, total, done = None, np.array([True]), 0.0, False
        while not done:
            action, state = model.predict(obs[None], state=state, episode_start=start, deterministic=True)
            obs, reward, terminated, truncated, _ = env.step(int(action[0]))
            total, start, done = total + reward, np.array([False]), terminated or truncated
        returns.append(total)
    return returns


def test_evaluate_policy_with_agent_and_policy(trained):
    agent, _ = trained
    want = _hand_rolled_returns(agent, 6, seed=5)
    for model in (agent, agent.policy):
        env = Monitor(TwoGoalCorridor())
        env.reset(seed=5)
        returns, _ = evaluate_policy(model, env, n_eval_episodes=6, return_episode_rewards=True)
        assert returns == pytest.approx(want), type(model).__name__


def test_predict_carries_the_latent_state_batched_over_envs(trained):
    agent, _ = trained
    env = TwoGoalCorridor()
    obs = np.stack([env.reset(seed=s)[0] for s in range(3)])
    actions, state = agent.predict(obs, deterministic=True)
    h, c, z, prev_a = state                      # an AgentState is still SB3's tuple of arrays
    assert state._fields == ("h", "c", "z", "action") and state.h is h
    assert actions.shape == (3,) and h.shape[0] == 3 and prev_a.shape == (3, 2)
    assert c.shape[1] == (4 if isinstance(agent, ThickDreamer) else 0)
    _, state2 = agent.predict(obs, state=state, episode_start=np.zeros(3, bool), deterministic=True)
    assert not np.allclose(state2[0], h)  # the filter moved on
    _, state3 = agent.predict(obs, state=state, episode_start=np.ones(3, bool), deterministic=True)
    np.testing.assert_allclose(state3[0], h, atol=1e-6)  # episode_start resets to a fresh latent
    single, _ = agent.predict(obs[0], deterministic=True)
    assert np.ndim(single) == 0


def test_save_load_gives_identical_deterministic_actions(trained, tmp_path):
    agent, _ = trained
    agent.save(tmp_path / "agent.zip")
    loaded = type(agent).load(tmp_path / "agent.zip", env=TwoGoalCorridor())
    assert loaded.num_timesteps == agent.num_timesteps and loaded.config == agent.config
    env = TwoGoalCorridor()
    obs = np.stack([env.reset(seed=s)[0] for s in range(4)])
    state_a = state_b = None
    for _ in range(3):
        a, state_a = agent.predict(obs, state_a, deterministic=True)
        b, state_b = loaded.predict(obs, state_b, deterministic=True)
        np.testing.assert_array_equal(a, b)
        np.testing.assert_allclose(state_a[0], state_b[0], atol=1e-6)
    # the loaded agent keeps training (that it trains on exactly as the uninterrupted agent,
    # optimiser states included, is test_resume_equivalence.py's)
    loaded.learn(20, reset_num_timesteps=False)
    assert loaded.num_timesteps == agent.num_timesteps + 20


def test_policy_saves_and_loads_alone(trained, tmp_path):
    agent, _ = trained
    agent.policy.save(tmp_path / "policy.pt")
    policy = ThickPolicy.load(tmp_path / "policy.pt")
    obs = TwoGoalCorridor().reset(seed=3)[0]
    assert policy.predict(obs, deterministic=True)[0] == agent.predict(obs, deterministic=True)[0]


def test_bad_checkpoints_give_clear_errors(trained, tmp_path):
    agent, _ = trained
    with pytest.raises(FileNotFoundError):
        ThickDreamer.load(tmp_path / "missing.zip")
    (tmp_path / "junk.zip").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="not a readable agent checkpoint"):
        ThickDreamer.load(tmp_path / "junk.zip")
    agent.save(tmp_path / "agent.zip")
    other = DreamerV2 if isinstance(agent, ThickDreamer) else ThickDreamer
    with pytest.raises(ValueError, match=f"load it with {type(agent).__name__}.load"):
        other.load(tmp_path / "agent.zip")
    truncated = tmp_path / "truncated.zip"
    truncated.write_bytes((tmp_path / "agent.zip").read_bytes()[:2000])
    with pytest.raises(ValueError):
        type(agent).load(truncated)
    (tmp_path / "policy.pt").write_bytes(b"garbage")
    with pytest.raises(ValueError, match="not a readable ThickPolicy"):
        ThickPolicy.load(tmp_path / "policy.pt")


def test_foreign_sb3_zip_is_refused(tmp_path):
    from stable_baselines3 import PPO

    PPO("MlpPolicy", "CartPole-v1", n_steps=64).save(tmp_path / "ppo.zip")
    with pytest.raises(ValueError, match="not a THICK toolkit agent"):
        ThickDreamer.load(tmp_path / "ppo.zip")


def test_registered_task_with_two_envs():
    agent = ThickDreamer("thick/PinPadThree-v0", preset="cpu-small", n_envs=2, seed=1, **TINY)
    assert agent.env.num_envs == 2 and agent.observation_space.shape == (32, 32, 3)
    agent.learn(total_timesteps=80)
    assert agent.num_timesteps == 80 and agent._n_updates > 0
    actions, state = agent.predict(agent.env.reset(), deterministic=False)
    assert actions.shape == (2,) and state[0].shape[0] == 2


def test_a_box_policy_maps_actions_into_the_box_and_back():
    """The policy's action mapping on a Box space; every agent learning on a Box task is
    test_continuous_agents.py's."""
    import gymnasium as gym

    agent = DreamerV2(gym.make("thick/PinPadThree-v0", image_size=32), preset="cpu-small", seed=0, **TINY)
    # map a continuous task: the actor outputs lie in the Box and are stored as such
    from gymnasium import spaces

    box = ThickPolicy(spaces.Box(0, 255, (32, 32, 3), np.uint8), spaces.Box(-2, 2, (3,), np.float32),
                      agent.config, thick=True)
    actions, _ = box.predict(np.zeros((2, 32, 32, 3), np.uint8))
    assert actions.shape == (2, 3) and np.all(np.abs(actions) <= 2)
    back = box.to_model_action(actions)
    np.testing.assert_allclose(box.to_env_action(torch.as_tensor(back)), actions, atol=1e-5)


def test_cli_train_then_enjoy_writes_model_curve_and_gif(tmp_path, capsys):
    from thick_agents.cli import main

    logdir = tmp_path / "run"
    args = ["train", "--algo", "dreamer", "--env", "thick/PinPadThree-v0", "--steps", "60", "--logdir", str(logdir),
            "--eval-every", "30", "--eval-episodes", "1", "--checkpoint-every", "30", "--quiet"]
    args += sum([["--set", f"{k}={v}"] for k, v in {**TINY, "prefill": 30}.items()], [])
    args += ["--set", "image_size=32"]
    import gymnasium as gym

    gym.register("thick-test/ShortPinPad-v0", entry_point="thick_envs.pinpad:PinPadEnv", max_episode_steps=20)
    args[args.index("thick/PinPadThree-v0")] = "thick-test/ShortPinPad-v0"
    assert main(args) == 0
    out = capsys.readouterr().out
    assert (logdir / "model.zip").is_file() and (logdir / "learning_curve.png").is_file()
    assert any((logdir / "replay").glob("*.npz")) and any((logdir / "checkpoints").glob("*.zip"))
    assert "learning curve" in out
    gif = tmp_path / "episode.gif"
    assert main(["enjoy", "--model", str(logdir / "model.zip"), "--out", str(gif), "--max-steps", "5"]) == 0
    assert gif.is_file() and gif.stat().st_size > 100
    assert main(["train", "--algo", "nope", "--env", "thick/PinPadThree-v0"]) == 2
    assert "unknown --algo" in capsys.readouterr().err
