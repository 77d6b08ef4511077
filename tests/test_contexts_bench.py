"""``thick bench contexts`` (thick_agents/benchmarks/contexts_bench.py, paper Table 2): the scoring on
hand-made change masks, the events recorded on real MiniHack episodes, the KeyRoom
door-first detour and the JSON contract of ``run``."""
import gymnasium as gym
import numpy as np
import pytest

import thick_envs  # noqa: F401  (registers the thick/ tasks)
from thick_agents.benchmarks.contexts_bench import RecordEvents, run, score, score_events, task_events
from thick_envs.minihack.scripted import make_scripted_policy

KEYROOM, ESCAPE, WATER = "thick/KeyRoom-Fixed-S5-v0", "thick/EscapeRoom-v0", "thick/WaterCrossing-Ring-v0"
WAND = "thick/WandOfDeath-Advanced-v0"


def _masks(length: int, *steps: int) -> np.ndarray:
    m = np.zeros(length, bool)
    m[list(steps)] = True
    return m


# Episode A: 6 steps, changes at 0 (not scorable), 2 and 5; episode B: 4 steps, a change
# at 0 only. Scorable steps 5 + 3 = 8 with 2 changes: p = 0.25.
CHANGES = [_masks(6, 0, 2, 5), _masks(4, 0)]
PICKUPS = [_masks(6, 1, 4), _masks(4, 1, 3)]
BOULDERS = [_masks(6, 4), _masks(4)]


def test_score_and_chance_by_hand():
    # pickups: A1 window {1,2} hit, w=2; A4 {3,4,5} hit, w=3; B1 {1,2} miss (the change at
    # step 0 does not count), w=2; B3 {2,3} miss, w=2 (the episode ends at 3).
    chance = (3 * (1 - 0.75 ** 2) + (1 - 0.75 ** 3)) / 4
    assert score(CHANGES, PICKUPS) == {"pickup_change_pct": 50.0, "pickups": 4,
                                       "pickup_chance_pct": round(100 * chance, 1), "change_rate": 0.25}
    assert round(100 * chance, 1) == 47.3


def test_score_events_reports_every_kind_and_the_table2_one():
    out = score_events(CHANGES, {"pickup": PICKUPS, "boulder": BOULDERS}, table2_event="boulder")
    assert out["boulder_change_pct"] == 100.0 and out["boulders"] == 1
    assert out["boulder_chance_pct"] == 57.8  # 1 - 0.75^3, window {3,4,5}
    assert out["pickup_change_pct"] == 50.0 and out["pickup_chance_pct"] == 47.3
    assert (out["table2_event"], out["table2_pct"], out["chance_pct"]) == ("boulder", 100.0, 57.8)


def test_trivial_models_score_no_better_than_chance():
    always = [np.ones(6, bool), np.ones(4, bool)]
    out = score_events(always, {"pickup": PICKUPS})
    assert out["table2_pct"] == out["chance_pct"] == 100.0 and out["change_rate"] == 1.0
    never = [np.zeros(6, bool), np.zeros(4, bool)]
    out = score_events(never, {"pickup": PICKUPS})
    assert out["table2_pct"] == out["chance_pct"] == 0.0 and out["change_rate"] == 0.0


