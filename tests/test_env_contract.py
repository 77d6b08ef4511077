"""The public contract of every registered ``thick/`` task (DESIGN.md, "Environments")."""
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

import thick_envs

EXPECTED = {
    "thick/EscapeRoom-v0": (spaces.Discrete(6), 400),
    "thick/WandOfDeath-Advanced-v0": (spaces.Discrete(6), 400),
    "thick/WaterCrossing-Ring-v0": (spaces.Discrete(5), 200),
    "thick/KeyRoom-Fixed-S5-v0": (spaces.Discrete(6), 200),
    "thick/River-v0": (spaces.Discrete(4), 400),
    "thick/PinPadThree-v0": (spaces.Discrete(5), 2000),
    "thick/PinPadFour-v0": (spaces.Discrete(5), 2000),
    "thick/PinPadFive-v0": (spaces.Discrete(5), 2000),
    "thick/Pusher-Dense-v0": (spaces.Box(-1, 1, (2,), np.float32), 50),
    "thick/Pusher-Sparse-v0": (spaces.Box(-1, 1, (2,), np.float32), 50),
    "thick/Door-v0": (spaces.Box(-1, 1, (3,), np.float32), 50),
    "thick/PickUp-v0": (spaces.Box(-1, 1, (3,), np.float32), 50),
}
EXTRA = {  # small non-paper tasks (demo, learning tests)
    "thick/Corridor-v0": (spaces.Discrete(2), 8),
    "thick/Corridor-Long-v0": (spaces.Discrete(2), 20),
    **{f"thick/KeyCorridor-L{n}-v0": (spaces.Discrete(6), 200) for n in (2, 4, 6, 8, 10, 12)},  # the release's
}
ALL_IDS = list(EXPECTED) + list(EXTRA)
# One of each backend for the slower checks (vectorised envs, SB3 training).
ONE_PER_BACKEND = ["thick/KeyRoom-Fixed-S5-v0", "thick/PinPadThree-v0", "thick/Pusher-Dense-v0"]


def test_every_task_of_the_paper_is_registered():
    assert set(thick_envs.ENV_IDS) == set(EXPECTED)
    assert set(thick_envs.EXTRA_IDS) == set(EXTRA)
    for env_id in ALL_IDS:
        assert env_id in gym.registry


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_spaces_and_episode_length(env_id):
    action_space, max_steps = {**EXPECTED, **EXTRA}[env_id]
    env = gym.make(env_id)
    try:
        assert env.observation_space == spaces.Box(0, 255, (64, 64, 3), np.uint8)
        assert env.action_space == action_space
        assert env.spec.max_episode_steps == max_steps
        obs, info = env.reset(seed=0)
        assert obs.shape == (64, 64, 3) and obs.dtype == np.uint8
        assert isinstance(info["success"], (bool, np.bool_)) and info["is_success"] == info["success"]
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert env.observation_space.contains(obs)
        assert np.isscalar(reward) and isinstance(info["success"], (bool, np.bool_))
        assert info["is_success"] == info["success"]  # the key SB3's Monitor / EvalCallback read
    finally:
        env.close()


# Warnings of the checkers that are known and accepted, as (message regex, category, reason).
# None at present: every registered task passes both checkers without a single warning.
KNOWN_CHECKER_WARNINGS: list[tuple[str, type[Warning], str]] = []


