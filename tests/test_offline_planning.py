"""The zero-shot set-up (Sec. 3.3) end to end: ``thick collect`` -> ``thick train --dataset`` ->
``thick eval`` / ``thick bench plan``, its errors, and PlaNet trained offline beating random.

Learning check: a sticky-random dataset of ``thick/Corridor-v0`` (1500 steps, about half of the
episodes reach the goal by chance), PlaNet trained on it only (200 updates of a small model),
evaluated zero-shot with a cheap CEM (horizon 4, 100 candidates, 3 iterations) on 20 episodes:
1.00 success when this test was written (300 updates: PlaNet 1.00, THICK PlaNet 1.00), random
0.55.
"""
import json

import numpy as np
import pytest
import torch

from thick_agents import PlaNet, ThickPlaNet
from thick_agents.cli import main
from thick_agents.compare import evaluate_model
from thick_agents.train import load_agent
from test_learning import SMALL

ENV = "thick/Corridor-v0"
WM_ONLY = {k: v for k, v in SMALL.items() if not k.startswith(("actor", "critic", "lh_critic", "slow"))}
TINY = ["--set", "cnn_depth=8", "--set", "deter_dim=32", "--set", "hidden_dim=32", "--set", "stoch_categoricals=4",
        "--set", "stoch_classes=4", "--set", "context_dim=2", "--set", "head_units=32", "--set", "head_layers=1",
        "--set", "hl_f_units=32", "--set", "hl_ap_units=32", "--set", "batch_size=4", "--set", "seq_len=8"]
CHEAP_PLANNER = ["--set", "cem_horizon=3", "--set", "cem_candidates=20", "--set", "cem_top_k=4",
                 "--set", "cem_iterations=2", "--set", "mcts_simulations=5"]


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("corridor_data")
    assert main(["collect", "--env", ENV, "--steps", "1500", "--out", str(out), "--image-size", "32"]) == 0
    return out


def test_collect_writes_episodes_and_metadata(dataset):
    meta = json.loads((dataset / "dataset.json").read_text())
    assert meta["env_id"] == ENV and meta["explorer"] == "sticky-random" and meta["image_size"] == 32
    assert 1400 <= meta["steps"] <= 1500                       # finished episodes' transitions
    assert meta["frames"] == meta["steps"] + meta["episodes"]
    assert 0.2 < meta["mean_return"] < 0.8                     # sticky random reaches the goal about half of the time
    assert len(list(dataset.glob("*.npz"))) >= meta["episodes"]


@pytest.mark.parametrize("algo", ["planet", "thick-planet"])
def test_train_offline_then_eval_and_bench(dataset, tmp_path, capsys, algo):
    logdir = tmp_path / algo
    assert main(["train", "--algo", algo, "--env", ENV, "--dataset", str(dataset), "--updates", "4",
                 "--logdir", str(logdir), "--quiet"] + TINY) == 0
    model = logdir / "model.zip"
    assert model.is_file()
    capsys.readouterr()
    assert main(["eval", "--model", str(model), "--episodes", "2", "--out", str(tmp_path / "eval"), "--json"]
                + CHEAP_PLANNER) == 0
    r = json.loads(capsys.readouterr().out)
    assert {"env", "algo", "episodes", "returns", "mean_return", "stderr", "success_rate", "mean_length",
            "s_per_action", "subgoal_pngs"} <= set(r)
    assert r["env"] == ENV and r["episodes"] == 2 and len(r["returns"]) == 2 and r["s_per_action"] > 0
    assert json.loads((tmp_path / "eval" / "eval.json").read_text())["returns"] == r["returns"]
    if algo == "thick-planet":
        assert len(r["subgoal_pngs"]) == 2 and r["high_level_plans_per_episode"] >= 1
        import cv2

        strip = cv2.imread(r["subgoal_pngs"][0])
        assert strip is not None and strip.shape[1] >= 2 * 32    # frame | decoded subgoal
    else:
        assert r["subgoal_pngs"] == []
    assert main(["bench", "plan", "--algo", algo, "--env", ENV, "--steps", "2", "--model", f"{algo}={model}",
                 "--json"]) == 0                              # a saved agent, timed at its own settings
    row = json.loads(capsys.readouterr().out)["results"][0]
    assert row["trained"] and row["actions"] == 2 and row["cem"]["candidates"] == 1000


