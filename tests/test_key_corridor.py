"""thick/KeyCorridor-L{N}-v0 (envs/minihack/key_corridor.py): the generated level, the ids and
``length=``, KeyRoom's mechanics and info keys on the corridor, the scripted policy's exact
2N + 4-step solution per length, its noise and detour options, and the contexts benchmark's events."""
import gymnasium as gym
import numpy as np
import pytest

import thick_envs
from thick_agents.benchmarks.contexts_bench import RecordEvents, task_events
from thick_envs.minihack.key_corridor import LENGTHS, corridor_des, shortest_solution
from thick_envs.minihack.scripted import make_scripted_policy

N_, E_, S_, W_, PICKUP, APPLY = range(6)


def _ids():
    return [f"thick/KeyCorridor-L{n}-v0" for n in LENGTHS]


def test_ids_lengths_and_the_generated_map():
    assert thick_envs.KEYCORRIDOR_IDS == tuple(_ids()) and LENGTHS == (2, 4, 6, 8, 10, 12)
    for n, env_id in zip(LENGTHS, _ids()):
        assert gym.spec(env_id).kwargs == {"length": n} and gym.spec(env_id).max_episode_steps == 200
    des = corridor_des(2)
    body = des.split("MAP\n", 1)[1].split("\nENDMAP", 1)[0]
    assert body.splitlines() == ["|.|", "|+--", "|..|", "|..|", "----"]
    assert "OBJECT:('(',\"skeleton key\"),(2,3)" in des and "DOOR:locked,(1,1)" in des and "STAIR:(1,0),down" in des
    assert [shortest_solution(n) for n in LENGTHS] == [8, 12, 16, 20, 24, 28]
    for bad in (1, 13, 2.5, True, "4"):
        with pytest.raises(ValueError, match="from 2 to 12"):
            corridor_des(bad)


@pytest.mark.parametrize("n", [2, 7])
def test_reset_state_is_the_layout_on_any_seed_and_length_overrides(n):
    env = gym.make("thick/KeyCorridor-L4-v0", length=n)        # length= gives any N from 2 to 12
    try:
        for seed in (0, 1):
            obs, info = env.reset(seed=seed)
            assert obs.shape == (64, 64, 3) and obs.dtype == np.uint8
            assert info == {"success": False, "is_success": False, "death": False, "item_picked_up": False,
                            "noop": False}
            ps = env.unwrapped.privileged_state()
            assert ps["agent"] == (1, 2) and ps["closed_doors"] == [(1, 1)] and ps["stairs_down"] == [(1, 0)]
            assert [p for d, p in ps["items"] if "key" in d] == [(n, 3)]
            assert ps["map"] == ["|>|" + " " * (n - 1), "|+" + "-" * n, "|@" + "." * (n - 1) + "|",
                                 "|" + "." * (n - 1) + "(|", "-" * (n + 2)]      # premapped, the key in sight
        assert env.unwrapped.shortest_solution == 2 * n + 4
    finally:
        env.close()


def test_failed_pickup_and_apply_are_penalised_noops_and_the_key_opens_the_door():
    env = gym.make("thick/KeyCorridor-L2-v0")
    try:
        env.reset(seed=0)
        for a in (PICKUP, APPLY, W_):              # nothing here, no key, a wall: the clock stands still
            _, r, term, _, info = env.step(a)
            assert info["noop"] and r == pytest.approx(-0.01) and not term and not info["item_picked_up"]
        _, r, _, _, info = env.step(E_)
        assert not info["noop"] and r == 0.0
        _, _, _, _, info = env.step(S_)            # (2, 3): on the key
        _, r, _, _, info = env.step(PICKUP)
        assert info["item_picked_up"] and not info["noop"] and r == 0.0
        _, r, _, _, info = env.step(PICKUP)        # nothing left to take
        assert info["noop"] and not info["item_picked_up"]
        env.step(N_)                               # (2, 2): the door (1, 1) is a diagonal neighbour
        _, r, _, _, info = env.step(APPLY)
        ps = env.unwrapped.privileged_state()
        assert ps["open_doors"] == [(1, 1)] and not ps["closed_doors"] and not info["noop"]
        for a, done in ((W_, False), (N_, False), (N_, True)):
            _, r, term, trunc, info = env.step(a)
            assert term == done and info["success"] == done and info["is_success"] == done
        assert r == 1.0
    finally:
        env.close()