def test_where_changes_by_hand():
    """Changes are counted by the action that led to them and by their distance to the latest
    event; step 0 never counts."""
    from thick_agents.benchmarks.contexts_bench import where_changes

    eye = np.eye(3)
    ch = [np.array([1, 1, 0, 1, 0, 0, 1, 0, 0, 0, 0, 0, 0, 1], bool), np.array([0, 0, 1], bool)]
    acts = [eye[[0, 2, 1, 1, 0, 0, 2, 0, 0, 0, 0, 0, 0, 1]], eye[[0, 1, 2]]]
    mk = [np.array([0, 0, 1] + [0] * 11, bool), np.zeros(3, bool)]
    w = where_changes(ch, acts, mk, ("N", "E", "PICKUP"))
    # changes at t = 1 (before the event at 2), 3 (1 after), 6 (4 after), 13 (11 after); episode 2: t = 2
    assert w["changes"] == 5
    assert w["after_action"] == {"PICKUP": 3, "E": 2}
    assert w["steps_after_event"] == {"0": 0, "1": 1, "2-4": 1, "5-9": 0, "10+": 1, "before": 2}
    assert where_changes(ch, acts, mk)["after_action"] == {"2": 3, "1": 2}     # no names: indices
    other = [np.array([0] * 5 + [1] + [0] * 8, bool), np.array([0, 1, 0], bool)]
    cells = [np.array([[0, 0], [1, 0], [1, 0], [2, 0], [2, 0], [2, 0], [3, 0]] + [[3, 1]] * 7), np.array([[0, 0], [1, 0], [2, 0]])]
    w = where_changes(ch, acts, mk, events={"pickup": mk, "other": other}, cells=cells, top_cells=2)
    assert w["steps_after"]["pickup"] == w["steps_after_event"]
    # "other" at t = 5 (episode 1) and t = 1 (episode 2): changes 1, 3 before; 6 one after; 13 eight after; 2 one after
    assert w["steps_after"]["other"] == {"0": 0, "1": 2, "2-4": 0, "5-9": 1, "10+": 0, "before": 2}
    # changed steps' cells: (1,0) t=1, (2,0) t=3, (3,0) t=6, (3,1) t=13, (2,0) t=2 of episode 2
    assert w["at_cell"] == {"2,0": {"changes": 2, "steps": 4}, "1,0": {"changes": 1, "steps": 3}}


def test_score_rejects_misaligned_episodes():
    with pytest.raises(ValueError, match="differ"):
        score([np.zeros(5, bool)], [np.zeros(6, bool)])


def _episode(env_id: str, seed: int = 0, detour_fraction: float = 0.0):
    """One noise-free scripted episode through RecordEvents -> (wrapper, actions, infos,
    privileged states); index t of infos/states is after step t (0: the reset)."""
    policy = make_scripted_policy(env_id, noise=0.0, seed=seed)
    env = RecordEvents(gym.make(env_id, image_size=16), policy, task_events(env_id), detour_fraction, seed)
    obs, info = env.reset(seed=seed)
    actions, infos, states = [None], [info], [env.unwrapped.privileged_state()]
    try:
        for _ in range(400):
            actions.append(policy.ACTIONS[policy(obs, env)])
            obs, _, terminated, truncated, info = env.step(policy.ACTIONS.index(actions[-1]))
            infos.append(info)
            states.append(env.unwrapped.privileged_state())
            if terminated or truncated:
                break
    finally:
        env.close()
    return env, actions, infos, states


def test_keyroom_pickup_event_and_door_first_detour():
    env, actions, infos, _ = _episode(KEYROOM)
    picked = [t for t, i in enumerate(infos) if i["item_picked_up"]]
    assert picked and np.flatnonzero(env.events[0]["pickup"]).tolist() == picked
    assert env.solved == [True] and env.detours == [False]

    env, actions, infos, states = _episode(KEYROOM, detour_fraction=1.0)
    assert env.detours == [True] and env.solved == [True]
    pickup = next(t for t, i in enumerate(infos) if i["item_picked_up"])
    applies = [t for t in range(1, pickup) if actions[t] == "APPLY"]
    assert len(applies) == 2
    for t in applies:  # next to the (still closed) door, without the key
        before = states[t - 1]
        (ax, ay), (dx, dy) = before["agent"], before["closed_doors"][0]
        assert max(abs(ax - dx), abs(ay - dy)) == 1 and not before["inventory"]
        assert states[t]["closed_doors"] == before["closed_doors"]


def test_water_crossing_marks_the_pickup_and_the_landing_on_the_far_bank():
    env, actions, infos, states = _episode(WATER)
    assert env.solved == [True]
    pickup = [t for t, i in enumerate(infos) if i["item_picked_up"]]
    assert len(pickup) == 1 and np.flatnonzero(env.events[0]["pickup"]).tolist() == pickup
    river = max(x for x, _ in states[-1]["water"])
    far = [t for t, ps in enumerate(states) if ps["agent"][0] > river]
    crossing = np.flatnonzero(env.events[0]["crossing"]).tolist()
    assert crossing == [far[0]] and pickup[0] < far[0]       # once: the first step on the far bank
    assert states[far[0] - 1]["agent"][0] <= river           # the step before it was over the water


