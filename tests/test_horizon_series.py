"""The KeyCorridor series of ``thick bench horizon``: PPO's budget rule, ``shortest_solution`` in
every row, the series figure's points, the mechanism (the actor's probability of the scripted
action, V^long, contexts at the key pickup) on cases computed by hand, and the budget search."""
import json

import numpy as np
import pytest

from thick_agents.benchmarks import horizon_bench as hb
from thick_agents.benchmarks import learning_diagnosis as ld

from test_horizon_bench import TINY

L2, L4 = "thick/KeyCorridor-L2-v0", "thick/KeyCorridor-L4-v0"


def test_ppo_budget_rule_by_hand():
    budget = hb.ppo_budget(200, 50, 37.0)      # world-model agents learn 200 env steps in DreamerV2's 37 s
    assert budget["max_steps"] == 10_000 and budget["max_seconds"] == 37.0 and budget["factor"] == 50
    assert hb.ppo_limited_by(budget, 10_000) == "steps"          # PPO got all 50 x 200 steps within 37 s
    assert hb.ppo_limited_by(budget, 4_321) == "time"            # 37 s ran out after 4321 steps
    equal = hb.ppo_budget(200)                                   # the protocol before the series
    assert equal == {"rule": "equal env steps", "factor": 1, "max_steps": 200, "max_seconds": None}
    with pytest.raises(ValueError, match="dreamer"):
        hb.ppo_budget(200, 50)
    with pytest.raises(ValueError, match="add dreamer"):
        hb.bench([L2], ("thick-dreamer", "ppo"), ppo_factor=50, progress=False)


def test_budget_search_by_hand():
    def row(algo, seed, success):
        return {"env": "e", "algo": algo, "seed": seed,
                "curve": {"env_steps": [100, 200, 300, 400][:len(success)], "success": success, "return": success}}

    rows = [row("dreamer", 0, [0.2, 0.9, 0.8, 1.0]), row("dreamer", 1, [0.1, 0.7, 0.9, 1.0]),
            row("dreamer", 2, [0.0, 0.8, 0.6, 0.9]), row("ppo", 0, [0.0, 0.1, 0.2])]
    found = hb.budget_search(rows, 0.8)["e"]
    # means 0.1, 0.8, 0.767, 0.967: first >= 0.8 at 200; every seed >= 0.8 first at 400 (seed 2: 0.6 at 300)
    assert found["dreamer"] == {"threshold": 0.8, "seeds": 3, "first_mean": 200, "first_every_seed": 400}
    assert found["ppo"]["first_mean"] is None and found["ppo"]["first_every_seed"] is None


def test_pickup_contexts_by_hand():
    changes = [np.array([1, 0, 1, 0, 0], bool), np.array([0, 0, 0, 0, 0], bool), np.array([1, 1, 1], bool)]
    notes = [{"pickup": np.array([0, 0, 0, 1, 0], bool)},    # pickup at 3, a change at 2: hit (window 2..4)
             {"pickup": np.array([0, 0, 1, 0, 0], bool)},    # no change at all: miss
             None]                                            # a replay that failed: left out
    got = ld.pickup_contexts(changes, notes)
    p = 1 / 8                                # one change at a scorable step (step 0 never counts) of 4 + 4
    assert got["count"] == 2 and got["change_pct"] == 50.0 and got["change_rate"] == pytest.approx(p)
    assert got["chance_pct"] == pytest.approx(100 * (1 - (1 - p) ** 3), abs=0.05)   # both windows hold 3 steps
    assert ld.pickup_contexts([changes[2]], [None]) is None


@pytest.fixture(scope="module")
def scripted_l2():
    from thick_agents.benchmarks.contexts_bench import collect_scripted

    return collect_scripted(L2, 120, noise=0.0, seed=0, image_size=32, detour_fraction=0.0)


