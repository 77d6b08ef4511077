"""Mechanics of the thick/ MiniHack tasks: exits reachable, item logic, prompts,
``info["item_picked_up"]``, seeding, spaces; and the scripted policies of
``thick_envs.minihack.scripted`` (they read ``env.unwrapped.privileged_state()``): solved
without noise, mostly solved with noise."""
from __future__ import annotations

import warnings

import numpy as np
import pytest

pytest.importorskip("minihack")
warnings.filterwarnings("ignore", message=".*pkg_resources.*")

import gymnasium as gym  # noqa: E402

import thick_envs  # noqa: E402,F401  (registers thick/*)

from thick_envs.minihack.scripted import (  # noqa: E402
    ESCAPE_ROOM_SOLUTION,
    SUPPORTED_IDS,
    make_scripted_policy,
    step_towards,
)

N, E, S, W, PICKUP, APPLY = range(6)
ZAP = 5
ESCAPE_SOLUTION = list(ESCAPE_ROOM_SOLUTION)
# id -> steps the noise-free scripted policy needs at most (the registered limit is
# what the noisy runs get).
SOLVE_STEPS = {
    "thick/EscapeRoom-v0": 60,
    "thick/WaterCrossing-Ring-v0": 60,
    "thick/KeyRoom-Fixed-S5-v0": 80,
    "thick/WandOfDeath-Advanced-v0": 60,
    # the key corridors: the shortest solution, 2N + 4 steps (tests/test_key_corridor.py asserts it exactly)
    **{f"thick/KeyCorridor-L{n}-v0": 2 * n + 4 for n in range(2, 13, 2)},
}


def make(env_id, **kw):
    return gym.make(env_id, **kw)


@pytest.fixture(scope="module")
def escape():
    env = make("thick/EscapeRoom-v0")
    yield env
    env.close()


def run(env, actions):
    out = []
    for a in actions:
        out.append(env.step(a))
        if out[-1][2] or out[-1][3]:
            break
    return out


def finish(env, policy, max_steps, obs=None):
    """Run ``policy(obs, env)`` for at most ``max_steps`` steps (or to the end)."""
    total, r, info, terminated = 0.0, 0.0, {}, False
    for _ in range(max_steps):
        obs, r, terminated, truncated, info = env.step(policy(obs, env))
        total += r
        if terminated or truncated:
            break
    return total, r, terminated, info


def episode(env, policy, seed):
    """A whole episode (to termination or the TimeLimit) from ``reset(seed=seed)``:
    list of (action, info, inventory before, inventory after, action was random)."""
    u = env.unwrapped
    obs, info = env.reset(seed=seed)
    assert info["item_picked_up"] is False
    policy.reset()
    out, inv = [], u.privileged_state()["inventory"]
    while True:
        a = policy(obs, env)
        obs, r, terminated, truncated, info = env.step(a)
        new_inv = [] if info["death"] else u.privileged_state()["inventory"]
        out.append((a, info, inv, new_inv, policy.last_random))
        inv = new_inv
        if terminated or truncated:
            return out


# ------------------------------------------------------------------ EscapeRoom
def test_escape_room_solution_reaches_exit(escape):
    _, info = escape.reset(seed=0)
    assert info == {"success": False, "is_success": False, "death": False, "item_picked_up": False, "noop": False}
    out = run(escape, ESCAPE_SOLUTION)
    assert len(out) == len(ESCAPE_SOLUTION)
    obs, r, terminated, truncated, info = out[-1]
    assert terminated and not truncated and info["success"]
    assert r == pytest.approx(1.0)
    assert sum(o[1] for o in out) == pytest.approx(1.0)  # every step had an effect
    assert not any(o[4]["success"] for o in out[:-1])
    # item_picked_up exactly on the two pickups: ring, then (exchange) key
    picked = [i for i, o in enumerate(out) if o[4]["item_picked_up"]]
    assert picked == [i for i, a in enumerate(ESCAPE_SOLUTION) if a == PICKUP] == [4, 17]


