"""``thick bench horizon``: one shared dataset per seed, the same env steps for every algorithm,
the JSON contract, learning curves, resume, and the summary's statistics computed by hand."""
import json

import numpy as np
import pytest

from thick_agents import stats
from thick_agents.benchmarks import horizon_bench

TINY = dict(batch_size=4, seq_len=12, prefill=40, train_every=10, cnn_depth=8, deter_dim=32, hidden_dim=32,
            stoch_categoricals=4, stoch_classes=4, context_dim=4, head_units=32, head_layers=1,
            hl_ap_units=32, hl_ap_layers=1, hl_f_units=32, hl_f_layers=1, actor_units=32, actor_layers=1,
            critic_units=32, critic_layers=1, lh_critic_units=32, lh_critic_layers=1, imag_horizon=5,
            image_size=32)
ENV = "thick/KeyRoom-Fixed-S5-v0"
RESULT_KEYS = {"env", "algo", "seeds", "seed_ids", "success_mean", "success_se", "sampled_success_mean",
               "sampled_success_se", "iqm", "iqm_ci95", "return_mean", "env_steps",
               "train_s", "shortest_solution"}


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("horizon")
    result = horizon_bench.bench([ENV], ("dreamer", "ppo"), steps=128, seeds=1, dataset_steps=60, eval_every=64,
                                 eval_episodes=1, episodes=2, overrides=TINY, out=str(out), workers=1,
                                 progress=False, recipe=False)
    return out, result


def test_json_contract_and_fair_budget(report):
    out, result = report
    assert {r["algo"] for r in result["results"]} == {"dreamer", "ppo"}
    for row in result["results"]:
        assert set(row) == RESULT_KEYS | ({"ppo_budget"} if row["algo"] == "ppo" else set())
        assert row["seeds"] == 1 and row["seed_ids"] == [0] and row["env"] == ENV
        assert row["shortest_solution"] is None                        # KeyRoom's is not known
    ppo_row = next(r for r in result["results"] if r["algo"] == "ppo")
    assert ppo_row["ppo_budget"] == {"rule": "equal env steps", "factor": 1, "max_steps": 128,
                                     "max_seconds": [None], "limited_by": ["steps"]}   # without ppo_factor
    assert result["figure"] is None                                    # no task of known shortest solution
    runs = {r["algo"]: r for r in result["runs"]}
    data = out / "thick_KeyRoom-Fixed-S5-v0" / "datasets" / "seed0"
    transitions = sum(len(np.load(f)["image"]) - 1 for f in data.glob("*.npz"))
    assert runs["dreamer"]["dataset_steps"] == transitions >= 54     # the seed's dataset, read whole
    assert runs["ppo"]["dataset_steps"] == 0                        # PPO learns from the env alone
    assert result["setup"]["env_only"] == ["ppo"]
    diag = runs["dreamer"]["diagnosis"]                             # measured on the seed's solved episodes
    assert "diagnosis" not in runs["ppo"]
    profile = runs["ppo"]["action_profile"]                         # PPO's policy on its own sampled episodes
    assert sum(profile["action_share"].values()) == pytest.approx(1.0, abs=1e-3) and profile["steps"] > 0
    assert 0.0 <= profile["entropy"] <= profile["uniform_entropy"] + 1e-6 and "action_profile" not in runs["dreamer"]
    assert diag["uniform_p"] == pytest.approx(1 / 6, abs=1e-4) and diag["episodes"] >= 1
    assert 0 < diag["on_path"]["1"]["p_next"] < 1 and diag["on_path"]["1"]["n"] == diag["episodes"]
    assert diag["replay_reward"] > 0                                # solved episodes hold the goal's reward
    for r in runs.values():
        assert r["env_steps"] == 128                                # the same online budget
        assert r["sampled_success_rate"] in (0.0, 0.5, 1.0)         # 2 episodes, the policy's actions sampled
        assert r["curve"]["env_steps"] == [64, 128]                 # a curve point every eval_every
        assert len(r["curve"]["success"]) == 2
    saved = json.loads((out / "horizon.json").read_text())
    assert saved["results"] == json.loads(json.dumps(result["results"]))
    assert (out / "thick_KeyRoom-Fixed-S5-v0_curve.png").stat().st_size > 1000


def test_finished_runs_are_read_back_not_trained_again(report, monkeypatch):
    out, result = report

    def no_training(*args, **kwargs):
        raise AssertionError("a finished run was trained again")

    monkeypatch.setattr(horizon_bench, "_train_world_model_agent", no_training)
    monkeypatch.setattr(horizon_bench, "_train_ppo", no_training)
    again = horizon_bench.bench([ENV], ("dreamer", "ppo"), steps=128, seeds=1, dataset_steps=60, eval_every=64,
                                eval_episodes=1, episodes=2, overrides=TINY, out=str(out), workers=1,
                                progress=False, recipe=False)
    assert again["runs"] == result["runs"]