def test_bench_plan_json_contract(capsys):
    assert main(["bench", "plan", "--env", ENV, "--steps", "3", "--json"] + TINY + CHEAP_PLANNER) == 0
    r = json.loads(capsys.readouterr().out)
    assert [row["algo"] for row in r["results"]] == ["planet", "thick-planet"]
    assert all(row["s_per_action"] > 0 and row["actions"] == 3 for row in r["results"])
    assert r["results"][0]["cem"] == {"horizon": 3, "candidates": 20, "top_k": 4, "iterations": 2}
    assert r["results"][1]["high_level_plans"] >= 1
    assert r["ratio"] == pytest.approx(r["results"][1]["s_per_action"] / r["results"][0]["s_per_action"], rel=0.01)


def test_offline_errors_say_what_is_wrong(tmp_path, dataset, capsys):
    assert main(["train", "--algo", "planet", "--env", ENV, "--dataset", str(tmp_path / "nope"), "--updates", "1",
                 "--logdir", str(tmp_path / "a"), "--quiet"]) == 2
    assert "thick collect" in capsys.readouterr().err
    wrong = tmp_path / "big"
    assert main(["collect", "--env", ENV, "--steps", "20", "--out", str(wrong), "--image-size", "48"]) == 0
    capsys.readouterr()
    assert main(["train", "--algo", "planet", "--env", ENV, "--dataset", str(wrong), "--updates", "1",
                 "--logdir", str(tmp_path / "b"), "--quiet"]) == 2
    assert "image_size" in capsys.readouterr().err
    # an online agent with --dataset starts its replay with it: checked before any step
    assert main(["train", "--algo", "dreamer", "--env", "thick/PinPadThree-v0", "--dataset", str(dataset),
                 "--steps", "10", "--logdir", str(tmp_path / "c"), "--quiet"]) == 2
    assert "collected on thick/Corridor-v0" in capsys.readouterr().err
    assert main(["train", "--algo", "dreamer", "--env", ENV, "--dataset", str(wrong), "--steps", "10",
                 "--logdir", str(tmp_path / "d"), "--quiet"]) == 2
    assert "48 px" in capsys.readouterr().err


@pytest.mark.parametrize("cls", [PlaNet, ThickPlaNet], ids=["planet", "thick-planet"])
def test_planner_trained_offline_beats_random_zero_shot(dataset, cls):
    torch.manual_seed(0)
    agent = cls(ENV, preset="cpu-small", seed=0, **WM_ONLY)
    agent.learn_offline(str(dataset), 200)
    agent.set_planner(cem_horizon=4, cem_candidates=100, cem_top_k=10, cem_iterations=3, mcts_simulations=10)
    planet = evaluate_model(agent, ENV, 20, agent.cfg.image_size)["success_rate"]
    rand = evaluate_model(None, ENV, 20)["success_rate"]
    assert planet >= rand + 0.3, f"{cls.__name__} {planet:.2f} vs random {rand:.2f}"
    assert np.isfinite(planet)


def test_bench_zero_shot_json_contract_and_reuse(tmp_path, capsys):
    planner = [arg.replace("--set", "--planner") for arg in CHEAP_PLANNER]
    args = ["bench", "zero-shot", "--env", ENV, "--steps", "60", "--updates", "2", "--episodes", "2",
            "--out", str(tmp_path), "--json"] + TINY + planner
    assert main(args) == 0
    r = json.loads(capsys.readouterr().out)
    assert [(row["env"], row["algo"]) for row in r["results"]] == [(ENV, "planet"), (ENV, "thick-planet"),
                                                                   (ENV, "planet-on-thick")]
    assert all(row["shortest_solution"] is None and row["eval_max_steps"] == 8 for row in r["results"])
    assert "figure" not in r                                  # one task, no known shortest solution: no plot
    assert {"mean_return", "stderr", "success_rate", "s_per_action", "noop_fraction"} <= set(r["results"][0])
    assert r["results"][0]["noop_fraction"] is None           # the corridor has no step penalty to count
    assert r["results"][1]["high_level_plans_per_episode"] >= 1
    assert r["setup"]["planner"]["cem_candidates"] == 20 and r["setup"]["explorer"] == "sticky-random"
    assert set(r["ratio"]) == {ENV}
    data = r["datasets"][ENV]                                 # what the planners learnt from
    assert data["steps"] >= 60 and data["episodes"] >= 1 and 0 <= data["rewarded_steps"] <= data["steps"]
    assert data["explorer"] == "sticky-random" and data["detour_fraction"] is None
    model = tmp_path / ENV.replace("/", "_") / "planet" / "model.zip"
    stamp = model.stat().st_mtime_ns
    assert r["setup"]["overrides"]["target_change_rate"] == 0.2               # the bench's, under --set
    thick = load_agent(tmp_path / ENV.replace("/", "_") / "thick-planet" / "model.zip", device="cpu")
    assert thick.cfg.world_model.target_change_rate == 0.2
    assert r["seconds"][ENV].keys() >= {"planet_eval", "thick-planet_eval", "planet-on-thick_eval"}
    assert main(args) == 0                                    # datasets, agents and evaluations are reused
    again = json.loads(capsys.readouterr().out)
    assert model.stat().st_mtime_ns == stamp
    assert again["results"] == r["results"] and again["seconds"][ENV] == {}
    assert main(args + ["--episodes", "1"]) == 0              # another evaluation asked for: it is made
    fewer = json.loads(capsys.readouterr().out)
    assert set(fewer["seconds"][ENV]) == {"planet_eval", "thick-planet_eval", "planet-on-thick_eval"}
    assert model.stat().st_mtime_ns == stamp


