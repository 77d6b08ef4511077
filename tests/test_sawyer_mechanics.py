"""Mechanics of the Multiworld-style Sawyer tasks (envs/multiworld): scripted controllers
on privileged state solve them, rewards match Eq. 34 by hand, seeding, gripper
binarisation, action repeat, action validation.

Small images (image_size=16 or 32) keep rendering cheap; physics is what is tested.
"""
from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("metaworld")
pytest.importorskip("mujoco")

import gymnasium as gym  # noqa: E402

import thick_envs  # noqa: E402,F401  (registers thick/*)
from thick_envs.multiworld.door import SUCCESS_ANGLE, SawyerDoorEnv  # noqa: E402
from thick_envs.multiworld.pickup import SawyerPickUpEnv  # noqa: E402
from thick_envs.multiworld.pusher import SUCCESS_DISTANCE, SawyerPusherEnv  # noqa: E402

SMALL = 16  # image size for physics-only tests


# --- scripted controllers on privileged state ----------------------------------------------
def push_controller(s: dict) -> np.ndarray:
    """Get behind the puck on the puck->goal line, push along it, stop near the goal."""
    hand, puck, goal = s["hand"][:2], s["object"][:2], s["goal"][:2]
    to_goal = goal - puck
    dist = float(np.linalg.norm(to_goal))
    if dist < 0.015:
        return np.zeros(2)
    u = to_goal / dist
    rel = hand - puck
    along = float(rel @ u)
    lateral = rel - along * u
    if along > -0.025 or np.linalg.norm(lateral) > 0.01:
        target = puck - 0.045 * u
    else:
        target = puck - 0.04 * u + min(dist, 0.04) * u - lateral
    return np.clip(20.0 * (target - hand), -1.0, 1.0)


def door_controller(s: dict) -> np.ndarray:
    """Meta-World's door-open recipe: above the handle, drop beside it, drag it open."""
    hand, handle = s["hand"], s["object"].copy()
    handle[0] -= 0.05
    if np.linalg.norm(hand[:2] - handle[:2]) > 0.12:
        target = handle + np.array([0.06, 0.02, 0.2])
    elif abs(hand[2] - handle[2]) > 0.04:
        target = handle + np.array([0.06, 0.02, 0.0])
    else:
        target = handle
    return np.clip(25.0 * (target - hand), -1.0, 1.0)


class PickController:
    """Open and descend onto the block, close for a few steps, carry it to the goal (y-z)."""

    def __init__(self):
        self.phase, self.closed_steps = "reach", 0

    def __call__(self, s: dict) -> np.ndarray:
        hand, block, goal = s["hand"], s["object"], s["goal"]
        target, grip = block[1:], -1.0
        if self.phase == "reach" and abs(hand[2] - block[2]) < 0.01 and abs(hand[1] - block[1]) < 0.01:
            self.phase = "grasp"
        if self.phase == "grasp":
            grip = 1.0
            self.closed_steps += 1
            if self.closed_steps >= 4:
                self.phase = "carry"
        if self.phase == "carry":
            target, grip = goal[1:], 1.0
        dyz = np.clip(25.0 * (target - hand[1:]), -1.0, 1.0)
        return np.array([dyz[0], dyz[1], grip])


def run_episode(env_id: str, controller, image_size: int = SMALL, **kwargs):
    env = gym.make(env_id, image_size=image_size, **kwargs)
    obs, info = env.reset(seed=0)
    rewards, infos, truncated, terminated, steps = [], [info], False, False, 0
    while not (truncated or terminated):
        action = controller(env.unwrapped.privileged_state())
        obs, r, terminated, truncated, info = env.step(action)
        rewards.append(r)
        infos.append(info)
        steps += 1
    env.close()
    return np.array(rewards), infos, steps, terminated


# --- scripted controllers solve the tasks --------------------------------------------------
def test_scripted_push_reaches_sparse_goal_within_50_steps():
    rewards, infos, steps, terminated = run_episode("thick/Pusher-Sparse-v0", push_controller)
    assert steps == 50 and not terminated  # TimeLimit truncation only
    assert set(np.unique(rewards)) <= {0.0, 1.0}
    assert rewards.max() == 1.0
    assert any(i["success"] for i in infos[1:])
    assert infos[-1]["success"] and infos[-1]["distance"] < SUCCESS_DISTANCE


def test_scripted_door_opens():
    rewards, infos, steps, _ = run_episode("thick/Door-v0", door_controller)
    assert steps == 50
    assert abs(infos[0]["door_angle"]) < 1e-3  # closed at the start
    np.testing.assert_allclose(rewards, [i["door_angle"] for i in infos[1:]])
    assert rewards[-1] > SUCCESS_ANGLE and infos[-1]["success"]
    # rises clearly over the episode: the last 10 steps are well above the first 10
    assert rewards[-10:].mean() > rewards[:10].mean() + 0.8