def test_a_row_from_before_a_key_gets_it_from_its_model(report, monkeypatch):
    """A finished run's cell.json without the sampled score and the pickup attribution (written
    before they existed) gets both from its model.zip when read back, and keeps them."""
    out, _ = report
    cell_json = out / "thick_KeyRoom-Fixed-S5-v0" / "dreamer" / "seed0" / "cell.json"
    row = json.loads(cell_json.read_text())
    old = {k: v for k, v in row.items() if k not in ("sampled_success_rate", "sampled_mean_return")}
    old["diagnosis"] = {k: v for k, v in row["diagnosis"].items() if k not in ("pickup_attribution", "p_pickup")}
    cell_json.write_text(json.dumps(old))
    monkeypatch.setattr(horizon_bench, "_train_world_model_agent", lambda *a: pytest.fail("trained again"))
    cell = {"env": ENV, "algo": "dreamer", "seed": 0, "logdir": str(cell_json.parent), "device": "cpu",
            "episodes": 2, "dataset": str(out / "thick_KeyRoom-Fixed-S5-v0" / "datasets" / "seed0")}
    got = horizon_bench.run_cell(cell)
    assert got["sampled_success_rate"] in (0.0, 0.5, 1.0) and {"pickup_attribution", "p_pickup"} <= set(got["diagnosis"])
    assert got["diagnosis"]["on_path"] == row["diagnosis"]["on_path"]      # the same model, the same diagnosis
    assert json.loads(cell_json.read_text()) == got


def test_summary_by_hand():
    rows = [{"env": "e", "algo": a, "seed": s, "success_rate": v, "mean_return": v - 1, "env_steps": 100,
             "train_s": 10.0 + s}
            for a, vals in (("thick-dreamer", (1.0, 0.5, 0.75)), ("dreamer", (0.0, 0.25, 0.5))) for s, v in enumerate(vals)]
    results, poi = horizon_bench.summarise(rows)
    thick, flat = results
    assert thick["success_mean"] == pytest.approx(0.75)
    assert thick["success_se"] == pytest.approx(np.std([1.0, 0.5, 0.75], ddof=1) / np.sqrt(3))
    assert flat["return_mean"] == pytest.approx(0.25 - 1)
    assert thick["train_s"] == 11.0
    if stats.available():
        assert thick["iqm"] == pytest.approx(0.75)       # 3 runs: the IQM is the middle one
        assert poi["e"]["thick-dreamer>dreamer"]["p"] == pytest.approx(8.5 / 9)   # 8 of 9 pairs won, one tied (counts half)
    else:
        assert thick["iqm"] is None and poi == {}


def test_unknown_algorithm_is_named(tmp_path):
    with pytest.raises(ValueError, match="planet"):
        horizon_bench.bench([ENV], ("planet",), out=str(tmp_path), progress=False)


def test_diagnosis_by_hand(report):
    """A uniform actor and a constant critic: p_next is 1/A and the value the constant at every
    distance, counted once per solved episode long enough to have that many steps to go."""
    import torch

    from thick_agents import DreamerV2
    from thick_agents.benchmarks.learning_diagnosis import STEPS_TO_GO, diagnose

    out, _ = report
    data = out / "thick_KeyRoom-Fixed-S5-v0" / "datasets" / "seed0"
    agent = DreamerV2(ENV, preset="cpu-small", seed=0, **TINY)
    with torch.no_grad():
        for net, bias in ((agent.actor_critic.actor.net, 0.0), (agent.actor_critic.critic, 0.5)):
            last = [m for m in net.modules() if isinstance(m, torch.nn.Linear)][-1]
            last.weight.zero_()
            last.bias.fill_(bias)
    d = diagnose(agent, data)
    lengths = [len(np.load(f)["reward"]) for f in sorted(data.glob("*.npz")) if np.load(f)["reward"].max() > 0.5]
    assert d["episodes"] == len(lengths) >= 1
    for k in STEPS_TO_GO:
        row = d["on_path"][str(k)]
        assert row["n"] == sum(n - 1 - k >= 0 for n in lengths)
        if row["n"]:
            assert row["p_next"] == pytest.approx(1 / 6, abs=1e-4) and row["value"] == pytest.approx(0.5, abs=1e-4)
    agent.env.close()


