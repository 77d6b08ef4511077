"""rl-zoo3 baselines: the shipped hyper-parameter file covers the MiniHack and
Pin Pad tasks in a form thick compare can evaluate, and ``thick compare --algo zoo:ppo`` trains
through ``python -m rl_zoo3.train`` (tiny budget, the corridor) or reads a zoo log folder, the row
sitting beside the others and evaluated the same way."""
from __future__ import annotations

import json

import cv2
import pytest

import thick_envs
from thick_agents import zoo
from thick_agents.cli import main
from thick_agents.compare import evaluate_model


def test_shipped_ppo_file_covers_minihack_and_pinpad_as_compare_can_evaluate_them():
    table = zoo.read_yaml(zoo.hyperparams("ppo"))
    assert thick_envs.MINIHACK_IDS and thick_envs.PINPAD_IDS
    for env_id in (*thick_envs.MINIHACK_IDS, *thick_envs.PINPAD_IDS, *thick_envs.EXTRA_IDS):
        hp = zoo.entry(env_id, zoo.hyperparams("ppo"))         # no 'default' fallback: every task is listed
        assert env_id in table and hp["policy"] == "CnnPolicy" and hp["normalize"] is False
        assert not any(k in hp for k in ("frame_stack", "env_wrapper"))
        assert hp["n_steps"] * hp["n_envs"] % hp["batch_size"] == 0   # whole minibatches per update
    assert table["thick/PinPadFour-v0"]["n_timesteps"] == table["thick/River-v0"]["n_timesteps"] == 1e6
    with pytest.raises(ValueError, match="frame_stack, normalize|normalize, frame_stack"):
        zoo.check_entry({"policy": "CnnPolicy", "frame_stack": 4, "normalize": True}, "thick/River-v0", "f.yml")


def test_zoo_logs_written_by_rl_zoo3_are_read_back(tmp_path):
    # the exact layout and OrderedDict YAML that rl_zoo3.train writes (seen with rl_zoo3 2.9.2)
    run = tmp_path / "ppo" / "thick-Corridor-v0_2"
    (run / "thick-Corridor-v0").mkdir(parents=True)
    (run / "thick-Corridor-v0.zip").write_bytes(b"")
    (run / "thick-Corridor-v0" / "args.yml").write_text(
        "!!python/object/apply:collections.OrderedDict\n- - - env\n    - thick/Corridor-v0\n"
        "  - - n_timesteps\n    - 256\n  - - seed\n    - 3\n")
    (run / "thick-Corridor-v0" / "config.yml").write_text(
        "!!python/object/apply:collections.OrderedDict\n- - - normalize\n    - false\n  - - policy\n    - CnnPolicy\n")
    (tmp_path / "ppo" / "thick-Corridor-v0_3" / "thick-Corridor-v0").mkdir(parents=True)   # unfinished: no zip
    found = zoo.find_run(tmp_path, "thick/Corridor-v0", 3)
    assert found["model"] == str(run / "thick-Corridor-v0.zip") and found["n_timesteps"] == 256
    assert found["config"] == {"normalize": False, "policy": "CnnPolicy"}
    with pytest.raises(ValueError, match="with seed 0 .*python -m rl_zoo3.train --algo ppo --env thick/Corridor-v0"):
        zoo.find_run(tmp_path, "thick/Corridor-v0", 0)


def test_compare_zoo_ppo_trains_with_rl_zoo3_then_reads_its_logs(tmp_path, capsys):
    out = tmp_path / "cmp"
    base = ["compare", "--env", "thick/Corridor-v0", "--algo", "zoo:ppo", "--algo", "random", "--steps", "256",
            "--seeds", "1", "--episodes", "4", "--json"]
    assert main([*base, "--out", str(out)]) == 0
    r = json.loads(capsys.readouterr().out)
    assert [s["algo"] for s in r["summary"]] == ["zoo:ppo", "random"]
    assert "zoo:ppo>random" in r["probability_of_improvement"] and r["summary"][0]["iqm_ci95"] is not None
    assert cv2.imread(r["png"]) is not None
    row = next(x for x in json.loads((out / "compare.json").read_text())["runs"] if x["algo"] == "zoo:ppo")
    assert row["zoo"]["seed"] == 0 and row["zoo"]["n_timesteps"] == 256
    assert row["zoo"]["model"].startswith(str(out / "zoo" / "ppo" / "thick-Corridor-v0_"))
    # evaluated the same way as every row: evaluate_model on the saved zoo model gives the row's numbers
    from stable_baselines3 import PPO

    again = evaluate_model(PPO.load(row["zoo"]["model"], device="cpu"), "thick/Corridor-v0", 4, None, 0)
    assert again["returns"] == row["returns"] and again["success_rate"] == row["success_rate"]
    # --zoo-logs: nothing trained, the same model read from the zoo's log folder
    assert main([*base, "--out", str(tmp_path / "read"), "--zoo-logs", str(out / "zoo")]) == 0
    capsys.readouterr()
    read = next(x for x in json.loads((tmp_path / "read" / "compare.json").read_text())["runs"]
                if x["algo"] == "zoo:ppo")
    assert read["zoo"]["model"] == row["zoo"]["model"] and read["returns"] == row["returns"]
    assert not (tmp_path / "read" / "zoo").exists()
    assert main(["compare", "--algo", "zoo:ppo", "--seeds", "2", "--episodes", "2", "--out", str(tmp_path / "x"),
                 "--zoo-logs", str(out / "zoo")]) == 2                       # no zoo run with seed 1
    assert "no finished rl-zoo3 ppo run of thick/Corridor-v0 with seed 1" in capsys.readouterr().err
    assert main(["compare", "--algo", "random", "--out", str(tmp_path / "y"), "--zoo-logs", str(out / "zoo")]) == 2
    assert "--zoo-logs and --zoo-conf are for --algo zoo:ppo" in capsys.readouterr().err
