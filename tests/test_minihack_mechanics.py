"""Mechanics of the thick/ MiniHack tasks: exits reachable, item logic, prompts,
seeding, spaces. Scripted policies read ``env.unwrapped.privileged_state()``."""
from __future__ import annotations

import warnings
from collections import deque

import numpy as np
import pytest

pytest.importorskip("minihack")
warnings.filterwarnings("ignore", message=".*pkg_resources.*")

import gymnasium as gym  # noqa: E402

import envs  # noqa: E402,F401  (registers thick/*)

N, E, S, W, PICKUP, APPLY = range(6)
ZAP = 5
MOVES = {N: (0, -1), E: (1, 0), S: (0, 1), W: (-1, 0)}

ESCAPE_SOLUTION = (
    [W] * 4 + [PICKUP]  # ring at (3,7), worn at once
    + [E] * 4 + [N] * 6  # float north over the water at x = 7
    + [W, W, PICKUP]  # (5,1): ring -> key
    + [W, W, S]  # push the boulder (3,2) into the pool (3,3)
    + [S] * 4  # down to (3,6), next to the door (2,6)
    + [APPLY, W, W]  # unlock + open, walk out onto the stairs (1,6)
)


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


# ------------------------------------------------------------------ planning helper
def _walkable(ps, levitating):
    grid = ps["map"]
    open_doors = set(ps["open_doors"])
    mons = {p for _, p in ps["monsters"]}
    items = {p for d, p in ps["items"] if "boulder" in d}

    def ok(p):
        x, y = p
        if y < 0 or y >= len(grid) or x < 0 or x >= len(grid[y]):
            return False
        if p in mons or p in items:
            return False
        c = grid[y][x]
        if p in open_doors:
            return True
        if c == "}":
            return levitating
        return c in ".<>{#@=(/%`" and c != "`"

    return ok


def step_towards(ps, targets):
    """First action of a shortest 4-connected path to any target, None if unreachable."""
    targets = set(targets)
    ok = _walkable(ps, ps["levitating"])
    start = ps["agent"]
    if start in targets:
        return None
    prev = {start: None}
    q = deque([start])
    while q:
        p = q.popleft()
        for a, (dx, dy) in MOVES.items():
            n = (p[0] + dx, p[1] + dy)
            if n in prev or not ok(n):
                continue
            prev[n] = (p, a)
            if n in targets:
                while prev[n][0] != start:
                    n = prev[n][0]
                return prev[n][1]
            q.append(n)
    return None


def explore(ps):
    """Step towards the nearest known walkable cell next to a cell not yet seen."""
    ok, grid = _walkable(ps, ps["levitating"]), ps["map"]

    def unseen(x, y):
        return 0 <= y < len(grid) and 0 <= x < len(grid[y]) and grid[y][x] == " "

    frontier = [
        (x, y) for y, row in enumerate(grid) for x in range(len(row))
        if ok((x, y)) and (x, y) != ps["agent"]
        and any(unseen(x + i, y + j) for i in (-1, 0, 1) for j in (-1, 0, 1))
    ]
    return step_towards(ps, frontier) if frontier else N


def finish(env, policy, max_steps):
    total, info, terminated = 0.0, {}, False
    for _ in range(max_steps):
        a = policy(env.unwrapped.privileged_state())
        _, r, terminated, truncated, info = env.step(a)
        total += r
        if terminated or truncated:
            break
    return total, r, terminated, info


# ------------------------------------------------------------------ EscapeRoom
def test_escape_room_solution_reaches_exit(escape):
    escape.reset(seed=0)
    out = run(escape, ESCAPE_SOLUTION)
    assert len(out) == len(ESCAPE_SOLUTION)
    obs, r, terminated, truncated, info = out[-1]
    assert terminated and not truncated and info["success"]
    assert r == pytest.approx(1.0)
    assert sum(o[1] for o in out) == pytest.approx(1.0)  # every step had an effect
    assert not any(o[4]["success"] for o in out[:-1])


def test_escape_room_exchange_and_auto_wear(escape):
    escape.reset(seed=0)
    u = escape.unwrapped
    run(escape, [W] * 4 + [PICKUP])
    ps = u.privileged_state()
    assert ps["levitating"] and len(ps["inventory"]) == 1 and "(on right hand)" in ps["inventory"][0]
    run(escape, [E] * 4 + [N] * 6 + [W, W])
    assert u.privileged_state()["agent"] == (5, 1)  # floated over the water at x = 7
    _, r, *_ = escape.step(PICKUP)  # ring -> key
    ps = u.privileged_state()
    assert ps["inventory"] == ["a key"] and not ps["levitating"]
    assert "ring" in ps["here"]
    escape.step(PICKUP)  # key -> ring again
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
def water_policy(ps):
    if not ps["inventory"]:
        if "ring" in ps["here"]:
            return PICKUP
        return step_towards(ps, [p for d, p in ps["items"] if "ring" in d])
    return step_towards(ps, ps["stairs_down"])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_water_crossing_scripted_policy(seed):
    env = make("thick/WaterCrossing-Ring-v0")
    env.reset(seed=seed)
    total, r, terminated, info = finish(env, water_policy, 60)
    env.close()
    assert terminated and info["success"] and r == pytest.approx(1.0)