def strict_check(env) -> None:
    """Gymnasium's and SB3's checkers with every warning an error, except KNOWN_CHECKER_WARNINGS."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for message, category, _reason in KNOWN_CHECKER_WARNINGS:
            warnings.filterwarnings("ignore", message=message, category=category)
        gym_check_env(env, skip_render_check=True)
        sb3_check_env(env, warn=True)


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_gymnasium_and_sb3_checkers_pass(env_id):
    env = gym.make(env_id)
    try:
        strict_check(env.unwrapped)
    finally:
        env.close()


def test_the_strict_checkers_fail_on_what_they_only_warn_about():
    """SB3's checker only warns on a float image observation; strict_check turns that into a failure."""

    class FloatImages(gym.Env):
        observation_space = spaces.Box(0, 255, (32, 32, 3), np.float32)
        action_space = spaces.Discrete(2)

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            return np.zeros((32, 32, 3), np.float32), {}

        def step(self, action):
            return np.zeros((32, 32, 3), np.float32), 0.0, False, False, {}

    with pytest.raises(UserWarning, match="image"):
        strict_check(FloatImages())


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_image_size_and_rgb_array_rendering(env_id):
    env = gym.make(env_id, image_size=32, render_mode="rgb_array")
    try:
        assert env.observation_space.shape == (32, 32, 3)
        obs, _ = env.reset(seed=1)
        assert obs.shape == (32, 32, 3)
        frame = env.render()
        assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
        assert frame.std() > 0  # not a blank image
    finally:
        env.close()


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_same_seed_and_actions_give_same_episode(env_id):
    def rollout(seed):
        env = gym.make(env_id)
        env.action_space.seed(123)
        obs, _ = env.reset(seed=seed)
        frames, rewards = [obs], []
        for _ in range(25):
            obs, r, term, trunc, _ = env.step(env.action_space.sample())
            frames.append(obs)
            rewards.append(r)
            if term or trunc:
                obs, _ = env.reset()
                frames.append(obs)
        env.close()
        return np.stack(frames), np.array(rewards)

    frames_a, rewards_a = rollout(7)
    frames_b, rewards_b = rollout(7)
    np.testing.assert_array_equal(frames_a, frames_b)
    np.testing.assert_array_equal(rewards_a, rewards_b)
    assert len({f.tobytes() for f in frames_a}) > 1  # the episode actually moves


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_action_outside_the_space_is_a_value_error_naming_the_space(env_id):
    env = gym.make(env_id)
    env.reset(seed=0)
    space = env.action_space
    bad = space.n + 3 if isinstance(space, spaces.Discrete) else np.full(space.shape, 2.0, np.float32)
    with pytest.raises(ValueError) as excinfo:
        env.step(bad)
    assert str(space) in str(excinfo.value)
    if isinstance(space, spaces.Box):
        with pytest.raises(ValueError, match="shape"):
            env.step(np.zeros(space.shape[0] + 1, np.float32))
    env.close()


@pytest.mark.parametrize("env_id", ONE_PER_BACKEND)
@pytest.mark.parametrize("vec_cls", [DummyVecEnv, SubprocVecEnv])
def test_runs_in_sb3_vec_envs(env_id, vec_cls):
    # "envs:<id>" makes gym import the registering module in the worker process too
    # (what a notebook needs with SubprocVecEnv; a script importing thick_agents does not).
    vec = make_vec_env(f"envs:{env_id}", n_envs=2, seed=0, vec_env_cls=vec_cls)
    try:
        obs = vec.reset()
        assert obs.shape == (2, 64, 64, 3)
        for _ in range(5):
            obs, rewards, dones, infos = vec.step(np.stack([vec.action_space.sample() for _ in range(2)]))
            assert obs.shape == (2, 64, 64, 3) and rewards.shape == (2,)
            assert all("success" in info for info in infos)
    finally:
        vec.close()


@pytest.mark.parametrize("env_id", ONE_PER_BACKEND)
def test_sb3_ppo_cnn_policy_trains_on_the_task(env_id):
    import torch
    from stable_baselines3 import PPO

    model = PPO("CnnPolicy", env_id, n_steps=128, batch_size=64, n_epochs=1, seed=0, device="cpu")
    before = [p.detach().clone() for p in model.policy.parameters()]
    model.learn(total_timesteps=256)
    assert model.num_timesteps >= 256
    changed = [not torch.equal(b, p) for b, p in zip(before, model.policy.parameters())]
    assert any(changed)
    model.get_env().close()


MISSING_DEPENDENCY_SCRIPT = """
import sys
sys.modules["minihack"] = None   # as if not installed: importing it raises ImportError
sys.modules["metaworld"] = None
import gymnasium as gym
import thick_envs
for env_id in ("thick/KeyRoom-Fixed-S5-v0", "thick/Door-v0"):
    try:
        gym.make(env_id)
    except ImportError as exc:
        print(env_id, "->", exc)
gym.make("thick/PinPadThree-v0")  # the pure-numpy task needs neither
print("pinpad ok")
"""


def test_missing_optional_dependency_names_the_extra():
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-c", MISSING_DEPENDENCY_SCRIPT], capture_output=True, text=True,
                         timeout=120, check=True).stdout
    assert "thick/KeyRoom-Fixed-S5-v0 -> " in out and "thick-toolkit[minihack]" in out
    assert "thick/Door-v0 -> " in out and "thick-toolkit[metaworld]" in out
    assert "pinpad ok" in out


GYMNASIUM_SECTIONS = ("## Description", "## Action Space", "## Observation Space", "## Rewards", "## Starting State",
                      "## Episode End", "## Arguments")


@pytest.mark.parametrize("entry_point", sorted({ep for ep, _, _ in {**thick_envs.TASKS, **thick_envs.EXTRA_TASKS}.values()}))
def test_every_env_class_documents_itself_in_gymnasiums_sections(entry_point):
    """``help(gym.make(id).unwrapped)`` shows Gymnasium's sections for every task."""
    import importlib

    module, name = entry_point.split(":")
    cls = getattr(importlib.import_module(module), name)
    doc = cls.__doc__ or ""
    missing = [s for s in GYMNASIUM_SECTIONS if s not in doc]
    assert not missing, (entry_point, missing)