def test_escape_room_boulder_event_precedes_the_push():
    env, actions, infos, states = _episode(ESCAPE)
    assert env.solved == [True]
    boulders = np.flatnonzero(env.events[0]["boulder"]).tolist()
    assert boulders

    def boulder_cells(ps):
        return sorted(p for d, p in ps["items"] if "boulder" in d)

    for t in boulders:
        assert not states[t]["levitating"]
        assert boulder_cells(states[t + 1]) != boulder_cells(states[t])  # the next step pushes it
    bridge = np.flatnonzero(env.events[0]["bridge"]).tolist()       # the frame the push leads to, once
    assert len(bridge) == 1 and boulder_cells(states[bridge[0] - 1]) and not boulder_cells(states[bridge[0]])
    assert bridge[0] - 1 in boulders and actions[bridge[0]] == "S"  # pushed south from the event's cell
    assert np.flatnonzero(env.events[0]["pickup"]).tolist() == [t for t, i in enumerate(infos)
                                                                 if i["item_picked_up"]]


def test_wand_of_death_marks_the_kill_at_the_move_answering_the_zap():
    env, actions, infos, states = _episode(WAND)
    assert env.solved == [True]
    kill = np.flatnonzero(env.events[0]["kill"]).tolist()
    assert len(kill) == 1 and actions[kill[0] - 1] == "ZAP" and actions[kill[0]] in "NESW"
    assert any("minotaur" in m for m, _ in states[kill[0] - 1]["monsters"])       # alive before it
    assert not any("minotaur" in m for m, _ in states[kill[0]]["monsters"])
    pickup = np.flatnonzero(env.events[0]["pickup"]).tolist()
    assert len(pickup) == 1 and pickup[0] < kill[0]
    assert [tuple(c) for c in env.cells[0]] == [tuple(ps["agent"]) for ps in states]


OLD_KEYS = {"env": str, "pickup_change_pct": float, "pickups": int, "change_rate": float, "updates": int,
            "dataset_steps": int, "episodes": int, "noise": float, "preset": str, "seconds": float}
NEW_KEYS = {"chance_pct": float, "pickup_chance_pct": float, "table2_event": str, "table2_pct": float,
            "events": dict, "dataset": dict, "boulder_change_pct": float, "boulders": int,
            "boulder_chance_pct": float}


def test_run_json_contract():
    from thick_agents.commands.bench import contexts_summary as _contexts_summary

    result = run(ESCAPE, steps=150, updates=2, device="cpu", batch_size=2, seq_len=8, values=True)
    for key, kind in {**OLD_KEYS, **NEW_KEYS}.items():
        assert isinstance(result[key], kind), (key, result[key])
    assert result["table2_event"] == "boulder"
    assert (result["table2_pct"], result["chance_pct"]) == (result["boulder_change_pct"],
                                                            result["boulder_chance_pct"])
    assert set(result["events"]) == {"pickup", "boulder", "bridge", "door"}
    for kind, e in result["events"].items():
        assert isinstance(e["what"], str) and e["what"]
        assert e["count"] == result[f"{kind}s"] and e["change_pct"] == result[f"{kind}_change_pct"]
        assert e["chance_pct"] == result[f"{kind}_chance_pct"]
    d = result["dataset"]
    assert (d["explorer"], d["noise"], d["detour_fraction"]) == ("scripted", 0.2, 0.5)
    assert d["detour"].startswith("door_first: ") and d["episodes"] == result["episodes"] >= 1
    assert 0 <= d["solved_episodes"] <= d["episodes"] and 0 <= d["detour_episodes"] <= d["episodes"]
    assert "boulder (Table 2)" in _contexts_summary(result)
    where = result["where"]                                   # where the changes are, by action and offset
    assert sum(where["after_action"].values()) == where["changes"] == sum(where["steps_after_event"].values())
    assert set(where["after_action"]) <= {"N", "E", "S", "W", "PICKUP", "APPLY"}
    assert set(where["steps_after"]) == {"pickup", "boulder", "bridge", "door"}
    assert sum(c["changes"] for c in where["at_cell"].values()) <= where["changes"]
    values = result["values"]                                 # --values: every change valued once
    assert set(values["by_event"]) <= {"at_event", "before", "after"}
    assert sum(g["changes"] for g in values["by_event"].values()) == where["changes"]


