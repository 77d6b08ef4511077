"""`thick train-world-model`: data in, checkpoint + logs out, resumable, clear errors."""
import csv
import json

import pytest

from thick_agents.atomic import file_sha256
from thick_agents.cli import main
from thick_agents.world_model.thick_world_model import ThickWorldModel


def updates_logged(csv_path):
    with open(csv_path, newline="") as f:
        return [int(float(row["time/updates"])) for row in csv.DictReader(f)]


SMALL = ["--set", "batch_size=4", "--set", "seq_len=10", "--preset", "cpu-small", "--seed", "0"]


def test_collect_train_checkpoint_and_resume(tmp_path, capsys, monkeypatch):
    logdir = tmp_path / "wm"
    args = ["train-world-model", "--env", "thick/PinPadThree-v0", "--collect", "60", "--logdir", str(logdir)] + SMALL
    assert main(args + ["--updates", "2"]) == 0
    assert (logdir / "world_model.pt").is_file() and (logdir / "progress.csv").is_file()
    assert list(logdir.glob("events.out.tfevents*"))
    assert len(list((logdir / "replay").glob("*.npz"))) >= 1
    assert json.loads((logdir / "progress.json").read_text())["updates"] == 2
    header = (logdir / "progress.csv").read_text().splitlines()[0].split(",")
    for term in ("wm/pred_image", "wm/kl_precise", "wm/kl_coarse", "wm/sparsity", "wm/change_rate", "wm/sparsity_scale"):
        assert term in header
    # a row logged after the checkpoint, then killed: the resumed run logs update 3 again
    csv_path = logdir / "progress.csv"
    late = next(csv.reader(csv_path.read_text().splitlines()[1:]))
    late[header.index("time/updates")] = "3"
    with open(csv_path, "a", newline="") as f:
        csv.writer(f, lineterminator="\n").writerow(late)
    assert updates_logged(csv_path) == [2, 3]
    # resume: the same command with more updates continues from 2, on the same replay, and its
    # progress.csv keeps the rows up to the checkpoint (SB3's csv output alone would empty it)
    assert main(args + ["--updates", "4"]) == 0
    assert json.loads((logdir / "progress.json").read_text())["updates"] == 4
    assert updates_logged(csv_path) == [2, 4]
    assert "updates 4" in capsys.readouterr().out
    # a finished run started again writes nothing: its checkpoint stays byte for byte (a PPO trained
    # on its features checks the sha256), even where this code would save it differently
    before = file_sha256(logdir / "world_model.pt")
    logs = {f.name: f.read_bytes() for f in logdir.iterdir() if f.is_file()}
    saves = []
    monkeypatch.setattr(ThickWorldModel, "save", lambda self, path: saves.append(path))
    assert main(args + ["--updates", "4"]) == 0
    assert saves == [] and file_sha256(logdir / "world_model.pt") == before
    assert {f.name: f.read_bytes() for f in logdir.iterdir() if f.is_file()} == logs   # no log started afresh
    assert json.loads((logdir / "progress.json").read_text())["updates"] == 4


def test_train_from_a_saved_dataset(tmp_path):
    from thick_agents.data.collect import collect

    collect("thick/PinPadFour-v0", 50, seed=1, image_size=32).save(tmp_path / "data")
    logdir = tmp_path / "wm"
    assert main(["train-world-model", "--env", "thick/PinPadFour-v0", "--dataset", str(tmp_path / "data"),
                 "--updates", "1", "--logdir", str(logdir)] + SMALL) == 0
    assert (logdir / "world_model.pt").is_file()


def test_clear_errors(tmp_path, capsys):
    base = ["train-world-model", "--env", "thick/PinPadThree-v0", "--updates", "1", "--logdir", str(tmp_path / "x")]
    assert main(base + ["--dataset", str(tmp_path / "missing")]) == 2
    assert "no replay/dataset folder" in capsys.readouterr().err
    assert main(base + ["--collect", "10", "--preset", "nope"]) == 2
    assert "available presets" in capsys.readouterr().err
    assert main(base + ["--collect", "10", "--set", "not_a_field=1"]) == 2
    assert "unknown --set key" in capsys.readouterr().err
    corrupt = tmp_path / "c"
    corrupt.mkdir()
    (corrupt / "world_model.pt").write_bytes(b"garbage")
    args = ["train-world-model", "--env", "thick/PinPadThree-v0", "--collect", "20", "--updates", "1",
            "--logdir", str(corrupt)] + SMALL
    assert main(args) == 2
    assert "not a readable THICK world-model checkpoint" in capsys.readouterr().err