def test_water_crossing_ring_worn_lets_agent_cross():
    env = make("thick/WaterCrossing-Ring-v0")
    u = env.unwrapped
    env.reset(seed=3)
    # without the ring the river cannot be crossed: the agent falls in and crawls back
    for _ in range(8):
        env.step(E)
    assert u.privileged_state()["agent"][0] <= 5
    while not u.privileged_state()["inventory"]:
        env.step(water_policy(u.privileged_state()))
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
def keyroom_policy(prefer_diagonal=False):
    def policy(ps):
        if not ps["inventory"]:
            if "key" in ps["here"]:
                return PICKUP
            keys = [p for d, p in ps["items"] if "key" in d]
            return step_towards(ps, keys) if keys else explore(ps)
        if ps["closed_doors"]:
            dx, dy = ps["closed_doors"][0]
            ax, ay = ps["agent"]
            diag = max(abs(ax - dx), abs(ay - dy)) == 1 and ax != dx and ay != dy
            if max(abs(ax - dx), abs(ay - dy)) == 1 and (diag or not prefer_diagonal):
                return APPLY
            cells = [(dx + i, dy + j) for i in (-1, 0, 1) for j in (-1, 0, 1) if (i, j) != (0, 0)]
            if prefer_diagonal:
                cells = [c for c in cells if c[0] != dx and c[1] != dy]
            a = step_towards(ps, cells)
            if a is not None:
                return a
        if ps["stairs_down"]:
            return step_towards(ps, ps["stairs_down"])
        if ps["open_doors"]:
            a = step_towards(ps, ps["open_doors"])
            return N if a is None else a
        return explore(ps)

    return policy


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_keyroom_scripted_policy(seed):
    env = make("thick/KeyRoom-Fixed-S5-v0")
    env.reset(seed=seed)
    total, r, terminated, info = finish(env, keyroom_policy(), 80)
    env.close()
    assert terminated and info["success"] and r == pytest.approx(1.0)


def test_keyroom_apply_opens_door_diagonally():
    env = make("thick/KeyRoom-Fixed-S5-v0")
    u = env.unwrapped
    env.reset(seed=1)
    policy = keyroom_policy(prefer_diagonal=True)
    for _ in range(60):
        ps = u.privileged_state()
        a = policy(ps)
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
def wod_policy(ps):
    if ps["zap_pending"]:
        return E
    if not ps["inventory"]:
        if "wand" in ps["here"]:
            return PICKUP
        return step_towards(ps, [p for d, p in ps["items"] if "wand" in d])
    if any("minotaur" in m for m, _ in ps["monsters"]):
        if ps["agent"][1] == 1 and 2 <= ps["agent"][0] <= 7:
            return ZAP
        return step_towards(ps, [(x, 1) for x in range(2, 8)])
    return step_towards(ps, ps["stairs_down"])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_wand_of_death_scripted_policy(seed):
    env = make("thick/WandOfDeath-Advanced-v0")
    env.reset(seed=seed)
    total, r, terminated, info = finish(env, wod_policy, 60)
    env.close()
    assert terminated and info["success"] and r == pytest.approx(1.0)


def _get_wand(env):
    u = env.unwrapped
    for _ in range(20):
        ps = u.privileged_state()
        if ps["inventory"]:
            return
        env.step(wod_policy(ps))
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
    total, r, terminated, info = finish(env, wod_policy, 20)
    assert terminated and info["success"] and r == pytest.approx(1.0)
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


# ------------------------------------------------------------------ River
def test_river_walls_give_penalty_and_moves_do_not():
    env = make("thick/River-v0")
    u = env.unwrapped
    env.reset(seed=0)
    ys, rewards = [], []
    for _ in range(9):  # ends against the top edge of the map (7 rows)
        rewards.append(env.step(N)[1])
        ys.append(u.privileged_state()["agent"][1])
    for i in range(1, 9):
        moved = ys[i] != ys[i - 1]
        assert rewards[i] == pytest.approx(0.0 if moved else -0.01)
    assert ys[-1] == ys[-2]
    env.close()


# ------------------------------------------------------------------ generic
@pytest.mark.parametrize("env_id", envs.MINIHACK_IDS)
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

    raw = envs.make_raw_backend("thick/EscapeRoom-v0")
    assert isinstance(raw, MiniHack)
    obs, _ = raw.reset()
    assert obs["pixel_crop"].shape == (80, 80, 3)
    raw.step(0)
    raw.close()