def test_replayed_annotations_are_the_scripted_actions_and_the_recorded_pickups(scripted_l2):
    """Noise-free, detour-free data: the replayed scripted action from every state is the one
    the episode took next, and the pickups are where RecordEvents marked them while collecting."""
    data = scripted_l2
    episodes = data.replay.all_episodes()[:len(data.solved)]
    notes = ld.scripted_annotations(L2, episodes)
    assert len(notes) == len(episodes) >= 5 and all(n is not None for n in notes)
    for ep, note, marks in zip(episodes, notes, data.events["pickup"], strict=True):
        actions = np.asarray(ep["action"]).argmax(-1)
        assert np.array_equal(note["scripted"][:-1], actions[1:]) and note["scripted"][-1] == -1
        assert np.array_equal(note["pickup"], marks) and note["pickup"].sum() == 1
        assert np.flatnonzero(note["pickup"])[0] == 3              # 2 moves east, then PICKUP: state 3
    tampered = {k: np.array(v) for k, v in episodes[0].items()}
    tampered["image"][4] = 255 - tampered["image"][4]            # a frame the replay cannot reproduce
    assert ld.scripted_annotations(L2, [tampered]) == [None]
    assert ld.scripted_annotations("thick/PinPadThree-v0", [episodes[0]]) == [None]   # no scripted policy


def test_diagnosis_p_scripted_and_pickups_by_hand(scripted_l2, monkeypatch):
    """A uniform actor: p_scripted is 1/A at every distance, counted once per annotated episode
    long enough. Contexts forced to change exactly at every step before the pickup's: every
    pickup is hit, and the change rate is one change per episode over its scorable steps."""
    import torch

    from thick_agents import ThickDreamer
    from thick_agents.world_model import gatel0rd

    data = scripted_l2
    agent = ThickDreamer(L2, preset="cpu-small", seed=0, **TINY)
    with torch.no_grad():
        last = [m for m in agent.actor_critic.actor.net.modules() if isinstance(m, torch.nn.Linear)][-1]
        last.weight.zero_()
        last.bias.zero_()
    episodes = [ep for ep in data.replay.all_episodes()[:len(data.solved)] if np.max(ep["reward"]) > 0.5]
    lengths = [len(ep["reward"]) for ep in episodes]

    def one_change_before_pickup(gate):          # the pickup is at state 3 in every episode (test above)
        out = torch.zeros(gate.shape[:2], dtype=torch.bool)
        out[:, 2] = True
        return out

    monkeypatch.setattr(gatel0rd, "context_changed", one_change_before_pickup)
    d = ld.diagnose(agent, data.replay, env_id=L2)
    assert d["episodes"] == d["scripted_episodes"] == len(episodes)
    for k in ld.STEPS_TO_GO:
        row = d["on_path"][str(k)]
        assert row["n_scripted"] == row["n"] == sum(n - 1 - k >= 0 for n in lengths)
        if row["n"]:
            assert row["p_scripted"] == pytest.approx(1 / 6, abs=1e-4)
            assert np.isfinite(row["v_long"]) and np.isfinite(row["value"])
    assert d["pickup"]["count"] == len(episodes) and d["pickup"]["change_pct"] == 100.0
    assert d["p_pickup"] == pytest.approx(1 / 6, abs=1e-4)          # the uniform actor's PICKUP on the key
    assert d["pickup"]["change_rate"] == pytest.approx(len(episodes) / sum(n - 1 for n in lengths), abs=1e-4)
    agent.env.close()