def test_bench_world_model_json_contract(capsys):
    assert main(["bench", "world-model", "--preset", "cpu-small", "--updates", "1", "--json"]) == 0
    (row,) = json.loads(capsys.readouterr().out)["results"]
    for key in ("preset", "thick_s_per_update", "flat_s_per_update", "ratio"):
        assert key in row
    assert row["thick_s_per_update"] > 0 and row["flat_s_per_update"] > 0
    assert row["ratio"] == pytest.approx(row["thick_s_per_update"] / row["flat_s_per_update"], rel=0.01)


def test_viz_contexts_draws_frames_contexts_and_one_row_per_high_level_action(tmp_path, capsys):
    import cv2

    from thick_agents.viz.contexts import TILE

    logdir = tmp_path / "wm"
    assert main(["train-world-model", "--env", "thick/PinPadThree-v0", "--collect", "40", "--updates", "1",
                 "--logdir", str(logdir)] + SMALL) == 0
    out = tmp_path / "ctx.png"
    assert main(["viz", "contexts", "--model", str(logdir / "world_model.pt"), "--env", "thick/PinPadThree-v0",
                 "--steps", "12", "--out", str(out), "--tensorboard", str(tmp_path / "tb")]) == 0
    img = cv2.imread(str(out))
    assert img.shape[1] == 12 * TILE
    n_actions = 3  # cpu-small: 3 high-level actions -> frames + 3 prediction rows of TILE px
    assert img.shape[0] > (1 + n_actions) * TILE
    assert list((tmp_path / "tb").glob("events.out.tfevents*"))
    assert "context changes in 12 steps" in capsys.readouterr().out


def test_bench_update_json_contract():
    from thick_agents.benchmarks.update_bench import bench

    small = {"batch_size": 2, "seq_len": 6, "train_every": 3, "imag_horizon": 3}
    result = bench(["dreamer", "thick-dreamer"], ["cpu-small"], "thick/PinPadThree-v0", updates=1, learn_steps=6,
                   overrides=small)
    rows = {r["algo"]: r for r in result["results"]}
    assert set(rows) == {"dreamer", "thick-dreamer"}
    for row in rows.values():
        assert {"preset", "algo", "s_per_update", "env_steps_per_s"} <= set(row)
        assert row["s_per_update"] > 0 and row["env_steps_per_s"] > 0
    assert result["ratio"] == pytest.approx(rows["thick-dreamer"]["s_per_update"] / rows["dreamer"]["s_per_update"],
                                            rel=0.01)
    with pytest.raises(ValueError, match=r"unknown algos=\['ppo'\]"):    # the parameter; the command line says --algo
        bench(["ppo"], ["cpu-small"])


def test_ctrl_c_inside_an_update_checkpoints_that_update_whole(tmp_path, monkeypatch):
    """Ctrl-C arrives inside the second update: it finishes and is counted, then the run stops and
    checkpoints. The checkpoint's Adam step counts (both levels) equal its update count."""
    import os
    import signal

    import torch

    from thick_agents.world_model import ThickWorldModel

    real, calls = ThickWorldModel.train_step, []

    def interrupted_step(self, *args, **kwargs):
        out = real(self, *args, **kwargs)
        calls.append(1)
        if len(calls) == 2:
            os.kill(os.getpid(), signal.SIGINT)      # after the step's optimisers, before it is counted
        return out

    monkeypatch.setattr(ThickWorldModel, "train_step", interrupted_step)
    logdir = tmp_path / "wm"
    main(["train-world-model", "--env", "thick/PinPadThree-v0", "--collect", "60", "--logdir", str(logdir),
          "--updates", "4"] + SMALL)
    assert len(calls) == 2 and json.loads((logdir / "progress.json").read_text())["updates"] == 2
    ckpt = torch.load(logdir / "world_model.pt", weights_only=True)
    for opt in ("opt_low", "opt_high"):
        assert {int(s["step"]) for s in ckpt[opt]["state"].values()} == {2}, opt
