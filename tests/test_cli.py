"""`thick bench env` and `thick demo`: output contract."""
import json

import cv2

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


def test_demo_writes_contact_sheet_and_step_rates(tmp_path, capsys):
    ids = ["thick/PinPadThree-v0", "thick/PinPadFour-v0"]
    assert main(["demo", "--out", str(tmp_path), "--max-steps", "40"] + sum([["--env", i] for i in ids], [])) == 0
    sheet = cv2.imread(str(tmp_path / "contact_sheet.png"))
    assert sheet is not None and sheet.shape[0] > 2 * 96  # two rows of 96 px tiles
    table = json.loads((tmp_path / "step_rates.json").read_text())["random_episodes"]
    assert [r["id"] for r in table] == ids
    assert all(r["length"] == 40 and r["steps_per_s"] > 0 for r in table)
    assert "contact_sheet.png" in capsys.readouterr().out