def test_scripted_pickup_raises_dense_reward_to_goal():
    rewards, infos, _, _ = run_episode("thick/PickUp-v0", PickController())
    assert abs(rewards[0]) < 0.05  # block at rest at the start: 1 - delta_1/delta_1
    assert rewards.max() > 0.9 and rewards[-1] > 0.9
    assert infos[-1]["success"]


def test_random_actions_do_not_solve_door():
    env = gym.make("thick/Door-v0", image_size=SMALL)
    env.reset(seed=1)
    rng = np.random.default_rng(1)
    angles = [env.step(rng.uniform(-1, 1, 3))[1] for _ in range(20)]
    assert max(angles) < SUCCESS_ANGLE
    env.close()


# --- rewards by hand (Eq. 34) ---------------------------------------------------------------
@pytest.mark.parametrize("env_id", ["thick/Pusher-Dense-v0", "thick/PickUp-v0"])
def test_dense_reward_is_one_minus_distance_ratio(env_id):
    env = gym.make(env_id, image_size=SMALL)
    env.reset(seed=3)
    s0 = env.unwrapped.privileged_state()
    dims = slice(0, 2) if "Pusher" in env_id else slice(1, 3)  # x-y for Pusher, y-z for PickUp
    delta_1 = np.linalg.norm(s0["object"][dims] - s0["goal"][dims])
    assert s0["initial_distance"] == pytest.approx(delta_1)
    controller = push_controller if "Pusher" in env_id else PickController()
    rng = np.random.default_rng(0)
    moved = False
    for t in range(30):
        s = env.unwrapped.privileged_state()
        action = controller(s) + rng.normal(0, 0.1, env.action_space.shape)
        _, reward, _, _, info = env.step(np.clip(action, -1, 1))
        s = env.unwrapped.privileged_state()
        delta_t = np.linalg.norm(s["object"][dims] - s["goal"][dims])
        assert info["distance"] == pytest.approx(delta_t, abs=1e-12)
        assert reward == pytest.approx(1.0 - delta_t / delta_1, abs=1e-12)
        moved |= abs(reward) > 0.05
    assert moved  # the check ran on rewards away from 0, not only at rest
    env.close()


def test_sparse_reward_is_indicator_of_distance_below_threshold():
    env = gym.make("thick/Pusher-Sparse-v0", image_size=SMALL)
    env.reset(seed=0)
    seen = set()
    for _ in range(50):
        s = env.unwrapped.privileged_state()
        _, reward, _, truncated, info = env.step(push_controller(s))
        s = env.unwrapped.privileged_state()
        delta = np.linalg.norm(s["object"][:2] - s["goal"][:2])
        assert reward == (1.0 if delta < 0.025 else 0.0)
        assert info["success"] == (delta < 0.025)
        seen.add(reward)
        if truncated:
            break
    assert seen == {0.0, 1.0}
    env.close()


# --- seeding and observation size -----------------------------------------------------------
@pytest.mark.parametrize("env_id", thick_envs.SAWYER_IDS)
def test_same_seed_same_actions_same_episode(env_id):
    env = gym.make(env_id, image_size=32)
    assert env.observation_space.shape == (32, 32, 3)
    actions = np.random.default_rng(7).uniform(-1, 1, (12,) + env.action_space.shape)

    def rollout(seed):
        obs, _ = env.reset(seed=seed)
        observations, rewards = [obs], []
        for a in actions:
            obs, r, _, _, _ = env.step(a)
            observations.append(obs)
            rewards.append(r)
        return np.stack(observations), np.array(rewards)

    obs_a, rew_a = rollout(5)
    obs_b, rew_b = rollout(5)
    assert obs_a.shape == (13, 32, 32, 3) and obs_a.dtype == np.uint8
    np.testing.assert_array_equal(obs_a, obs_b)
    np.testing.assert_array_equal(rew_a, rew_b)
    assert not np.array_equal(obs_a[0], obs_a[-1])  # the actions did change the picture
    # a fresh env (first, full Meta-World reset) gives the same episode as the snapshot reset
    fresh = gym.make(env_id, image_size=32)
    fresh.reset(seed=5)
    obs_c = [fresh.step(a)[0] for a in actions]
    np.testing.assert_array_equal(obs_a[1:], np.stack(obs_c))
    env.close()
    fresh.close()


def test_image_size_and_render():
    env = gym.make("thick/Door-v0", image_size=32, render_mode="rgb_array")
    obs, _ = env.reset(seed=0)
    assert obs.shape == (32, 32, 3) and obs.dtype == np.uint8
    frame = env.render()
    np.testing.assert_array_equal(frame, obs)
    assert obs.std() > 10  # not a blank frame
    env.close()


# --- gripper binarisation and action repeat --------------------------------------------------
def _state_after(env, actions):
    env.reset(seed=0)
    for a in actions:
        env.step(a)
    d = env.unwrapped._mw.data
    return np.concatenate([d.qpos, d.qvel, d.mocap_pos.ravel()])