def test_cli_parses_detour_fraction():
    from thick_agents.cli import _build_parser

    args = _build_parser().parse_args(["bench", "contexts", "--env", ESCAPE, "--detour-fraction", "0.25"])
    assert (args.env, args.detour_fraction) == (ESCAPE, 0.25)


def test_policy_options_reach_the_scripted_policy_and_the_json():
    """--policy KEY=VALUE: read as YAML scalars, passed to the task's scripted policy, reported
    under dataset.policy_options; an option the policy lacks is one clear error."""
    from thick_agents.cli import _build_parser
    from thick_agents.commands.bench import bench_contexts

    wod = "thick/WandOfDeath-Advanced-v0"
    args = _build_parser().parse_args(["bench", "contexts", "--env", wod, "--policy", "answer_random_zaps=true",
                                       "--steps", "120", "--updates", "1", "--device", "cpu", "--json",
                                       "--set", "batch_size=2", "--set", "seq_len=8"])
    assert args.policy_options == ["answer_random_zaps=true"]
    import contextlib
    import io
    import json

    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert bench_contexts(args) == 0
    assert json.loads(out.getvalue())["dataset"]["policy_options"] == {"answer_random_zaps": True}
    assert make_scripted_policy(wod, answer_random_zaps=True).answer_random_zaps
    with pytest.raises(ValueError, match=r"no option 'door_first'.*zap_first, answer_random_zaps"):
        make_scripted_policy(wod, door_first=True)


def test_event_kinds_once_and_onset_mark_the_right_steps():
    """A flag seen on steps 2, 3, 5 of an episode: every step, its onsets (2, 5), or once (2)."""
    from thick_agents.benchmarks.contexts_bench import EventKind

    class Flags(gym.Env):
        observation_space, action_space = gym.spaces.Discrete(1), gym.spaces.Discrete(1)

        def reset(self, *, seed=None, options=None):
            self.t = 0
            return 0, {}

        def step(self, action):
            self.t += 1
            return 0, 0.0, self.t >= 6, False, {"flag": self.t in (2, 3, 5)}

    class NoPolicy:
        DETOUR = ""

        def reset(self):
            pass

    flag = lambda env, info: info["flag"]  # noqa: E731
    kinds = {"every": EventKind("", flag), "onset": EventKind("", flag, onset=True),
             "once": EventKind("", flag, once=True)}
    env = RecordEvents(Flags(), NoPolicy(), kinds)
    for _ in range(2):                                       # the latch is per episode
        env.reset()
        while not env.step(0)[2]:
            pass
    for ep in env.events:
        assert [t for t, x in enumerate(ep["every"]) if x] == [2, 3, 5]
        assert [t for t, x in enumerate(ep["onset"]) if x] == [2, 5]
        assert [t for t, x in enumerate(ep["once"]) if x] == [2]


def test_trace_scores_during_training_without_changing_it():
    """--trace-every N: the score after 0, N, 2N, ... updates and at the end; the last row is the
    final score, and tracing leaves the training itself (its random stream) untouched."""
    from thick_agents.cli import _build_parser
    from thick_agents.commands.bench import contexts_summary as _contexts_summary

    tiny = dict(steps=150, updates=3, device="cpu", batch_size=2, seq_len=8)
    traced = run(KEYROOM, trace_every=2, **tiny)
    plain = run(KEYROOM, **tiny)
    assert "trace" not in plain
    assert [row["update"] for row in traced["trace"]] == [0, 2, 3]
    last = traced["trace"][-1]
    assert (last["change_rate"], last["table2_pct"], last["chance_pct"]) == (
        plain["change_rate"], plain["table2_pct"], plain["chance_pct"])
    assert last["sparsity_scale"] == plain["sparsity_scale"]
    assert traced["trace"][0]["sparsity_scale"] == 0.0          # sparsity_scale auto starts at β = 0
    assert "update     2: change rate" in _contexts_summary(traced)
    args = _build_parser().parse_args(["bench", "contexts", "--trace-every", "125"])
    assert args.trace_every == 125


