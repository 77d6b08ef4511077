"""Nothing lost, nothing mixed, one clear line for bad input.

Crash safety under real kill -9 lives in test_crash_safety.py; the CLI fuzz in
test_cli_fuzz.py. Here: the pieces, each with the behaviour a user sees."""
from __future__ import annotations

import csv
import io
import json
import os
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch

from tests.test_agents import TINY
from thick_agents.atomic import atomic_path, remove_stale_temporaries, write_json
from thick_agents.cli import main
from thick_agents.data.replay import SequenceReplay

ENV = "thick/Corridor-v0"
SMALL = {**TINY, "prefill": 12, "seq_len": 8, "train_every": 6}


def _sets(overrides: dict) -> list[str]:
    return sum((["--set", f"{k}={v}"] for k, v in overrides.items()), [])


def _train_args(logdir: Path, steps: int, *extra: str, overrides: dict | None = None) -> list[str]:
    return ["train", "--algo", "thick-dreamer", "--env", ENV, "--steps", str(steps), "--logdir", str(logdir),
            "--eval-every", "20", "--eval-episodes", "1", "--checkpoint-every", "10", "--quiet",
            *_sets(overrides if overrides is not None else SMALL), *extra]


def _transitions(replay_dir: Path, snapshot: dict) -> int:
    r = SequenceReplay.from_directory(replay_dir, snapshot=snapshot)
    return sum(len(e["image"]) - 1 for e in r.all_episodes())