def test_a_run_stopped_before_its_first_checkpoint_starts_again_from_the_dataset(report, tmp_path):
    from thick_agents.runs import RunDir

    out, result = report
    data = out / "thick_KeyRoom-Fixed-S5-v0" / "datasets" / "seed0"
    logdir = tmp_path / "dreamer" / "seed0"
    RunDir(logdir).start({"algo": "dreamer", "env_id": ENV, "preset": "cpu-small", "overrides": TINY, "seed": 0,
                          "steps": 64, "dataset": str(data)})        # what a run killed at once leaves
    row = horizon_bench.run_cell({"env": ENV, "algo": "dreamer", "seed": 0, "steps": 64, "preset": "cpu-small",
                                  "overrides": TINY, "eval_every": 64, "eval_episodes": 1, "episodes": 1,
                                  "device": "cpu", "dataset": str(data), "logdir": str(logdir)})
    dreamer = next(r for r in result["runs"] if r["algo"] == "dreamer")
    assert row["dataset_steps"] == dreamer["dataset_steps"] > 0 and row["env_steps"] == 64


def test_thick_diagnosis_adds_v_long_and_context_changes(report):
    """THICK Dreamer's rows add V^long (Eq. 19) and the share of states where the context
    changed, the latter equal to the contexts benchmark's own count on the same episodes."""
    from thick_agents import ThickDreamer
    from thick_agents.benchmarks.contexts_bench import context_changes
    from thick_agents.benchmarks.learning_diagnosis import STEPS_TO_GO, _solved, diagnose

    out, _ = report
    data = out / "thick_KeyRoom-Fixed-S5-v0" / "datasets" / "seed0"
    agent = ThickDreamer(ENV, preset="cpu-small", seed=0, **TINY)
    d = diagnose(agent, data)
    episodes = _solved(data, 40)
    changes = [context_changes(agent.world_model, {k: np.asarray(ep[k]) for k in
                                                   ("image", "action", "reward", "is_first", "is_terminal")})
               for ep in episodes]
    for k in STEPS_TO_GO:
        row = d["on_path"][str(k)]
        marks = [float(ch[len(ch) - 1 - k]) if len(ch) - 1 - k > 0 else 0.0 for ch in changes if len(ch) - 1 - k >= 0]
        if row["n"]:
            assert row["context_change"] == pytest.approx(float(np.mean(marks)), abs=1e-4)
            assert np.isfinite(row["v_long"])
    agent.env.close()


def test_ppo_on_the_wrappers_learns_on_a_world_model_trained_offline_on_the_seeds_mix(tmp_path):
    """The wrapped PPO's world model learns from the zero-shot bench's scripted+sticky-random mix
    of the seed (failed PICKUPs and APPLYs are common in it), not from the agents' dataset."""
    from stable_baselines3 import PPO

    result = horizon_bench.bench([ENV], ("ppo:features", "ppo:subgoals"), steps=128, seeds=1, dataset_steps=60,
                                 eval_every=64, eval_episodes=1, episodes=2, overrides=TINY, out=str(tmp_path),
                                 workers=1, progress=False, recipe=False, wm_updates=2, mcts_simulations=2)
    task = tmp_path / "thick_KeyRoom-Fixed-S5-v0"
    progress = json.loads((task / "world_models" / "seed0" / "progress.json").read_text())
    assert progress["updates"] == 2 and progress["dataset"] == str((task / "wm_datasets" / "seed0").resolve())
    mix = json.loads((task / "wm_datasets" / "seed0" / "mix.json").read_text())
    assert (mix["explorer"], mix["steps"], mix["sticky_steps"]) == ("scripted+sticky-random", 60, 18)
    assert result["setup"]["wm_updates"] == 2 and result["setup"]["mcts_simulations"] == 2
    assert result["setup"]["wm_dataset"] == "scripted+sticky-random"
    runs = {r["algo"]: r for r in result["runs"]}
    for algo, wrapper in (("ppo:features", "ThickFeatures"), ("ppo:subgoals", "ThickSubgoals")):
        r = runs[algo]
        assert r["env_steps"] == 128 and r["curve"]["env_steps"] == [64, 128] and r["dataset_steps"] == 0
        assert "diagnosis" not in r                                  # PPO itself learns from the env alone
        saved = PPO.load(task / algo.replace(":", "-") / "seed0" / "model.zip", device="cpu")
        assert saved.thick_wrapper["wrapper"] == wrapper
        assert saved.thick_wrapper["world_model"]["path"] == str((task / "world_models" / "seed0" / "world_model.pt").resolve())
    assert runs["ppo:subgoals"]["curve"]["return"] and {r["algo"] for r in result["results"]} == set(runs)
    assert set(runs["ppo:features"]["action_profile"]["thick"]) == {"context_change_rate"}   # the wrapper's counts
    assert {"replans_per_step", "reached_per_episode", "bonus_per_episode"} <= set(runs["ppo:subgoals"]["action_profile"]["thick"])


def test_an_unknown_world_model_dataset_is_refused_before_any_work(tmp_path):
    with pytest.raises(ValueError, match="wm_dataset='sticky'.*scripted"):
        horizon_bench.bench([ENV], ("ppo:features",), steps=128, seeds=1, dataset_steps=60, out=str(tmp_path),
                            workers=1, progress=False, wm_dataset="sticky")
    assert not list(tmp_path.iterdir())