# ------------------------------------------------------------------ what a change is worth
def _tiny_model_and_episode(seed: int = 0):
    import torch

    from test_world_model import tiny
    from thick_agents.world_model import ThickWorldModel

    from thick_agents.benchmarks.contexts_bench import collect_scripted

    torch.manual_seed(seed)
    model = ThickWorldModel(tiny(), action_dim=6)
    data = collect_scripted(KEYROOM, 150, 0.2, seed, model.cfg.data.image_size)
    return model, data.replay.episodes[0]


def test_filter_losses_is_the_benchmarks_filter_and_shutting_acts_from_t_on():
    """No step shut: the changes are context_changes' and kl_coarse is KL[q || p^c] of the
    model's own deterministic filter. Shut at t: c_t = c_{t-1}, steps before t unchanged."""
    import torch

    from thick_agents.benchmarks.change_values import filter_losses
    from thick_agents.benchmarks.contexts_bench import context_changes
    from thick_agents.nn.distributions import categorical_kl

    model, ep = _tiny_model_and_episode()
    terms, changes, units = filter_losses(model, ep)
    ref = context_changes(model, ep).copy()
    ref[0] = False
    assert np.array_equal(changes, ref) and changes.sum() >= 3     # an untrained gate opens often
    with torch.no_grad():
        posts, _ = model.observe({k: v[None] for k, v in ep.items()}, sample=False, noise=False)
        kl = categorical_kl(posts["logits"], posts["coarse_logits"])[0].numpy()
    np.testing.assert_allclose(terms["kl_coarse"], kl, rtol=1e-5, atol=1e-6)
    t = int(np.flatnonzero(changes)[1])
    shut, ch2, units2 = filter_losses(model, ep, shut=t)
    assert not ch2[t] and units2[t] == 0
    for k in terms:
        np.testing.assert_array_equal(shut[k][:t], terms[k][:t])
    assert any(not np.allclose(shut[k][t:], terms[k][t:]) for k in terms)


def test_change_values_sum_the_rise_and_group_by_event():
    from thick_agents.benchmarks.change_values import TERMS, change_values, episode_change_values, filter_losses

    model, ep = _tiny_model_and_episode()
    base, changes, units = filter_losses(model, ep)
    rows = episode_change_values(model, ep)
    assert [r["t"] for r in rows] == list(np.flatnonzero(changes))
    r = rows[0]
    forced, _, _ = filter_losses(model, ep, shut=r["t"])
    by_hand = sum(float((forced[k][r["t"]:] - base[k][r["t"]:]).sum()) for k in TERMS)
    assert r["value"] == pytest.approx(by_hand)
    assert r["cost"] == pytest.approx(float(model.sparsity_weight()) * units[r["t"]])
    t_ev = rows[len(rows) // 2]["t"]
    marks = np.zeros(len(changes), bool)
    marks[t_ev] = True
    cells = np.stack([np.arange(len(changes)), np.zeros(len(changes), int)], 1)
    out = change_values(model, [ep], [marks], [cells], top=3)
    groups = out["by_event"]
    n_at = int(sum(abs(x["t"] - t_ev) <= 1 for x in rows))
    assert groups["at_event"]["changes"] == n_at
    assert sum(g["changes"] for g in groups.values()) == len(rows)
    assert groups.get("before", {"changes": 0})["changes"] == sum(x["t"] < t_ev - 1 for x in rows)
    assert len(out["at_cell"]) == 3 and all(v["changes"] == 1 for v in out["at_cell"].values())