def test_pickup_counterfactuals_and_attribution_by_hand(scripted_l2):
    """Noise-free L2 data: the counterfactual changes the PICKUP (state 3) alone, into an action the
    env replays as a no-op, and without the key no exit is reached. A reward head that pays a
    constant b imagines b per step under either sequence: b x (T - 1) for both, no attribution."""
    import torch

    from thick_agents import ThickDreamer

    data = scripted_l2
    episodes = [ep for ep in data.replay.all_episodes()[:len(data.solved)] if np.max(ep["reward"]) > 0.5]
    notes = ld.scripted_annotations(L2, episodes)
    cfs = ld.pickup_counterfactuals(L2, episodes, notes, limit=3)
    assert [cf["episode"] for cf in cfs] == [0, 1, 2]
    for cf in cfs:
        ep = episodes[cf["episode"]]
        actions = np.asarray(ep["action"]).argmax(-1)
        assert list(np.flatnonzero(cf["actions"] != actions)) == [3] and actions[3] == 4   # PICKUP replaced
        assert cf["rewards"].max() < 0.5 < np.max(ep["reward"])                           # no exit without the key
        assert cf["rewards"][3] < 0                                    # the no-op's penalty, as the env pays it
    agent = ThickDreamer(L2, preset="cpu-small", seed=0, **TINY)
    wm = agent.world_model
    with torch.no_grad():
        last = [m for m in wm.heads.reward.modules() if isinstance(m, torch.nn.Linear)][-1]
        last.weight.zero_()
        last.bias.fill_(0.25)
    got = ld.pickup_attribution(wm, episodes, cfs)
    expected = np.mean([0.25 * (len(episodes[cf["episode"]]["reward"]) - 1) for cf in cfs])
    assert got["episodes"] == 3
    assert got["imagined_with"] == pytest.approx(expected, abs=1e-3) and got["imagined_without"] == got["imagined_with"]
    true = [float(wm.reward_target(torch.as_tensor(np.asarray(episodes[cf["episode"]]["reward"]), dtype=torch.float32))[1:].sum())
            for cf in cfs]
    assert got["true_with"] == pytest.approx(np.mean(true), abs=1e-4) and got["true_without"] < 0
    assert ld.pickup_attribution(wm, episodes, []) is None
    agent.env.close()


def test_mechanism_means_over_seeds_by_hand():
    def diag(p1, v1, lv1, pct):
        on_path = {str(k): {"p_scripted": p1 if k == 1 else None, "value": v1, "v_long": lv1} for k in ld.STEPS_TO_GO}
        return {"on_path": on_path, "pickup": {"change_pct": pct, "chance_pct": 10.0}, "p_pickup": p1 / 2,
                "pickup_attribution": {"imagined_with": 0.8, "imagined_without": pct / 100, "true_with": 0.75,
                                       "true_without": -0.05}}

    rows = [{"env": "e", "algo": "thick-dreamer", "seed": s, "diagnosis": diag(p, v, lv, pct),
             "diagnosis_trace": [{"env_steps": 50, **diag(p / 2, v, lv, pct / 2)}, {"env_steps": 100, **diag(p, v, lv, pct)}]}
            for s, (p, v, lv, pct) in enumerate(((0.5, 0.2, 0.4, 100.0), (0.3, 0.4, 0.6, 50.0)))]
    rows.append({"env": "e", "algo": "ppo", "seed": 0})                  # no diagnosis: not in the table
    m = hb.mechanism(rows)["e"]
    assert set(m) == {"thick-dreamer"}
    final = m["thick-dreamer"]["final"]
    assert final["p_scripted"] == {"1": 0.4, "5": None, "10": None, "15": None}
    assert final["value"]["15"] == pytest.approx(0.3) and final["v_long"]["5"] == pytest.approx(0.5)
    assert final["pickup_change_pct"] == 75.0 and final["pickup_chance_pct"] == 10.0
    assert final["p_pickup"] == pytest.approx(0.2)
    assert final["pickup_attribution"] == {"imagined_with": 0.8, "imagined_without": 0.75, "true_with": 0.75,
                                           "true_without": -0.05}
    trace = m["thick-dreamer"]["trace"]
    assert [t["env_steps"] for t in trace] == [50, 100] and trace[0]["seeds"] == 2
    assert trace[0]["p_scripted"]["1"] == pytest.approx(0.2) and trace[0]["pickup_change_pct"] == 37.5


