"""VisualPinPad mechanics: order, repeats, reward, tint, respawn, drawing."""
from collections import deque

import gymnasium as gym
import numpy as np
import pytest

import thick_envs  # noqa: F401  (registers thick/*)
from thick_envs.pinpad import CELL_PX, MOVES, PAD_COLOURS, STRIP_PX, TINT_STEPS, PinPadEnv


def path_to(grid, start, goal_cells):
    """Shortest list of actions from start to any goal cell, over floor cells only
    (walls and the other pads are avoided, so no pad is stepped on by accident)."""
    goals = set(goal_cells)
    prev = {tuple(start): None}
    queue = deque([tuple(start)])
    while queue:
        cell = queue.popleft()
        if cell in goals:
            actions = []
            while prev[cell] is not None:
                cell, a = prev[cell]
                actions.append(a)
            return actions[::-1]
        for a in range(1, 5):
            nxt = (cell[0] + MOVES[a][0], cell[1] + MOVES[a][1])
            if (grid[nxt] == 0 or nxt in goals or nxt == tuple(start)) and nxt not in prev:
                prev[nxt] = (cell, a)
                queue.append(nxt)
    raise AssertionError("no path")


def visit(env, pad):
    """Walk onto `pad` by the shortest path; returns rewards and infos of each step."""
    state = env.privileged_state()
    rewards, infos = [], []
    for a in path_to(env.grid, state["agent"], state["pads"][pad]):
        _, r, term, trunc, info = env.step(a)
        assert not term
        rewards.append(r)
        infos.append(info)
    return rewards, infos


@pytest.mark.parametrize("n_pads", [3, 4, 5])
def test_sequence_in_order_gives_reward_tint_then_respawn(n_pads):
    env = PinPadEnv(n_pads=n_pads)
    env.reset(seed=n_pads)
    total = []
    for pad in range(1, n_pads + 1):
        rewards, infos = visit(env, pad)
        total += rewards
    assert total[-1] == 10.0 and infos[-1]["success"]
    assert sum(total) == 10.0  # nothing before the last pad
    # tinted, frozen for TINT_STEPS steps, then respawned with a clear sequence
    frozen_at = env.privileged_state()["agent"]
    tinted_obs, r, *_ = env.step(1)
    assert r == 0.0 and env.privileged_state()["agent"] == frozen_at
    assert tinted_obs.min() >= 127  # blended halfway to white: even black becomes grey
    for _ in range(TINT_STEPS - 1):
        _, r, _, _, info = env.step(1)
        assert r == 0.0
    assert info["sequence"] == () and info["tint_steps_left"] == 0
    y, x = env.privileged_state()["agent"]
    assert env.grid[y, x] == 0  # a free, non-pad cell


def test_wrong_order_gives_nothing_and_suffix_counts():
    env = PinPadEnv(n_pads=3)
    env.reset(seed=0)
    rewards = []
    for pad in (1, 3, 2):
        rewards += visit(env, pad)[0]
    assert sum(rewards) == 0.0
    # ... the sequence is now 1,3,2: continuing with 1,2,3 ends with the target
    for pad in (1, 2):
        rewards += visit(env, pad)[0]
    assert sum(rewards) == 0.0
    r, infos = visit(env, 3)
    assert r[-1] == 10.0 and infos[-1]["sequence"][-3:] == (1, 2, 3)


def test_repeats_of_the_same_pad_count_once():
    env = PinPadEnv(n_pads=3)
    env.reset(seed=1)
    visit(env, 1)
    # walk around inside pad 1 (its cells are all pad 1) and stay put
    y, x = env.privileged_state()["agent"]
    for a in (0, 0, 2, 1):
        env.step(a)
    assert env.privileged_state()["sequence"] == (1,)
    visit(env, 2)
    r, _ = visit(env, 3)
    assert r[-1] == 10.0


def test_frame_drawing_agent_active_pad_and_strip():
    env = PinPadEnv(n_pads=3)
    env.reset(seed=2)
    visit(env, 1)
    frame = env.render() if env.render_mode else env._frame()
    y, x = env.privileged_state()["agent"]
    agent_px = frame[y * CELL_PX : (y + 1) * CELL_PX, x * CELL_PX : (x + 1) * CELL_PX]
    assert (agent_px == 0).all()
    # pad 1 is lit (brighter than its base colour), pad 2 is not
    pad1 = env.privileged_state()["pads"][1]
    other = [c for c in pad1 if c != (y, x)][0]
    lit = frame[other[0] * CELL_PX, other[1] * CELL_PX].astype(int)
    assert (lit > PAD_COLOURS[0].astype(int)).all()
    c2 = env.privileged_state()["pads"][2][0]
    np.testing.assert_array_equal(frame[c2[0] * CELL_PX, c2[1] * CELL_PX], PAD_COLOURS[1])
    # the strip under the scene shows pad 1 in its first slot and nothing in the others
    strip = frame[-STRIP_PX:]
    np.testing.assert_array_equal(strip[STRIP_PX // 2, 4], PAD_COLOURS[0])
    assert (strip[STRIP_PX // 2, -4] == 255).all()
    assert frame.shape == (14 * CELL_PX + STRIP_PX, 16 * CELL_PX, 3)


def test_truncation_length_is_configurable():
    env = gym.make("thick/PinPadThree-v0", max_episode_steps=7)
    env.reset(seed=0)
    flags = [env.step(0)[3] for _ in range(7)]
    assert flags == [False] * 6 + [True]
    assert gym.make("thick/PinPadFive-v0").spec.max_episode_steps == 2000


def test_bad_n_pads_is_a_clear_error():
    with pytest.raises(ValueError, match="n_pads"):
        PinPadEnv(n_pads=7)


def test_action_repeat_is_r_single_moves_and_stops_at_a_success():
    """``action_repeat=R``: one step = R moves of the same action (same cell, sequence and frame as
    R single steps), rewards summed; a success ends the repeat (the tint would ignore the rest)."""
    rng = np.random.default_rng(0)
    single, repeated = PinPadEnv(3, image_size=32), PinPadEnv(3, image_size=32, action_repeat=3)
    single.reset(seed=4)
    repeated.reset(seed=4)
    for a in rng.integers(0, 5, 60):
        for _ in range(3):
            obs1, r1, *_ = single.step(int(a))
        obs3, r3, _, _, info3 = repeated.step(int(a))
        assert np.array_equal(obs1, obs3) and info3["sequence"] == single.privileged_state()["sequence"]
        assert r1 == r3 == 0.0
    # a success on the first of 4 moves: the other 3 are not taken (they would count down the tint)
    env = PinPadEnv(3, image_size=32, action_repeat=4)
    env.reset(seed=0)
    pad3 = {tuple(c) for c in np.argwhere(env.grid == 3)}
    cell, a = next((np.array(c) - MOVES[a], a) for c in sorted(pad3) for a in range(1, 5)
                   if env.grid[tuple(np.array(c) - MOVES[a])] == 0)
    env.agent, env.sequence = cell, [1, 2]
    _, reward, _, _, info = env.step(a)
    assert reward == 10.0 and info["success"] and info["tint_steps_left"] == TINT_STEPS
    with pytest.raises(ValueError, match="action_repeat"):
        PinPadEnv(3, action_repeat=0)
    assert gym.make("thick/PinPadThree-v0", action_repeat=2).unwrapped.action_repeat == 2