# ---- atomic writes ------------------------------------------------------------------------
def test_a_failed_write_leaves_the_old_file_whole_and_no_temporary(tmp_path):
    target = tmp_path / "result.json"
    write_json(target, {"v": 1})
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            tmp.write_text('{"v": 2, "half')
            raise RuntimeError("killed mid-write")
    assert json.loads(target.read_text()) == {"v": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["result.json"]
    (tmp_path / ".result.json.tmp-123-4.json").write_text("left by a kill")
    assert remove_stale_temporaries(tmp_path) == 1 and [p.name for p in tmp_path.iterdir()] == ["result.json"]


def test_a_write_that_finds_no_space_names_its_file_and_leaves_the_old_one_whole(tmp_path):
    import errno
    import pickle

    from thick_agents.errors import DiskFullError, as_disk_full

    target = tmp_path / "model.zip"
    target.write_bytes(b"the old agent")
    with pytest.raises(DiskFullError) as caught:
        with atomic_path(target) as tmp:
            tmp.write_bytes(b"half")
            try:   # as torch and zipfile report it: their own error, the OSError in its context
                raise OSError(errno.EFBIG, "File too large")
            except OSError:
                raise RuntimeError("[enforce fail at inline_container.cc:672] . unexpected pos 128 vs 0")
    assert target.read_bytes() == b"the old agent" and [p.name for p in tmp_path.iterdir()] == ["model.zip"]
    text = str(caught.value)
    assert "\n" not in text and str(target) in text and "(EFBIG: File too large)" in text and "kept: " in text
    again = pickle.loads(pickle.dumps(caught.value.with_context(kept="the checkpoint at step 20")))
    assert again.errno == errno.EFBIG and "kept: the checkpoint at step 20;" in str(again)
    # h5py puts the errno into its message only; other errors are no full disk
    assert as_disk_full(OSError("Can't write data (file write failed: errno = 28, error message = 'No space left "
                                "on device')"), "x.hdf5").errno == errno.ENOSPC
    assert as_disk_full(OSError(errno.EACCES, "Permission denied")) is None and as_disk_full(ValueError("x")) is None


def _episode(T: int, reward: float = 0.0, size: int = 8, actions: int = 2) -> dict:
    return {"image": np.full((T, size, size, 3), 7, np.uint8), "action": np.zeros((T, actions), np.float32),
            "reward": np.full(T, reward, np.float32), "is_first": np.eye(1, T, dtype=bool)[0],
            "is_terminal": np.zeros(T, bool)}


def test_snapshot_then_discard_brings_a_folder_back_to_the_checkpoint(tmp_path):
    replay = SequenceReplay(seq_len=2).attach(tmp_path)
    replay.add_episode(_episode(4, 1.0))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["0000000-4.npz"]  # written as it finished
    for t in range(3):
        replay.add_step({k: v[t] for k, v in _episode(3, 2.0).items()}, worker=0)
    snap = replay.snapshot(10)
    assert snap == {"episodes": 1, "ongoing": ["ongoing-0-10.npz"], "steps": 7}
    # after the checkpoint: the episode ends, another starts and finishes, a write is cut short
    for t in range(3, 5):
        replay.add_step({"image": np.zeros((8, 8, 3), np.uint8), "action": np.zeros(2, np.float32), "reward": 2.0,
                         "is_first": False, "is_terminal": t == 4}, worker=0)
    replay.add_episode(_episode(2, 3.0))
    (tmp_path / ".0000003-9.npz.tmp-1-2.npz").write_bytes(b"half")
    assert len(list(tmp_path.glob("0*.npz"))) == 3
    dropped = SequenceReplay.discard_other_snapshots(tmp_path, snap)
    assert dropped == {"episodes": 2, "steps": 4 + 1}
    back = SequenceReplay.from_directory(tmp_path, snapshot=snap)
    assert back.num_episodes == 1 and len(back) == 7
    assert back.finish_ongoing() == 2 and back.num_episodes == 2   # the unfinished one, closed where it stood
    np.testing.assert_array_equal(back.episodes[1]["reward"], [2.0, 2.0, 2.0])


def test_a_replay_refuses_episodes_of_another_image_size_or_action_space():
    replay = SequenceReplay()
    replay.add_episode(_episode(3, size=8))
    with pytest.raises(ValueError, match="image shape"):
        replay.add_episode(_episode(3, size=16))
    with pytest.raises(ValueError, match="action size"):
        replay.add_episode(_episode(3, actions=5))


# ---- thick train: resume, no mixing -------------------------------------------------------
def test_resume_continues_from_the_checkpoint_keeps_history_and_ends_at_the_step_count(tmp_path, capsys):
    logdir = tmp_path / "run"
    assert main(_train_args(logdir, 40)) == 0
    manifest = json.loads((logdir / "run.json").read_text())
    assert manifest["checkpoint"]["step"] == 40 and manifest["checkpoint"]["model"] == "model.zip"
    assert _transitions(logdir / "replay", manifest["checkpoint"]["replay"]) == 40
    assert sorted(p.name for p in (logdir / "checkpoints").iterdir()) == [
        f"thick-dreamer_{k}_steps.zip" for k in (10, 20, 30, 40)]
    capsys.readouterr()
    assert main(_train_args(logdir, 60, "--resume")) == 0
    captured = capsys.readouterr()
    out = captured.err                 # status lines go to stderr, so a bench's --json stdout stays JSON
    assert "from its checkpoint at step 40" in out and "from its checkpoint" not in captured.out
    manifest = json.loads((logdir / "run.json").read_text())
    assert manifest["checkpoint"]["step"] == 60
    assert _transitions(logdir / "replay", manifest["checkpoint"]["replay"]) == 60
    history = np.load(logdir / "evaluations.npz")
    assert list(history["timesteps"]) == [20, 40, 60]        # the first run's evaluations kept
    assert history["successes"].shape == (3, 1)              # SB3's success record, from info["is_success"]
    from thick_agents.train import load_agent

    assert load_agent(logdir / "model.zip").num_timesteps == 60


def test_a_new_run_into_a_used_logdir_is_refused_unless_resume_or_overwrite(tmp_path, capsys):
    logdir = tmp_path / "run"
    assert main(_train_args(logdir, 20)) == 0
    capsys.readouterr()
    assert main(_train_args(logdir, 20)) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "already holds a run" in err and "--resume" in err and "--overwrite" in err
    assert main(_train_args(logdir, 20, "--overwrite")) == 0
    manifest = json.loads((logdir / "run.json").read_text())
    assert _transitions(logdir / "replay", manifest["checkpoint"]["replay"]) == 20   # not 40: nothing mixed


def test_resume_warns_when_the_settings_differ_and_refuses_another_env(tmp_path, capsys):
    logdir = tmp_path / "run"
    assert main(_train_args(logdir, 20)) == 0
    capsys.readouterr()
    assert main(_train_args(logdir, 30, "--resume", overrides={**SMALL, "actor_ent": 0.01})) == 0
    err = capsys.readouterr().err
    assert "warning: --set " in err and "--set actor_ent=0.01 differs" in err and "keeps its own" in err
    args = _train_args(logdir, 40, "--resume")
    args[args.index(ENV)] = "thick/PinPadThree-v0"
    assert main(args) == 2
    assert "run of env_id 'thick/Corridor-v0'" in capsys.readouterr().err


def test_load_then_set_env_works_with_another_number_of_envs(tmp_path):
    import thick_agents
    from stable_baselines3.common.env_util import make_vec_env

    agent = thick_agents.DreamerV2(ENV, seed=0, **SMALL)
    agent.save(tmp_path / "a")
    loaded = thick_agents.DreamerV2.load(tmp_path / "a.zip")
    loaded.set_env(make_vec_env(ENV, n_envs=2, env_kwargs={"image_size": 32}))
    loaded.learn(30)
    assert loaded.num_timesteps == 30 and loaded.n_envs == 2


# ---- train-world-model and collect: one dataset, one kind --------------------------------
def test_train_world_model_resumes_on_its_dataset_and_refuses_another(tmp_path, capsys):
    data, other = tmp_path / "data", tmp_path / "other"
    for folder in (data, other):
        assert main(["collect", "--env", ENV, "--steps", "60", "--out", str(folder), "--image-size", "32"]) == 0
    wm_args = ["train-world-model", "--env", ENV, "--updates", "2", "--logdir", str(tmp_path / "wm"),
               *_sets({k: v for k, v in SMALL.items() if k not in ("prefill", "train_every")})]
    assert main([*wm_args, "--dataset", str(data)]) == 0
    capsys.readouterr()
    wm_args[wm_args.index("2")] = "4"
    assert main([*wm_args, "--dataset", str(data)]) == 0
    err = capsys.readouterr().err               # the resume line is a status line: stderr, as thick train's
    frames = SequenceReplay.from_directory(data).__len__()
    assert f"from update 2 (data: {data}, {frames} frames)" in err and frames > 60
    assert main([*wm_args, "--dataset", str(other)]) == 2
    err = capsys.readouterr().err
    assert "another dataset" in err and "--overwrite" in err
    logdir = tmp_path / "wm"
    old_events = set(logdir.glob("events.out.tfevents*"))
    assert main([*wm_args, "--dataset", str(other), "--overwrite"]) == 0
    # the old run's logs went with it: progress.csv holds the new run's rows only, and none of the
    # old TensorBoard files is left for TensorBoard to draw beside the new one
    with open(logdir / "progress.csv", newline="") as f:
        assert [int(float(row["time/updates"])) for row in csv.DictReader(f)] == [4]
    assert old_events and not old_events & set(logdir.glob("events.out.tfevents*"))


def test_collect_refuses_to_append_another_image_size_or_task(tmp_path, capsys):
    out = tmp_path / "data"
    assert main(["collect", "--env", ENV, "--steps", "20", "--out", str(out), "--image-size", "32"]) == 0
    capsys.readouterr()
    assert main(["collect", "--env", ENV, "--steps", "20", "--out", str(out), "--image-size", "64"]) == 2
    assert "holds 32 px episodes" in capsys.readouterr().err
    assert main(["collect", "--env", "thick/PinPadThree-v0", "--steps", "20", "--out", str(out),
                 "--image-size", "32"]) == 2
    assert "holds episodes of thick/Corridor-v0" in capsys.readouterr().err
    assert json.loads((out / "dataset.json").read_text())["image_size"] == 32


# ---- bad input at the API ------------------------------------------------------------------
@pytest.fixture(scope="module")
def small_agent():
    import thick_agents

    return thick_agents.ThickDreamer(ENV, seed=0, **SMALL)


@pytest.mark.parametrize("obs, words", [
    (np.full((1, 32, 32, 3), 0.5, np.float32), "float32 in [0.5, 0.5] (scale floats in [0, 1] by 255"),
    (np.full((1, 32, 32, 3), np.nan, np.float32), "NaN"),
    (np.full((1, 32, 32, 3), 300, np.int64), "int64 in [300, 300]"),
])
def test_predict_refuses_observations_of_the_wrong_dtype_or_range(small_agent, obs, words):
    with pytest.raises(ValueError, match="must be uint8 images") as info:
        small_agent.predict(obs)
    assert words in str(info.value)
    assert small_agent.predict(np.full((1, 32, 32, 3), 9, np.int64))[0].shape == (1,)  # integers in range: fine


def test_eval_refuses_an_env_with_another_action_space(small_agent, tmp_path, capsys):
    from thick_agents.evaluate import evaluate_agent

    with pytest.raises(ValueError, match=r"action space Discrete\(6\) differs from the agent's Discrete\(2\)"):
        evaluate_agent(small_agent, "thick/KeyRoom-Fixed-S5-v0", episodes=1)
    small_agent.save(tmp_path / "agent.zip")
    assert main(["eval", "--model", str(tmp_path / "agent.zip"), "--env", "thick/KeyRoom-Fixed-S5-v0"]) == 2
    assert capsys.readouterr().err.count("\n") == 1


class _Payload:
    def __reduce__(self):
        return (os.system, ("touch PWNED",))


def test_a_pickle_payload_in_an_agent_zip_is_refused_in_one_line(small_agent, tmp_path, capsys, monkeypatch):
    good = tmp_path / "agent.zip"
    small_agent.save(good)
    bad = tmp_path / "bad.zip"
    with zipfile.ZipFile(good) as src, zipfile.ZipFile(bad, "w") as dst:
        for item in src.namelist():
            if item == "policy.pth":
                buffer = io.BytesIO()
                torch.save({"weights": _Payload()}, buffer)
                dst.writestr(item, buffer.getvalue())
            else:
                dst.writestr(item, src.read(item))
    monkeypatch.chdir(tmp_path)               # restored after the test (later tests read files by relative path)
    assert main(["eval", "--model", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "refused to load: it holds pickled Python objects" in err
    assert "weights_only" not in err and not (tmp_path / "PWNED").exists()


def test_viz_contexts_accepts_the_agent_zip_that_thick_train_writes(small_agent, tmp_path, capsys):
    small_agent.save(tmp_path / "model.zip")
    png = tmp_path / "contexts.png"
    assert main(["viz", "contexts", "--model", str(tmp_path / "model.zip"), "--env", ENV, "--steps", "6",
                 "--out", str(png)]) == 0
    assert png.is_file() and "contexts figure" in capsys.readouterr().out