def test_escape_room_exchange_and_auto_wear(escape):
    escape.reset(seed=0)
    u = escape.unwrapped
    out = run(escape, [W] * 4 + [PICKUP])
    assert [o[4]["item_picked_up"] for o in out] == [False] * 4 + [True]
    ps = u.privileged_state()
    assert ps["levitating"] and len(ps["inventory"]) == 1 and "(on right hand)" in ps["inventory"][0]
    out = run(escape, [PICKUP] + [E] * 4 + [N] * 6 + [W, W])  # PICKUP: nothing here now
    assert not any(o[4]["item_picked_up"] for o in out)
    assert u.privileged_state()["agent"] == (5, 1)  # floated over the water at x = 7
    _, r, _, _, info = escape.step(PICKUP)  # ring -> key: the exchange is a pickup
    assert info["item_picked_up"]
    ps = u.privileged_state()
    assert ps["inventory"] == ["a key"] and not ps["levitating"]
    assert "ring" in ps["here"]
    _, _, _, _, info = escape.step(PICKUP)  # key -> ring again
    assert info["item_picked_up"]
    ps = u.privileged_state()
    assert len(ps["inventory"]) == 1 and "ring" in ps["inventory"][0] and ps["levitating"]
    assert "key" in ps["here"]


def test_escape_room_levitating_agent_cannot_push_boulder(escape):
    escape.reset(seed=0)
    u = escape.unwrapped
    run(escape, [W] * 4 + [PICKUP] + [E] * 4 + [N] * 6 + [W] * 4)  # to (3,1), ring on
    ps = u.privileged_state()
    assert ps["agent"] == (3, 1) and ps["levitating"]
    _, r, terminated, _, _ = escape.step(S)
    ps = u.privileged_state()
    assert ps["agent"] == (3, 1)  # did not advance
    assert ("a boulder", (3, 2)) in ps["items"]  # boulder did not move
    assert r == pytest.approx(-0.01) and not terminated


def test_escape_room_door_stays_locked_without_key(escape):
    escape.reset(seed=0)
    u = escape.unwrapped
    run(escape, [W] * 4 + [N])  # (3,6), next to the door
    assert u.privileged_state()["agent"] == (3, 6)
    _, r, *_ = escape.step(APPLY)
    assert r == pytest.approx(-0.01)
    assert (2, 6) in u.privileged_state()["closed_doors"]
    _, r, *_ = escape.step(W)  # the locked door blocks
    ps = u.privileged_state()
    assert ps["agent"] == (3, 6) and (2, 6) in ps["closed_doors"]
    # with the ring (not the key) APPLY still does nothing
    run(escape, [S, PICKUP, N])
    _, r, *_ = escape.step(APPLY)
    assert r == pytest.approx(-0.01) and (2, 6) in u.privileged_state()["closed_doors"]


def test_escape_room_apply_diagonal(escape):
    escape.reset(seed=0)
    u = escape.unwrapped
    run(escape, ESCAPE_SOLUTION[: ESCAPE_SOLUTION.index(APPLY) - 1])  # stop at (3,5)
    assert u.privileged_state()["agent"] == (3, 5)
    _, r, *_ = escape.step(APPLY)  # door at (2,6) is diagonal
    ps = u.privileged_state()
    assert (2, 6) in ps["open_doors"] and not ps["closed_doors"]
    assert r == pytest.approx(0.0)


# ------------------------------------------------------------------ WaterCrossing
def test_water_crossing_ring_worn_lets_agent_cross():
    env = make("thick/WaterCrossing-Ring-v0")
    u = env.unwrapped
    env.reset(seed=3)
    # without the ring the river cannot be crossed: the agent falls in and crawls back
    for _ in range(8):
        env.step(E)
    assert u.privileged_state()["agent"][0] <= 5
    policy = make_scripted_policy("thick/WaterCrossing-Ring-v0")
    for _ in range(30):
        if u.privileged_state()["inventory"]:
            break
        env.step(policy(None, env))
    ps = u.privileged_state()
    assert ps["levitating"] and "(on right hand)" in ps["inventory"][0]
    seen_water = False
    for _ in range(12):
        env.step(step_towards(u.privileged_state(), [(9, u.privileged_state()["agent"][1])]) or E)
        seen_water |= u.privileged_state()["agent"][0] in (6, 7)
        if u.privileged_state()["agent"][0] >= 8:
            break
    assert seen_water and u.privileged_state()["agent"][0] >= 8
    env.close()


# ------------------------------------------------------------------ KeyRoom
def test_keyroom_apply_opens_door_diagonally():
    env = make("thick/KeyRoom-Fixed-S5-v0")
    u = env.unwrapped
    env.reset(seed=1)
    policy = make_scripted_policy("thick/KeyRoom-Fixed-S5-v0", prefer_diagonal=True)
    for _ in range(60):
        ps = u.privileged_state()
        a = policy.act(ps)
        if a == APPLY:
            (dx, dy), (ax, ay) = ps["closed_doors"][0], ps["agent"]
            assert abs(ax - dx) == 1 and abs(ay - dy) == 1  # diagonal neighbour
            env.step(APPLY)
            ps = u.privileged_state()
            assert (dx, dy) in ps["open_doors"] and not ps["closed_doors"]
            break
        env.step(a)
    else:
        pytest.fail("never applied the key")
    env.close()