def test_pickup_gripper_is_binarised():
    env = SawyerPickUpEnv(image_size=SMALL)
    close_03 = _state_after(env, [[0.2, -0.5, 0.3]] * 3)
    close_10 = _state_after(env, [[0.2, -0.5, 1.0]] * 3)
    open_m02 = _state_after(env, [[0.2, -0.5, -0.2]] * 3)
    open_m10 = _state_after(env, [[0.2, -0.5, -1.0]] * 3)
    np.testing.assert_array_equal(close_03, close_10)
    np.testing.assert_array_equal(open_m02, open_m10)
    assert not np.allclose(close_10, open_m10)  # the gripper command does matter
    # x is held fixed: the mocap target keeps the start x
    env.reset(seed=0)
    x0 = env.privileged_state()["mocap"][0]
    for _ in range(5):
        env.step([1.0, 1.0, 1.0])
    assert env.privileged_state()["mocap"][0] == x0
    env.close()


@pytest.mark.parametrize("cls,repeat,mw_action", [
    (SawyerDoorEnv, 2, lambda a: np.array([a[0], a[1], a[2], 1.0])),
    (SawyerPickUpEnv, 2, lambda a: np.array([0.0, a[0], a[1], 1.0 if a[2] > 0 else -1.0])),
    (SawyerPusherEnv, 1, lambda a: np.array([a[0], a[1], 0.0, 1.0])),
])
def test_action_repeat(cls, repeat, mw_action):
    """One agent step == `repeat` raw Meta-World steps of the mapped 4-D action: the
    simulator state matches the raw backend exactly after k*repeat raw steps (and not
    after k raw steps); simulated time and the mocap displacement scale by `repeat`."""
    env = cls(image_size=SMALL)
    raw = cls.raw_backend(image_size=SMALL)
    env.reset(seed=0)
    raw.reset(seed=0)
    mw_raw = raw.unwrapped
    t0 = env.privileged_state()["time"]
    mocap0 = env.privileged_state()["mocap"].copy()
    actions = np.random.default_rng(0).uniform(-1, 1, (4, env.action_space.shape[0]))
    actions[0] = 1.0  # full-scale first action: mocap moves 0.01 m per Meta-World step
    for k, a in enumerate(actions):
        env.step(a)
        if k == 0:
            s = env.privileged_state()
            assert s["sim_steps"] == repeat
            assert s["time"] - t0 == pytest.approx(repeat * 0.0125)
            moved = np.abs(s["mocap"] - mocap0)
            assert moved.max() == pytest.approx(repeat * 0.01)
        for _ in range(repeat):
            raw.step(mw_action(a).astype(np.float32))
        d, r = env.unwrapped._mw.data, mw_raw.data
        np.testing.assert_array_equal(d.qpos, r.qpos)
        np.testing.assert_array_equal(d.qvel, r.qvel)
        np.testing.assert_array_equal(d.mocap_pos, r.mocap_pos)
    # and the raw backend renders a frame per step
    _, _, _, _, info = raw.step(np.zeros(4, np.float32))
    assert info["pixels"].shape == (SMALL, SMALL, 3)
    if repeat > 1:  # k raw steps are not one agent step
        env.reset(seed=0)
        raw.reset(seed=0)
        env.step(actions[1])
        raw.step(mw_action(actions[1]).astype(np.float32))
        assert not np.array_equal(env.unwrapped._mw.data.qpos, mw_raw.data.qpos)
    env.close()
    raw.close()


# --- action validation ---------------------------------------------------------------------
@pytest.mark.parametrize("env_id,bad", [
    ("thick/Pusher-Dense-v0", np.zeros(3)),
    ("thick/Pusher-Dense-v0", np.array([2.0, 0.0])),
    ("thick/Door-v0", np.array([0.0, np.nan, 0.0])),
    ("thick/PickUp-v0", np.zeros(2)),
    ("thick/PickUp-v0", np.array([0.0, -1.5, 0.0])),
])
def test_out_of_space_action_raises(env_id, bad):
    env = gym.make(env_id, image_size=SMALL)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action space"):
        env.unwrapped.step(bad)
    env.close()


def test_task_is_fixed_and_goal_visible():
    env = SawyerPusherEnv(image_size=64)
    env.reset(seed=0)
    a = env.privileged_state()
    env.reset(seed=123)
    b = env.privileged_state()
    for key in ("hand", "object", "goal"):
        np.testing.assert_array_equal(a[key], b[key])
    # puck between hand and goal (along y), and the yellow goal marker is in the picture
    assert a["hand"][1] < a["object"][1] < a["goal"][1]
    obs = env.render() if env.render_mode else env._frame
    yellow = (obs[..., 0] > 180) & (obs[..., 1] > 150) & (obs[..., 2] < 80)
    assert yellow.sum() >= 4
    env.close()