def test_series_figure_has_one_point_per_task_and_algorithm(tmp_path):
    results = [{"env": f"thick/KeyCorridor-L{n}-v0", "algo": a, "seeds": 3, "success_mean": m, "success_se": 0.1,
                "shortest_solution": 2 * n + 4}
               for n, m in ((6, 0.5), (2, 1.0), (4, 0.75)) for a in ("dreamer", "thick-dreamer")]
    png, points = hb.plot_series(results, tmp_path / "s.png", horizon=15)
    assert png.stat().st_size > 1000
    assert points["dreamer"] == [[8, 1.0, 0.1], [12, 0.75, 0.1], [16, 0.5, 0.1]]    # sorted by length
    assert len(points["thick-dreamer"]) == 3
    one, pts = hb.plot_series(results[:2] + [{**results[0], "env": "x", "shortest_solution": None}], tmp_path / "n.png")
    assert one is None and not (tmp_path / "n.png").exists() and len(pts["dreamer"]) == 1


@pytest.fixture(scope="module")
def series_report(tmp_path_factory):
    out = tmp_path_factory.mktemp("series")
    result = hb.bench([L2, L4], hb.SERIES_ALGOS, steps=64, seeds=1, dataset_steps=80, eval_every=32, eval_episodes=1,
                      episodes=1, overrides=TINY, out=str(out), workers=1, progress=False, recipe=False, ppo_factor=2)
    return out, result


def test_series_rows_budget_figure_and_mechanism(series_report):
    out, result = series_report
    results = {(r["env"], r["algo"]): r for r in result["results"]}
    assert len(results) == 6
    for (env, _), r in results.items():
        assert r["shortest_solution"] == {L2: 8, L4: 12}[env]
    runs = {(r["env"], r["algo"]): r for r in result["runs"]}
    for env in (L2, L4):
        ppo, dreamer = runs[env, "ppo"], runs[env, "dreamer"]
        budget = ppo["ppo_budget"]
        assert budget["max_steps"] == 128 and budget["max_seconds"] == dreamer["train_s"]   # 2 x 64 steps, its seconds
        assert budget["limited_by"] == ("steps" if ppo["env_steps"] >= 128 else "time")
        assert ppo["env_steps"] <= 128 and dreamer["env_steps"] == runs[env, "thick-dreamer"]["env_steps"] == 64
        assert results[env, "ppo"]["ppo_budget"]["limited_by"] == [budget["limited_by"]]
        assert "ppo_budget" not in results[env, "dreamer"]
        thick = runs[env, "thick-dreamer"]
        assert thick["diagnosis"]["pickup"]["count"] >= 1 and "pickup" not in dreamer["diagnosis"]
        assert [p["env_steps"] for p in thick["diagnosis_trace"]] == [32, 64]             # every curve point
        assert set(thick["diagnosis_trace"][0]) == {"env_steps", *thick["diagnosis"]}
    assert result["figure"] == str(out / "horizon_series.png") and (out / "horizon_series.png").stat().st_size > 1000
    assert {a: len(p) for a, p in result["figure_points"].items()} == {a: 2 for a in hb.SERIES_ALGOS}
    assert set(result["mechanism"][L2]) == {"dreamer", "thick-dreamer"}
    assert set(result["mechanism"][L2]["thick-dreamer"]["final"]["p_scripted"]) == {"1", "5", "10", "15"}
    assert set(result["budget_search"][L2]) == set(hb.SERIES_ALGOS)
    assert result["setup"]["ppo_factor"] == 2 and result["setup"]["imag_horizon"] == TINY["imag_horizon"]
    saved = json.loads((out / "horizon.json").read_text())
    assert saved["figure_points"] == json.loads(json.dumps(result["figure_points"]))