@pytest.mark.parametrize("n", LENGTHS)
def test_scripted_policy_solves_each_length_in_exactly_2n_plus_4_steps(n):
    env_id = f"thick/KeyCorridor-L{n}-v0"
    env = gym.make(env_id)
    policy = make_scripted_policy(env_id)
    obs, _ = env.reset(seed=3)
    policy.reset()
    actions, rewards, picked = [], [], []
    try:
        while True:
            a = policy(obs, env)
            obs, r, term, trunc, info = env.step(a)
            actions.append(a)
            rewards.append(r)
            picked.append(info["item_picked_up"])
            if term or trunc:
                break
    finally:
        env.close()
    assert len(actions) == 2 * n + 4 and info["success"] and not trunc
    # N moves to the key, PICKUP, N - 1 back to (2, 2), APPLY (diagonally), W, N, N
    assert actions == [E_] * (n - 1) + [S_, PICKUP, N_] + [W_] * (n - 2) + [APPLY, W_, N_, N_]
    assert rewards == [0.0] * (2 * n + 3) + [1.0]          # no step wasted
    assert np.flatnonzero(picked).tolist() == [n]          # the (N+1)-th step takes the key


def test_scripted_noise_and_door_first_detour_like_keyroom():
    env_id = "thick/KeyCorridor-L4-v0"
    always = make_scripted_policy(env_id, noise=1.0, seed=0)
    env = gym.make(env_id)
    obs, _ = env.reset(seed=0)
    draws = [always(obs, env) for _ in range(200)]
    assert always.last_random and set(draws) == set(range(6))       # uniform over all 6 actions
    with pytest.raises(ValueError, match="probability"):
        make_scripted_policy(env_id, noise=1.5)
    env.close()
    # door_first (an option): APPLY twice below the door without the key (2 penalised no-ops), then 2N + 4
    env = RecordEvents(gym.make(env_id, image_size=16), make_scripted_policy(env_id, door_first=True),
                       task_events(env_id), 0.0, 0)
    acts, infos = _play(env)
    assert env.detours == [False] and env.solved == [True]            # the mix's detour is pass_key_first
    assert acts[:2] == [APPLY, APPLY] and infos[0]["noop"] and infos[1]["noop"] and len(acts) == 2 + 12
    # the contexts benchmark's events: the pickup after step 2 + 4 + 1, the door at the APPLY
    assert np.flatnonzero(env.events[0]["pickup"]).tolist() == [7]
    assert np.flatnonzero(env.events[0]["door"]).tolist() == [2 + 4 + 1 + 3 + 1]


def _play(env):
    obs, _ = env.reset(seed=0)
    acts, infos = [], []
    while True:
        acts.append(env.policy(obs, env))
        obs, r, term, trunc, info = env.step(acts[-1])
        infos.append(info)
        if term or trunc:
            break
    env.close()
    return acts, infos


@pytest.mark.parametrize("n", [2, 4, 8])
def test_pass_key_first_detour_leaves_the_key_and_finds_the_door_shut(n):
    """The corridor's detour (the data mix's): onto the key and off it without PICKUP, two APPLYs
    next to the door that leave it shut, then the key and the 2N + 4 - 1 steps from there."""
    env_id = f"thick/KeyCorridor-L{n}-v0"
    env = RecordEvents(gym.make(env_id, image_size=16), make_scripted_policy(env_id), task_events(env_id), 1.0, 0)
    acts, infos = _play(env)
    assert env.detours == [True] and env.solved == [True]
    to_key = [E_] * (n - 1) + [S_]
    back = [N_] + [W_] * (n - 2)                                      # to (2, 2), the door's diagonal neighbour
    assert acts[:n] == to_key and PICKUP not in acts[:n + len(back) + 2]
    assert acts[n:n + len(back) + 2] == back + [APPLY, APPLY]
    assert all(infos[k]["noop"] for k in (2 * n - 1, 2 * n)) and not any(info["item_picked_up"] for info in infos[:2 * n + 1])
    rest = acts[2 * n + 1:]                                          # from (2, 2): to the key, then the solution
    assert rest == [E_] * (n - 2) + [S_, PICKUP, N_] + [W_] * (n - 2) + [APPLY, W_, N_, N_]
    pickup = 3 * n                                                   # index of the PICKUP; the APPLY: + n
    assert acts[pickup] == PICKUP and acts[pickup + n] == APPLY and len(acts) == 4 * n + 4
    assert np.flatnonzero(env.events[0]["pickup"]).tolist() == [pickup + 1]   # events mark the step after
    assert np.flatnonzero(env.events[0]["door"]).tolist() == [pickup + n + 1]