# ------------------------------------------------------------------ WandOfDeath
def _get_wand(env):
    u = env.unwrapped
    policy = make_scripted_policy("thick/WandOfDeath-Advanced-v0")
    for _ in range(20):
        if u.privileged_state()["inventory"]:
            return
        env.step(policy(None, env))
    pytest.fail("no wand")


def test_wand_of_death_zap_at_wall_kills_agent():
    env = make("thick/WandOfDeath-Advanced-v0")
    u = env.unwrapped
    env.reset(seed=0)
    _, r, *_ = env.step(ZAP)  # no wand yet: no effect, no prompt left open
    assert r == pytest.approx(-0.01) and not u.privileged_state()["zap_pending"]
    _get_wand(env)
    while u.privileged_state()["agent"][0] > 1:  # to the west wall
        env.step(W)
    _, r, terminated, _, info = env.step(ZAP)
    assert not terminated and u.privileged_state()["zap_pending"] and r == pytest.approx(-0.01)
    _, r, terminated, _, info = env.step(W)  # the ray bounces off the wall into the agent
    assert terminated and info["death"] and not info["success"] and r == 0.0
    env.close()


def test_wand_of_death_zap_east_kills_minotaur():
    env = make("thick/WandOfDeath-Advanced-v0")
    u = env.unwrapped
    env.reset(seed=1)
    _get_wand(env)
    while u.privileged_state()["agent"] != (5, 1):
        env.step(step_towards(u.privileged_state(), [(5, 1)]))
    assert any("minotaur" in m for m, _ in u.privileged_state()["monsters"])
    env.step(ZAP)
    _, r, terminated, _, info = env.step(E)
    assert not terminated
    assert not any("minotaur" in m for m, _ in u.privileged_state()["monsters"])
    total, r, terminated, info = finish(env, make_scripted_policy("thick/WandOfDeath-Advanced-v0"), 20)
    assert terminated and info["success"] and r == pytest.approx(1.0)
    env.close()


def test_wand_of_death_policy_answers_a_random_zap_only_when_asked():
    """A prompt the script did not open (minotaur out of line): cancelled with PICKUP by
    default; with answer_random_zaps a random action, so the ray flies (and bounces)."""
    env = make("thick/WandOfDeath-Advanced-v0")
    u = env.unwrapped
    env.reset(seed=0)
    _get_wand(env)
    env.step(ZAP)
    ps = u.privileged_state()
    assert ps["zap_pending"] and ps["agent"][1] != 1                 # in the room, out of line
    names = ("N", "E", "S", "W", "PICKUP", "ZAP")
    cancel = make_scripted_policy("thick/WandOfDeath-Advanced-v0", seed=0)
    assert {cancel.act(ps) for _ in range(20)} == {names.index("PICKUP")}
    answer = make_scripted_policy("thick/WandOfDeath-Advanced-v0", seed=0, answer_random_zaps=True)
    drawn = [answer.act(ps) for _ in range(60)]
    assert set(drawn) == set(range(len(names)))                       # uniform over all six
    env.close()


def test_wand_of_death_non_move_cancels_zap():
    env = make("thick/WandOfDeath-Advanced-v0")
    u = env.unwrapped
    env.reset(seed=0)
    _get_wand(env)
    env.step(ZAP)
    assert u.privileged_state()["zap_pending"]
    t0 = u._time()
    _, r, terminated, _, _ = env.step(PICKUP)  # not a direction: NetHack cancels the zap
    assert any("glows and fades" in m for m in u._messages)
    assert u._time() > t0 and r == pytest.approx(0.0)  # ... and charges a turn
    ps = u.privileged_state()
    assert not ps["zap_pending"] and not terminated and len(ps["inventory"]) == 1
    env.close()


def test_walking_into_minotaur_is_deadly():
    env = make("thick/WandOfDeath-Advanced-v0")
    env.reset(seed=0)
    info = {}
    for _ in range(30):
        _, r, terminated, _, info = env.step(E)
        if terminated:
            break
    assert terminated and info["death"] and not info["success"]
    env.close()