def test_ppo_stops_when_its_seconds_run_out(series_report, tmp_path):
    row = hb.run_cell({"env": L2, "algo": "ppo", "seed": 0, "steps": 64, "preset": "cpu-small", "overrides": TINY,
                       "eval_every": 32, "eval_episodes": 1, "episodes": 1, "device": "cpu", "dataset": None,
                       "logdir": str(tmp_path / "ppo"), "ppo_budget": hb.ppo_budget(64, 50, 0.0)})
    assert row["env_steps"] < 3200 and row["ppo_budget"]["limited_by"] == "time"


def test_cli_series_defaults(monkeypatch):
    from thick_agents.cli import main

    seen = {}

    def fake_bench(env_ids=hb.DEFAULT_ENVS, algos=hb.ALGOS, steps=10_000, out="runs/horizon", ppo_factor=None, **kwargs):
        seen.clear()
        seen.update(env_ids=tuple(env_ids), algos=tuple(algos), steps=steps, out=out, ppo_factor=ppo_factor, **kwargs)
        return {"results": []}

    monkeypatch.setattr(hb, "bench", fake_bench)
    assert main(["bench", "horizon", "--series", "--steps", "500", "--json"]) == 0
    assert seen["env_ids"] == hb.SERIES == tuple(f"thick/KeyCorridor-L{n}-v0" for n in (2, 4, 6, 8))
    assert seen["algos"] == ("dreamer", "thick-dreamer", "ppo") and seen["ppo_factor"] == 50
    assert seen["out"] == "runs/horizon_series" and seen["steps"] == 500
    assert seen["budget_threshold"] == hb.BUDGET_THRESHOLD          # the CLI repeats the bench's default
    assert seen["seeds"] == 3 and seen["workers"] is None
    assert seen["overrides"] == {"target_change_rate": 0.2}      # the series' contexts, under --set
    main(["bench", "horizon", "--series", "--set", "target_change_rate=0.1", "--json"])
    assert seen["steps"] == hb.SERIES_STEPS == 4000 and seen["overrides"] == {"target_change_rate": 0.1}
    main(["bench", "horizon", "--env", L2, "--algo", "dreamer", "--json"])
    assert seen["ppo_factor"] is None and seen["out"] == "runs/horizon" and seen["env_ids"] == (L2,)
    assert seen["steps"] == 10_000 and seen["overrides"] == {}
    assert seen["subgoal_reward"] == "reach" and seen["require_progress"] is False
    main(["bench", "horizon", "--env", L2, "--algo", "ppo:subgoals", "--subgoal-reward", "potential", "--json"])
    assert seen["subgoal_reward"] == "potential"


def test_the_cli_offers_the_wrappers_subgoal_rewards():
    from thick_agents.commands.common import SUBGOAL_REWARDS
    from thick_agents.sb3 import wrappers

    assert SUBGOAL_REWARDS == wrappers.SUBGOAL_REWARDS     # repeated there to keep the CLI light to start


def test_the_diagnosis_trace_does_not_change_what_the_agent_learns(series_report, tmp_path):
    import torch

    from thick_agents.train import train_agent

    out, _ = series_report
    data = out / "thick_KeyCorridor-L2-v0" / "datasets" / "seed0"
    weights = {}
    for name, callbacks in (("plain", []), ("traced", [hb.diagnosis_trace(data, tmp_path / "traced", 16)])):
        result = train_agent("thick-dreamer", L2, "cpu-small", 48, 0, str(tmp_path / name), "cpu", TINY,
                             eval_every=48, eval_episodes=1, checkpoint_every=48, progress_bar=False, verbose=0,
                             dataset=str(data), callbacks=callbacks)
        weights[name] = torch.cat([p.detach().flatten() for p in result["agent"].policy.parameters()])
    assert torch.equal(weights["plain"], weights["traced"])
    assert [p["env_steps"] for p in hb.read_trace(tmp_path / "traced")] == [16, 32, 48]