def test_keyroom_takes_the_corridors_pass_key_first_detour_when_asked():
    """KeyRoom's policy has the corridor's detour too (``DETOURS``), switched by ``DetourMix(detour=...)``:
    onto the key and off it without PICKUP, two APPLYs that leave the door shut, then the solution."""
    from thick_envs.minihack.scripted import DetourMix

    env_id = "thick/KeyRoom-Fixed-S5-v0"
    policy = make_scripted_policy(env_id)
    assert policy.DETOUR == "door_first" and set(policy.DETOURS) == {"door_first", "pass_key_first"}
    with pytest.raises(ValueError, match="no detour 'zap_first'.*door_first, pass_key_first"):
        DetourMix(gym.make(env_id, image_size=16), policy, 1.0, 0, detour="zap_first")
    env = DetourMix(gym.make(env_id, image_size=16), policy, 1.0, 0, detour="pass_key_first")
    assert env.detour_name == "pass_key_first" and env.detour_text.startswith("pass_key_first: walk onto the key")
    obs, _ = env.reset(seed=3)
    acts, infos, states = [], [], [env.unwrapped.privileged_state()]
    while True:
        acts.append(policy(obs, env))
        obs, r, term, trunc, info = env.step(acts[-1])
        infos.append(info)
        states.append(env.unwrapped.privileged_state())
        if term or trunc:
            break
    env.close()
    assert env.detours == [True] and infos[-1]["success"] and policy.pass_key_first and not policy.door_first
    on_key = next(t for t, ps in enumerate(states) if "key" in ps["here"])
    pickup = next(t for t, i in enumerate(infos) if i["item_picked_up"])
    applies = [t for t in range(pickup) if acts[t] == APPLY]
    assert len(applies) == 2 and on_key < applies[0] and PICKUP not in acts[:applies[-1]]
    assert all(infos[t]["noop"] and states[t + 1]["closed_doors"] == states[t]["closed_doors"] for t in applies)


def test_labels_wrap_to_the_picture_width():
    """planning.png's rows were 194 px wide and their labels ran off after "took": now every line fits."""
    import cv2

    from thick_agents.evaluate import subgoal_strip
    from thick_agents.viz.images import LABEL_PX, label_lines, label_strip

    text = "t=12: frame | subgoal (A=3), took PICKUP"
    lines = label_lines(194, text)
    assert lines == ["t=12: frame | subgoal (A=3),", "took PICKUP"]          # wrapped at a space
    assert all(cv2.getTextSize(x, cv2.FONT_HERSHEY_SIMPLEX, 0.45, 1)[0][0] <= 194 - 8 for x in lines)
    assert label_strip(194, text).shape == (2 * LABEL_PX, 194, 3) and label_strip(194, "t=0").shape == (LABEL_PX, 194, 3)
    assert "".join(label_lines(30, "abcdefghijkl")) == "abcdefghijkl"        # a word too wide is cut, not lost
    frame = np.zeros((16, 16, 3), np.uint8)
    strip = subgoal_strip([frame], [frame], [12], [3], ["PICKUP"])
    assert strip.shape == (2 * LABEL_PX + 96 + 4, 194, 3)                    # 2 label lines, one 96 px row, gap