# ------------------------------------------------------------------ scripted policies
@pytest.mark.parametrize("env_id", SUPPORTED_IDS)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_scripted_policy_solves_task(env_id, seed):
    env = make(env_id)
    env.reset(seed=seed)
    policy = make_scripted_policy(env_id)
    total, r, terminated, info = finish(env, policy, SOLVE_STEPS[env_id])
    env.close()
    assert terminated and info["success"] and r == pytest.approx(1.0)
    assert not policy.last_random


@pytest.mark.parametrize("env_id", SUPPORTED_IDS)
def test_scripted_policy_recovers_from_noise(env_id):
    """noise=0.2: random actions the policy must recover from (re-planning); most
    episodes are still solved within the registered time limit."""
    env = make(env_id)
    solved, n_random = 0, 0
    for seed in range(5):
        policy = make_scripted_policy(env_id, noise=0.2, seed=seed)
        steps = episode(env, policy, seed)
        solved += steps[-1][1]["success"]
        n_random += sum(step[4] for step in steps)
    env.close()
    assert n_random > 0
    assert solved >= 3, f"{env_id}: solved {solved}/5 with noise 0.2"


def test_scripted_noise_injects_random_actions():
    env = make("thick/KeyRoom-Fixed-S5-v0")
    env.reset(seed=0)
    policy = make_scripted_policy("thick/KeyRoom-Fixed-S5-v0", noise=0.5, seed=0)
    flags = []
    for _ in range(40):
        _, _, terminated, truncated, _ = env.step(policy(None, env))
        flags.append(policy.last_random)
        if terminated or truncated:
            break
    assert 0 < sum(flags) < len(flags)
    never = make_scripted_policy("thick/KeyRoom-Fixed-S5-v0", noise=0.0)
    env.reset(seed=0)
    env.step(never(None, env))
    assert not never.last_random
    env.close()


def _kinds(inventory):
    return {k for k in ("ring", "wand", "key") for d in inventory if k in d}


@pytest.mark.parametrize("env_id,noise", [(i, n) for i in SUPPORTED_IDS for n in (0.0, 0.2)])
def test_item_picked_up_exactly_on_pickup_steps(env_id, noise):
    """The flag is True exactly when a task item entered the inventory (an exchange
    included) — only ever on a PICKUP step; noise-free: ring then key in EscapeRoom
    (2 events), one item in the other tasks."""
    env = make(env_id)
    pickup = env.unwrapped.ACTIONS.index("PICKUP")
    for seed in range(2):
        policy = make_scripted_policy(env_id, noise=noise, seed=seed)
        steps = episode(env, policy, seed)
        for a, info, inv0, inv1, _ in steps:
            # descriptions change (a zapped wand gets identified): compare item kinds
            gained = bool(_kinds(inv1) - _kinds(inv0)) and not info["death"]
            assert info["item_picked_up"] is gained  # also type bool
            assert not info["item_picked_up"] or a == pickup
        if noise == 0.0:
            events = [step[3] for step in steps if step[1]["item_picked_up"]]
            assert steps[-1][1]["success"]
            if env_id == "thick/EscapeRoom-v0":
                assert len(events) == 2 and "ring" in events[0][0] and "key" in events[1][0]
            else:
                assert len(events) == 1 and len(events[0]) == 1
    env.close()


def test_unknown_id_raises_listing_supported():
    for bad in ("thick/River-v0", "thick/PinPadThree-v0", "nope"):
        with pytest.raises(ValueError, match="supported") as exc:
            make_scripted_policy(bad)
        assert all(i in str(exc.value) for i in SUPPORTED_IDS)
    with pytest.raises(ValueError, match="noise"):
        make_scripted_policy("thick/EscapeRoom-v0", noise=1.5)


def test_policy_for_other_task_refuses_env():
    env = make("thick/WaterCrossing-Ring-v0")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="expects actions"):
        make_scripted_policy("thick/EscapeRoom-v0")(None, env)
    env.close()


def test_step_towards_helper(escape):
    escape.reset(seed=0)
    ps = escape.unwrapped.privileged_state()
    assert step_towards(ps, [(3, 7)]) == W and step_towards(ps, [(7, 7)]) is None
    assert step_towards(ps, [(5, 1)]) is None  # over the water: only when levitating
    assert step_towards(ps, [(5, 1)], levitating=True) == N


