"""A PPO run of ``thick bench horizon`` stopped half-way goes on from its last checkpoint: the
same env-step count, one learning curve without gaps or repeats, the seconds of both processes."""
import json

import pytest

from thick_agents.benchmarks import horizon_bench
from thick_agents.sb3 import ppo_checkpoint

ENV = "thick/KeyCorridor-L2-v0"


def _cell(logdir, steps=512):
    return {"env": ENV, "algo": "ppo", "seed": 0, "steps": steps, "logdir": str(logdir), "dataset": None,
            "preset": "cpu-small", "overrides": {}, "eval_every": 128, "eval_episodes": 1, "episodes": 1,
            "device": "cpu", "threads": 1}


def test_a_stopped_ppo_run_resumes_from_its_checkpoint(tmp_path, monkeypatch):
    logdir = tmp_path / "ppo" / "seed0"
    save = ppo_checkpoint.Checkpoint.save

    def save_then_stop(self):
        save(self)
        if self.num_timesteps == 256:
            raise KeyboardInterrupt      # as Ctrl-C or a killed job would, right after the 2nd checkpoint

    monkeypatch.setattr(ppo_checkpoint.Checkpoint, "save", save_then_stop)
    with pytest.raises(KeyboardInterrupt):
        horizon_bench.run_cell(_cell(logdir))
    assert not (logdir / "model.zip").exists() and not (logdir / "cell.json").exists()
    info = ppo_checkpoint.checkpoint_info(logdir)
    assert info["num_timesteps"] == 256 and info["seconds"] > 0
    assert horizon_bench.read_curve(logdir)["env_steps"] == [128, 256]

    monkeypatch.setattr(ppo_checkpoint.Checkpoint, "save", save)
    made = []
    init = ppo_checkpoint.Checkpoint.__init__

    def remember(self, *args, **kwargs):
        init(self, *args, **kwargs)
        made.append(self)

    monkeypatch.setattr(ppo_checkpoint.Checkpoint, "__init__", remember)
    row = horizon_bench.run_cell(_cell(logdir))
    assert made[0].n_calls == 256                      # the second process stepped only the rest
    assert row["env_steps"] == 512
    assert row["curve"]["env_steps"] == [128, 256, 384, 512]
    assert row["train_s"] >= info["seconds"]           # the first process' seconds are counted
    assert (logdir / "model.zip").is_file()
    assert ppo_checkpoint.checkpoint_info(logdir) is None and not list(logdir.glob("ppo_checkpoint*"))
    assert json.loads((logdir / "cell.json").read_text())["env_steps"] == 512


def test_a_damaged_checkpoint_says_what_to_delete(tmp_path):
    (tmp_path / ppo_checkpoint.CHECKPOINT).write_bytes(b"not a zip")
    (tmp_path / ppo_checkpoint.CHECKPOINT_INFO).write_text(json.dumps({"num_timesteps": 128, "seconds": 1.0}))
    from stable_baselines3 import PPO

    with pytest.raises(ValueError, match="not a readable SB3 checkpoint.*delete it"):
        ppo_checkpoint.resume(PPO, tmp_path, None, 0)
    (tmp_path / ppo_checkpoint.CHECKPOINT_INFO).write_text("{")
    with pytest.raises(ValueError, match="unreadable.*delete it"):
        ppo_checkpoint.checkpoint_info(tmp_path)


def test_half_a_checkpoint_is_none(tmp_path):
    """A stop between the model's write and its record's leaves no checkpoint to resume from."""
    (tmp_path / ppo_checkpoint.CHECKPOINT).write_bytes(b"PK")
    assert ppo_checkpoint.checkpoint_info(tmp_path) is None
    with pytest.raises(ValueError, match="positive"):
        ppo_checkpoint.Checkpoint(tmp_path, 0)


def test_a_run_stopped_while_being_scored_is_scored_without_training_again(tmp_path, monkeypatch):
    from stable_baselines3 import PPO

    logdir = tmp_path / "ppo" / "seed0"
    evaluate = horizon_bench.sampled_score

    def stop(*args, **kwargs):
        raise KeyboardInterrupt              # killed after model.zip and train_seconds.json, before cell.json

    monkeypatch.setattr(horizon_bench, "sampled_score", stop)
    with pytest.raises(KeyboardInterrupt):
        horizon_bench.run_cell(_cell(logdir, steps=256))
    assert (logdir / "model.zip").is_file() and not (logdir / "cell.json").exists()
    seconds = json.loads((logdir / "train_seconds.json").read_text())["seconds"]

    monkeypatch.setattr(horizon_bench, "sampled_score", evaluate)
    monkeypatch.setattr(PPO, "learn", lambda *a, **k: pytest.fail("a trained run was trained again"))
    row = horizon_bench.run_cell(_cell(logdir, steps=256))
    assert row["env_steps"] == 256 and row["train_s"] == pytest.approx(seconds, abs=0.1)
    assert row["curve"]["env_steps"] == [128, 256] and (logdir / "cell.json").is_file()