KC2, KC4 = "thick/KeyCorridor-L2-v0", "thick/KeyCorridor-L4-v0"


def test_bench_zero_shot_on_the_key_corridor_series(tmp_path, capsys):
    """Two corridor lengths, a 60-step mixed dataset each, 2 updates, 1 episode: the series' rows,
    the mix, the evaluation cap, the flat-planned THICK row and the success-by-length figure."""
    import cv2

    planner = [arg.replace("--set", "--planner") for arg in CHEAP_PLANNER]
    args = ["bench", "zero-shot", "--env", KC2, "--env", KC4, "--steps", "60", "--updates", "2", "--episodes", "1",
            "--out", str(tmp_path), "--json"] + TINY + planner
    assert main(args) == 0
    r = json.loads(capsys.readouterr().out)
    rows = {(row["env"], row["algo"]): row for row in r["results"]}
    assert list(rows) == [(e, a) for e in (KC2, KC4) for a in ("planet", "thick-planet", "planet-on-thick")]
    for env, n in ((KC2, 2), (KC4, 4)):
        for algo in ("planet", "thick-planet", "planet-on-thick"):
            row = rows[(env, algo)]
            assert row["shortest_solution"] == 2 * n + 4 and row["eval_max_steps"] == 2 * (2 * n + 4) + 10
            assert 1 <= row["mean_length"] <= row["eval_max_steps"]          # the cap holds
            low, high = row["success_ci95"]                                   # Wilson, 1 episode
            assert low <= row["success_rate"] <= high and high - low > 0.5
        assert "high_level_plans_per_episode" not in rows[(env, "planet-on-thick")]   # planned flat: no subgoals
        assert rows[(env, "thick-planet")]["high_level_plans_per_episode"] >= 1
        assert not list((tmp_path / env.replace("/", "_") / "planet-on-thick").glob("**/model.zip"))  # not trained
        mix = r["datasets"][env]["mix"]                       # 70 % scripted, 30 % sticky-random env steps
        assert (mix["scripted_steps"], mix["sticky_steps"], mix["sticky_share"]) == (42, 18, 0.3)
        assert r["datasets"][env]["explorer"] == "scripted+sticky-random" and r["datasets"][env]["noise"] == 0.2
        assert mix["scripted_episodes"] >= 3                  # 42 steps of 8- or 12-step episodes, noise 0.2
        assert mix["detour"] == r["datasets"][env]["detour"] == "pass_key_first"
    assert r["setup"]["explorer"] == "scripted+sticky-random" and r["setup"]["planet_horizon"] == 3
    assert r["setup"]["algos"] == ["planet", "thick-planet", "planet-on-thick"]
    assert r["setup"]["eval_max_steps_rule"].startswith("2 * shortest_solution + 10")
    figure = cv2.imread(r["figure"])
    assert figure is not None and figure.shape[:2] == (340, 550)     # 5.5 x 3.4 in at 100 dpi