# ------------------------------------------------------------------ River
def test_river_walls_give_penalty_and_moves_do_not():
    env = make("thick/River-v0")
    u = env.unwrapped
    env.reset(seed=0)
    ys, rewards, noops = [], [], []
    for _ in range(9):  # ends against the top edge of the map (7 rows)
        _, r, _, _, info = env.step(N)
        rewards.append(r)
        noops.append(info["noop"])
        ys.append(u.privileged_state()["agent"][1])
    for i in range(1, 9):
        moved = ys[i] != ys[i - 1]
        assert rewards[i] == pytest.approx(0.0 if moved else -0.01)
        assert noops[i] == (not moved)                        # info["noop"] marks the penalised steps
    assert ys[-1] == ys[-2]
    env.close()


# ------------------------------------------------------------------ generic
@pytest.mark.parametrize("env_id", thick_envs.MINIHACK_IDS)
def test_seeding_reproducible(env_id):
    env1, env2 = make(env_id, image_size=32), make(env_id, image_size=32)
    rng = np.random.default_rng(0)
    acts = rng.integers(0, env1.action_space.n, size=40)
    o1, _ = env1.reset(seed=123)
    o2, _ = env2.reset(seed=123)
    assert o1.shape == (32, 32, 3) and o1.dtype == np.uint8
    np.testing.assert_array_equal(o1, o2)
    for a in acts:
        s1, s2 = env1.step(a), env2.step(a)
        np.testing.assert_array_equal(s1[0], s2[0])
        assert s1[1] == s2[1] and s1[2] == s2[2]
        if s1[2] or s1[3]:
            np.testing.assert_array_equal(env1.reset()[0], env2.reset()[0])
    # reset() without a seed after a seeded one continues deterministically
    for _ in range(2):
        np.testing.assert_array_equal(env1.reset()[0], env2.reset()[0])
        for a in acts[:15]:
            s1, s2 = env1.step(a), env2.step(a)
            np.testing.assert_array_equal(s1[0], s2[0])
            assert s1[1] == s2[1]
            if s1[2] or s1[3]:
                break
    env1.close()
    env2.close()


def test_different_seeds_give_different_levels():
    env = make("thick/WaterCrossing-Ring-v0")
    u = env.unwrapped
    layouts = set()
    for s in range(6):
        env.reset(seed=s)
        ps = u.privileged_state()
        layouts.add((ps["agent"], tuple(ps["stairs_down"]), tuple(p for _, p in ps["items"])))
    assert len(layouts) > 1
    env.close()


def test_observation_matches_minihack_pixel_crop_and_image_size():
    from minihack.tiles.glyph_mapper import GlyphMapper

    env = make("thick/EscapeRoom-v0", image_size=80, render_mode="rgb_array")
    u = env.unwrapped
    obs, _ = env.reset(seed=0)
    assert obs.shape == (80, 80, 3) and env.observation_space.shape == (80, 80, 3)
    mh = u._mh
    glyphs = mh.last_observation[mh._observation_keys.index("glyphs")]
    crop = mh._crop_observation(glyphs, u._pos())
    np.testing.assert_array_equal(obs, GlyphMapper().to_rgb(crop))
    np.testing.assert_array_equal(env.render(), obs)
    env.close()
    env = make("thick/EscapeRoom-v0", image_size=64)
    assert env.reset(seed=0)[0].shape == (64, 64, 3)
    assert env.observation_space.shape == (64, 64, 3)
    env.close()


@pytest.mark.parametrize("env_id,n", [
    ("thick/EscapeRoom-v0", 6), ("thick/WandOfDeath-Advanced-v0", 6),
    ("thick/WaterCrossing-Ring-v0", 5), ("thick/KeyRoom-Fixed-S5-v0", 6), ("thick/River-v0", 4),
])
def test_action_space_and_invalid_action(env_id, n):
    env = make(env_id)
    assert env.action_space.n == n
    env.reset(seed=0)
    for bad in (n, -1, 2.5):
        with pytest.raises(ValueError, match="Discrete"):
            env.unwrapped.step(bad)
    env.step(np.int64(0))  # numpy ints are fine
    env.close()


def test_truncation_by_time_limit():
    env = make("thick/WaterCrossing-Ring-v0")
    env.reset(seed=0)
    steps, truncated, terminated = 0, False, False
    while not (truncated or terminated):
        _, _, terminated, truncated, info = env.step(N)  # into the wall, forever
        steps += 1
    assert truncated and not terminated and steps == 200 and not info["success"]
    env.close()


def test_raw_backend_is_minihack():
    from minihack import MiniHack

    raw = thick_envs.make_raw_backend("thick/EscapeRoom-v0")
    assert isinstance(raw, MiniHack)
    obs, _ = raw.reset()
    assert obs["pixel_crop"].shape == (80, 80, 3)
    raw.step(0)
    raw.close()
