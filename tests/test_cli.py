"""`thick bench env` and `thick demo`: output contract."""
import json
from pathlib import Path

import cv2
import pytest

from thick_agents.cli import main


def test_bench_env_prints_one_json_object_with_the_documented_keys(capsys):
    assert main(["bench", "env", "--env", "thick/PinPadThree-v0", "--steps", "50", "--rounds", "2", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    (row,) = result["envs"]
    assert set(row) == {"id", "raw_steps_per_s", "steps_per_s", "overhead"}
    assert row["id"] == "thick/PinPadThree-v0"
    assert row["raw_steps_per_s"] > 0 and row["steps_per_s"] > 0
    assert abs(row["overhead"] - row["raw_steps_per_s"] / row["steps_per_s"]) < 0.01


def test_bench_env_rejects_an_unknown_id(capsys):
    assert main(["bench", "env", "--env", "thick/Nope-v0", "--json"]) == 2
    assert "unknown env id" in capsys.readouterr().err


def test_bench_floor_passes_set_overrides_to_every_agent(monkeypatch, capsys):
    from thick_agents.benchmarks import floor_bench

    seen = {}

    def fake_run(presets, algos, device, updates, env_id, overrides=None):
        seen.update(presets=presets, algos=algos, updates=updates, overrides=overrides)
        return {"peak_gflops": 100.0, "results": []}

    monkeypatch.setattr(floor_bench, "run", fake_run)
    assert main(["bench", "floor", "--updates", "2", "--set", "gate_layers=0", "--set", "sparsity_lr=0.003",
                 "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == {"peak_gflops": 100.0, "results": []}
    assert seen == {"presets": ["cpu-small"], "algos": ["dreamer", "thick-dreamer"], "updates": 2,
                    "overrides": {"gate_layers": 0, "sparsity_lr": 0.003}}


def test_demo_trains_evaluates_and_writes_its_outputs(tmp_path, capsys):
    """A short demo (260 steps: prefill, the pretrain update + 30); the figures of a full one are in docs/results/demo.md."""
    ids = ["thick/PinPadThree-v0", "thick/PinPadFour-v0"]
    assert main(["demo", "--out", str(tmp_path), "--steps", "260", "--eval-episodes", "4", "--max-steps", "40",
                 "--contexts-steps", "200", "--contexts-updates", "3", "--planning-episodes", "1"] + sum([["--env", i] for i in ids], [])) == 0
    out = capsys.readouterr().out
    summary = json.loads((tmp_path / "demo.json").read_text())
    assert summary["steps"] == 260 and summary["updates"] == 1 + 30 and summary["eval_episodes"] == 4
    # the figures are what evaluating the saved agent and the random baseline gives (thick eval's loop)
    from thick_agents import ThickDreamer
    from thick_agents.compare import evaluate_model

    agent = ThickDreamer.load(summary["model"], device="cpu")
    for name, model, size in (("thick_dreamer", agent, agent.cfg.data.image_size), ("random", None, None)):
        want = evaluate_model(model, summary["env"], 4, size, seed=0)
        assert summary[name] == {k: want[k] for k in ("mean_return", "success_rate")}, name
    for key in ("model", "learning_curve", "contexts_png", "world_model"):
        assert Path(summary[key]).is_file(), key
        assert Path(summary[key]).name in out                 # the demo says where its outputs are
    ctx = summary["contexts"]                                 # the contexts figure's model, on a key corridor
    assert ctx["env"] == "thick/KeyCorridor-L2-v0" and ctx["updates"] == 3 and ctx["table2_event"] == "pickup"
    # the Table-2 score is the saved contexts model's, rescored on the same scripted data
    from thick_agents.benchmarks.contexts_bench import collect_scripted, score_model
    from thick_agents.world_model import ThickWorldModel

    wm = ThickWorldModel.load(ctx["world_model"])
    data = collect_scripted(ctx["env"], 200, noise=0.2, seed=0, image_size=wm.cfg.data.image_size)
    rescored = score_model(wm, data, ctx["env"])[1]
    assert (ctx["table2_pct"], ctx["chance_pct"]) == (rescored["table2_pct"], rescored["chance_pct"])
    assert Path(ctx["world_model"]).is_file()
    plan = summary["planning"]                                # THICK PlaNet on the contexts model, zero-shot
    assert plan["env"] == "thick/KeyCorridor-L2-v0" and plan["episodes"] == 1
    assert plan["thick_planet"]["high_level_plans_per_episode"] >= 1          # a subgoal at the first step
    assert 0 < plan["thick_planet"]["noop_fraction"] < 1 or plan["thick_planet"]["success_rate"] == 1
    strip = cv2.imread(summary["planning_png"])
    assert strip is not None and strip.shape[1] >= 2 * 96     # frame | decoded subgoal
    assert Path(summary["planning_png"]).name in out
    figure = cv2.imread(summary["contexts_png"])
    assert figure is not None and figure.shape[1] >= 5 * 48   # one 48 px column per step of the episode
    curve = cv2.imread(summary["learning_curve"])
    assert curve is not None and curve.shape[0] > 100
    assert list((tmp_path / "checkpoints").glob("*.zip"))
    assert list(tmp_path.glob("thick-dreamer_*/events.out.tfevents.*"))
    sheet = cv2.imread(str(tmp_path / "contact_sheet.png"))
    assert sheet is not None and sheet.shape[0] > 2 * 96  # two rows of 96 px tiles
    table = json.loads((tmp_path / "step_rates.json").read_text())["random_episodes"]
    assert [r["id"] for r in table] == ids
    assert all(r["length"] == 40 and r["steps_per_s"] > 0 for r in table)
    assert "contact_sheet.png" in out


def test_compare_summarises_seeds_saves_each_run_and_resumes(tmp_path, capsys):
    args = ["compare", "--env", "thick/Corridor-v0", "--algo", "random", "--algo", "ppo", "--steps", "128",
            "--seeds", "2", "--episodes", "6", "--out", str(tmp_path), "--json"]
    assert main(args) == 0
    r = json.loads(capsys.readouterr().out)
    assert [s["algo"] for s in r["summary"]] == ["random", "ppo"]
    saved = json.loads((tmp_path / "compare.json").read_text())
    assert len(saved["runs"]) == 4 and {run["seed"] for run in saved["runs"]} == {0, 1}
    rand = [run["success_rate"] for run in saved["runs"] if run["algo"] == "random"]
    import numpy as np

    assert r["summary"][0]["success_rate"] == pytest.approx(np.mean(rand))
    assert r["summary"][0]["stderr"] == pytest.approx(np.std([run["mean_return"] for run in saved["runs"]
                                                              if run["algo"] == "random"], ddof=1) / np.sqrt(2))
    assert cv2.imread(r["png"]) is not None
    stamp = (tmp_path / "compare.json").stat().st_mtime_ns
    assert main(args) == 0                                    # resumed: nothing left to run
    assert (tmp_path / "compare.json").stat().st_mtime_ns == stamp
    capsys.readouterr()
    assert main(["compare", "--algo", "sac", "--out", str(tmp_path)]) == 2
    assert "unknown algorithms" in capsys.readouterr().err


def test_compare_dataset_initialises_the_world_model_agents_replay_only(tmp_path, capsys):
    """thick compare --dataset (the paper's PinPad protocol): the world-model rows say how many
    dataset transitions they started with (all of them), PPO and random none; the dataset is part
    of the setup; a missing folder or another image size fails before anything runs."""
    data = tmp_path / "data"
    assert main(["collect", "--env", "thick/Corridor-v0", "--steps", "60", "--out", str(data), "--image-size", "32"]) == 0
    steps = json.loads((data / "dataset.json").read_text())["steps"]
    tiny = sum([["--set", f"{k}={v}"] for k, v in dict(batch_size=2, seq_len=8, prefill=50, train_every=10, cnn_depth=4,
                                                           deter_dim=16, hidden_dim=16, stoch_categoricals=4,
                                                           stoch_classes=4, head_units=16, head_layers=1,
                                                           actor_units=16, critic_units=16, imag_horizon=3).items()], [])
    args = ["compare", "--env", "thick/Corridor-v0", "--algo", "dreamer", "--algo", "random", "--steps", "20",
            "--seeds", "1", "--episodes", "2", "--dataset", str(data), "--out", str(tmp_path / "cmp"), "--json"] + tiny
    assert main(args) == 0
    capsys.readouterr()
    saved = json.loads((tmp_path / "cmp" / "compare.json").read_text())
    assert saved["dataset"] == str(data)
    rows = {r["algo"]: r for r in saved["runs"]}
    assert rows["dreamer"]["dataset_steps"] == steps >= 50 and rows["random"]["dataset_steps"] == 0
    args[args.index("--dataset") + 1] = str(tmp_path / "nope")
    assert main(args) == 2
    assert "no dataset folder" in capsys.readouterr().err
    big = tmp_path / "big"
    assert main(["collect", "--env", "thick/Corridor-v0", "--steps", "5", "--out", str(big), "--image-size", "64"]) == 0
    capsys.readouterr()
    args[args.index("--dataset") + 1] = str(big)
    assert main(args[:args.index("--out") + 1] + [str(tmp_path / "cmp2")] + args[args.index("--out") + 2:]) == 2
    assert "64 px" in capsys.readouterr().err and not (tmp_path / "cmp2" / "compare.json").exists()


def test_config_show_prints_the_resolved_preset(capsys):
    import yaml

    from thick_agents.config import load_preset

    assert main(["config", "show", "minihack", "--set", "lr=3e-4"]) == 0
    shown = yaml.safe_load(capsys.readouterr().out)
    assert shown == load_preset("minihack", lr=3e-4).to_dict() and shown["world_model"]["lr"] == 3e-4
    assert main(["config", "show", "nope"]) == 2
    assert "available presets" in capsys.readouterr().err


def test_a_missing_optional_extra_is_one_line_naming_it(tmp_path, capsys, monkeypatch):
    """A missing extra (here minari, hidden from the import system) ends the command with one
    line that says what to install, exit code 2, no traceback; a plain ImportError stays a bug."""
    import sys

    from thick_agents.commands.common import USER_ERRORS
    from thick_envs.common import MissingExtra

    monkeypatch.setitem(sys.modules, "minari", None)          # `import minari` now raises ImportError
    code = main(["collect", "--env", "thick/Corridor-v0", "--steps", "20", "--format", "minari",
                 "--out", str(tmp_path / "d")])
    err = capsys.readouterr().err
    assert code == 2
    assert "thick-toolkit[minari]" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert MissingExtra in USER_ERRORS and ImportError not in USER_ERRORS


# ------------------------------------------------------------------ library errors, command-line words
def _options(parser) -> set[str]:
    """Every option string of ``parser`` and its subparsers."""
    import argparse

    found = set()
    for action in parser._actions:
        found.update(action.option_strings)
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                found |= _options(sub)
    return found


def test_every_flag_that_library_messages_are_translated_to_exists():
    from thick_agents.cli import _build_parser
    from thick_agents.commands.common import FLAGS

    assert set(FLAGS.values()) <= _options(_build_parser())


def test_cli_message_names_flags_for_parameters():
    from thick_agents.commands.common import cli_message

    assert cli_message("pass resume=True to continue it, overwrite=True to replace it, or another logdir=...") == \
        "pass --resume to continue it, --overwrite to replace it, or another --logdir"
    assert cli_message("collect with image_size=32 or pass overrides={'image_size': 64, 'lr': 0.001}.") == \
        "collect with --image-size 32 or pass --set image_size=64 --set lr=0.001."
    assert cli_message("unknown algos=['ppo', 'sac']; run it with backend='local'") == \
        "unknown --algo ppo --algo sac; run it with --backend local"
    # a --set pair is the command line's already, and names that are no parameter stay as they are
    assert cli_message("--set image_size='x': bad; ratio=2") == "--set image_size='x': bad; ratio=2"


def test_library_errors_name_parameters_and_the_command_line_says_flags(tmp_path, capsys):
    """The same refusal: a library user reads the parameters, `thick train` the flags."""
    from thick_agents.runs import RunDir

    RunDir(tmp_path).start({"algo": "dreamer"})
    with pytest.raises(ValueError, match=r"pass resume=True .* overwrite=True .* another logdir=\.\.\.") as info:
        RunDir(tmp_path).start({"algo": "dreamer"})
    assert "--" not in str(info.value)
    assert main(["train", "--algo", "dreamer", "--env", "thick/Corridor-v0", "--steps", "5", "--logdir",
                 str(tmp_path), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "pass --resume to continue it, --overwrite to replace it, or choose another " \
                                   "--logdir" in err


def test_no_library_error_spells_a_flag():
    """Outside ``thick_agents/commands/`` exceptions name parameters; a command line the user is told
    to run (another program's, ``python -m ...``) is quoted as it is."""
    import ast
    import re

    flag = re.compile(r"(?<![\w-])--[a-z]")
    root = Path(__file__).resolve().parents[1]
    found = []
    for path in sorted([*(root / "thick_agents").rglob("*.py"), *(root / "envs").rglob("*.py")]):
        if "commands" in path.relative_to(root).parts:
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Raise) and node.exc is not None:
                text = "".join(n.value for n in ast.walk(node.exc) if isinstance(n, ast.Constant)
                               and isinstance(n.value, str))
                if flag.search(text) and "python -m " not in text:
                    found.append(f"{path.relative_to(root)}:{node.lineno}: {text[:100]}")
    assert not found, "\n".join(found)