def test_zero_shot_scripted_episodes_take_pass_key_first_where_the_policy_has_it(tmp_path):
    """KeyRoom's own detour is door_first; the zero-shot bench's data take pass_key_first there too
    (the series' first lesson), other tasks their own, and the dataset's metadata names it."""
    from thick_agents.benchmarks.zero_shot_bench import scripted_detour
    from thick_agents.data.datasets import collect_dataset

    assert scripted_detour("thick/KeyRoom-Fixed-S5-v0") == scripted_detour(KC4) == "pass_key_first"
    assert scripted_detour("thick/WaterCrossing-Ring-v0") == "water_first"
    assert scripted_detour("thick/Corridor-v0") is None                        # no scripted policy
    meta = collect_dataset("thick/KeyRoom-Fixed-S5-v0", 30, tmp_path / "d", "scripted", image_size=16,
                           progress=False, detour_fraction=1.0, detour="pass_key_first")
    assert meta["detour"] == "pass_key_first" and meta["detour_fraction"] == 1.0
    with pytest.raises(ValueError, match="scripted explorer only"):
        collect_dataset(KC4, 10, tmp_path / "e", "sticky-random", image_size=16, progress=False,
                        detour="pass_key_first")


def test_success_by_length_plot_leaves_out_tasks_without_a_shortest_solution(tmp_path, monkeypatch):
    from thick_agents.benchmarks import zero_shot_bench

    drawn = []
    import matplotlib.axes

    real = matplotlib.axes.Axes.plot
    monkeypatch.setattr(matplotlib.axes.Axes, "plot", lambda ax, *a, **k: drawn.append((a, k["label"])) or real(ax, *a, **k))
    rows = [{"algo": "planet", "shortest_solution": 12, "success_rate": 0.5},
            {"algo": "planet", "shortest_solution": 8, "success_rate": 1.0},
            {"algo": "planet", "shortest_solution": None, "success_rate": 0.0},
            {"algo": "thick-planet", "shortest_solution": 8, "success_rate": 0.25}]
    out = zero_shot_bench.plot_success_by_length(rows, 12, tmp_path / "f.png")
    assert out.stat().st_size > 1000
    assert drawn == [(((8, 12), (1.0, 0.5)), "planet"), (((8,), (0.25,)), "thick-planet")]   # sorted by length


def test_plan_flat_plans_thick_planets_model_with_planets_cem():
    """``plan_flat()``: THICK PlaNet keeps its C-RSSM (contexts and all) but plans with FlatMPC, no subgoals."""
    from thick_agents.planning.mpc import FlatMPC, SubgoalMPC

    agent = ThickPlaNet(ENV, preset="cpu-small", seed=0, **WM_ONLY)
    agent.set_planner(cem_horizon=3, cem_candidates=20, cem_top_k=4, cem_iterations=2, mcts_simulations=5)
    assert isinstance(agent.policy.planner, SubgoalMPC) and agent.policy.subgoals
    weights = {k: v.clone() for k, v in agent.world_model.state_dict().items()}
    agent.plan_flat()
    assert type(agent.policy.planner) is FlatMPC and agent.policy.planner.horizon == 3
    assert agent.policy.thick and not agent.policy.subgoals and agent.policy.planner.wm is agent.world_model
    assert all(torch.equal(v, agent.world_model.state_dict()[k]) for k, v in weights.items())
    agent.policy.record_subgoals = True
    obs = np.zeros((1, *agent.observation_space.shape), np.uint8)
    action, state = agent.predict(obs, state=None, episode_start=np.ones(1, bool), deterministic=True)
    assert action.shape == (1,) and agent.policy.subgoal_log == []       # no high-level plan was made


def test_zero_shot_cli_defaults_are_the_series_budget():
    """The CLI repeats the bench's defaults (it does not import the bench): they must agree."""
    import inspect

    from thick_agents.benchmarks import zero_shot_bench as zs
    from thick_agents.cli import _build_parser as build_parser
    from thick_agents.commands import bench as bench_cmd

    args = build_parser().parse_args(["bench", "zero-shot"])
    params = inspect.signature(zs.bench).parameters
    assert (args.updates, args.episodes, args.explorer, args.sticky_share, args.cap_episodes) == \
        (zs.UPDATES, zs.EPISODES, "auto", zs.MIX["sticky_share"], True) == (1500, 20, "auto", 0.3, True)
    assert params["updates"].default == zs.UPDATES and params["episodes"].default == zs.EPISODES
    assert params["env_ids"].default == zs.SERIES and args.env_ids is None     # None: the bench's series
    assert bench_cmd.ZS_MIX == zs.MIX_NAME
    assert [zs.eval_max_steps(e) for e in zs.SERIES] == [26, 34, 42, 50, 58]          # N = 2 ... 10: 2(2N + 4) + 10
    assert zs.eval_max_steps("thick/KeyCorridor-L12-v0") == 66
    assert zs.eval_max_steps("thick/Door-v0") is None and zs.resolve_explorer("auto", "thick/Door-v0") == "sticky-random"
