"""``thick collect --format minari``: a Minari dataset that Minari itself accepts, that gives
back the ``thick/*`` env, whose episodes equal the collected ones, that the offline trainers
read like an npz dataset, and that refuses another task or image size.

Minari 0.5 ships no public checker: its own checks live in its test suite (``tests/common.py``:
``check_data_integrity``, ``check_env_recovery``, ``check_load_and_delete_dataset``). The
checks below are those, restated on the public API: ``list_local_datasets`` (which warns about
a misconfigured dataset: warnings are errors here), ``load_dataset``, the storage totals,
space membership of every observation and action, per-episode lengths, env recovery.
"""
import json
import sys
import warnings

import gymnasium as gym
import minari  # the minari extra is part of [test]
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.utils.env_checker import data_equivalence

import thick_envs  # noqa: F401
from thick_agents.cli import main
from thick_agents.data.collect import collect
from thick_agents.data.datasets import StickyRandomPolicy, dataset_format, open_dataset, read_metadata
from thick_agents.data.minari_format import (dataset_id_for, datasets_root, find_minari_data, minari_to_replay,
                                             require_minari)

ENV, SIZE, STEPS = "thick/Corridor-v0", 32, 200
DATASET_ID = "thick/Corridor/sticky-random-v0"
TINY = ["--set", "cnn_depth=8", "--set", "deter_dim=32", "--set", "hidden_dim=32", "--set", "stoch_categoricals=4",
        "--set", "stoch_classes=4", "--set", "context_dim=2", "--set", "head_units=32", "--set", "head_layers=1",
        "--set", "hl_f_units=32", "--set", "hl_ap_units=32", "--set", "batch_size=4", "--set", "seq_len=8"]


@pytest.fixture(scope="module")
def minari_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("corridor_minari")
    assert main(["collect", "--env", ENV, "--steps", str(STEPS), "--out", str(out), "--image-size", str(SIZE),
                 "--format", "minari"]) == 0
    return out


def _collected_again():
    """The same collection in memory (same explorer, seeds): what the dataset must hold."""
    env = gym.make(ENV, image_size=SIZE)
    replay = collect(env, STEPS, policy=StickyRandomPolicy(0.8, seed=0), seed=0)
    env.close()
    return replay.all_episodes()   # finished episodes, then the unfinished one


def test_dataset_id_follows_minari_naming():
    assert dataset_id_for(ENV, "sticky-random") == DATASET_ID
    assert dataset_id_for("thick/KeyRoom-Fixed-S5-v0", "scripted") == "thick/KeyRoom-Fixed-S5/scripted-v0"
    from minari.dataset.minari_dataset import parse_dataset_id

    assert parse_dataset_id(DATASET_ID) == ("thick/Corridor", "sticky-random", 0)


def test_minari_own_checks_pass(minari_dir):
    with datasets_root(minari_dir), warnings.catch_warnings():
        warnings.simplefilter("error")                         # "Misconfigured dataset" is a warning
        local = minari.list_local_datasets()
        assert list(local) == [DATASET_ID]
        dataset = minari.load_dataset(DATASET_ID)
    assert dataset.spec.dataset_id == DATASET_ID
    storage = dataset.storage
    episodes = list(dataset.iterate_episodes())
    assert storage.total_episodes == len(episodes) == dataset.total_episodes
    assert sum(len(e) for e in episodes) == storage.total_steps == STEPS   # every step, the last episode truncated
    obs_space, act_space = storage.metadata["observation_space"], storage.metadata["action_space"]
    assert obs_space == spaces.Box(0, 255, (SIZE, SIZE, 3), np.uint8) and act_space == spaces.Discrete(2)
    assert storage.metadata["jpeg_encoding"] is False            # lossless pixels
    for ep in episodes:
        T = len(ep)
        assert len(ep.observations) == T + 1 and len(ep.actions) == T
        assert len(ep.rewards) == len(ep.terminations) == len(ep.truncations) == T
        assert all(obs_space.contains(o) for o in ep.observations)
        assert all(act_space.contains(a) for a in ep.actions)
        ends = ep.terminations | ep.truncations                    # exactly the last step ends the episode
        assert ends[-1] and not ends[:-1].any() and not (ep.terminations & ep.truncations).any()
        assert set(ep.infos) == {"success"} and ep.infos["success"].shape == (T + 1,)
        assert not ep.infos["success"][0]                          # the reset's info
        np.testing.assert_array_equal(ep.infos["success"][1:], ep.rewards == 1.0)   # corridor: reward = success


def test_recover_environment_gives_the_thick_env(minari_dir):
    dataset = minari.MinariDataset(str(find_minari_data(minari_dir)))
    env, original = dataset.recover_environment(), gym.make(ENV, image_size=SIZE)
    assert env.spec == original.spec and env.spec.id == ENV and env.spec.kwargs["image_size"] == SIZE
    assert data_equivalence(env.observation_space, original.observation_space)
    assert data_equivalence(env.action_space, original.action_space)
    assert data_equivalence(dataset.spec.observation_space, original.observation_space)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (SIZE, SIZE, 3) and obs.dtype == np.uint8
    env.close(), original.close()


def test_episodes_read_back_equal_the_collected_ones(minari_dir):
    collected = _collected_again()
    expected = [e for e in collected if len(e["image"]) > 1]   # a lone reset frame (no step) is no Minari episode
    assert len(collected) - len(expected) <= 1
    replay = open_dataset(minari_dir, seq_len=8)
    got = replay.all_episodes()
    assert len(got) == len(expected) > 20
    for e, g in zip(expected, got):
        for key in ("image", "action", "reward", "is_first", "is_terminal"):
            np.testing.assert_array_equal(g[key], e[key], err_msg=key)
    # one-hot actions, zeros on the first frame, the Minari action at the hot index
    dataset = minari.MinariDataset(str(find_minari_data(minari_dir)))
    for g, ep in zip(got, dataset.iterate_episodes()):
        assert (g["action"][0] == 0).all()
        np.testing.assert_array_equal(g["action"][1:].sum(1), 1.0)
        np.testing.assert_array_equal(g["action"][1:].argmax(1), ep.actions)


def test_detection_and_metadata(minari_dir, tmp_path):
    data = minari_dir / "thick" / "Corridor" / "sticky-random-v0" / "data"
    for path in (minari_dir, data.parent, data):                # root, dataset folder, data folder
        assert dataset_format(path) == "minari" and find_minari_data(path) == data
    meta = read_metadata(minari_dir)
    assert meta["env_id"] == ENV and meta["image_size"] == SIZE and meta["dataset_id"] == DATASET_ID
    assert dataset_format(tmp_path) == "npz"                    # empty folder: the npz reader's messages
    with pytest.raises(FileNotFoundError):
        open_dataset(tmp_path / "missing")


def test_learn_offline_and_thick_train_read_it(minari_dir, tmp_path):
    from thick_agents import PlaNet

    agent = PlaNet(ENV, preset="cpu-small", seed=0, verbose=0, batch_size=4, seq_len=8, cnn_depth=8, deter_dim=32,
                   hidden_dim=32, stoch_categoricals=4, stoch_classes=4, head_units=32, head_layers=1)
    agent.learn_offline(str(minari_dir), 2)
    assert agent._n_updates == 2 and agent.replay.num_steps - agent.replay.num_episodes == STEPS
    agent.load_replay_buffer(minari_dir)                           # read, never written into
    assert agent.replay.directory is None and len(agent.replay) - agent.replay.num_episodes == STEPS
    logdir = tmp_path / "planet"
    assert main(["train", "--algo", "planet", "--env", ENV, "--dataset", str(minari_dir), "--updates", "2",
                 "--logdir", str(logdir), "--quiet"] + TINY) == 0
    assert (logdir / "model.zip").is_file()


def test_another_task_or_image_size_is_refused(minari_dir, tmp_path, capsys):
    capsys.readouterr()
    assert main(["train", "--algo", "planet", "--env", "thick/Corridor-Long-v0", "--dataset", str(minari_dir),
                 "--updates", "2", "--logdir", str(tmp_path / "x"), "--quiet"] + TINY) == 2
    assert f"was collected on {ENV}, not thick/Corridor-Long-v0" in capsys.readouterr().err
    from thick_agents import PlaNet

    agent = PlaNet(ENV, preset="cpu-small", seed=0, verbose=0, image_size=64, cnn_depth=8, deter_dim=32, hidden_dim=32)
    with pytest.raises(ValueError, match=r"dataset images are \(32, 32\) but the model expects \(64, 64\)"):
        agent.learn_offline(str(minari_dir), 1)
    for extra, message in ((["--env", ENV, "--image-size", "64"], "holds 32 px episodes; collect with --image-size 32"),
                           (["--env", "thick/Corridor-Long-v0", "--image-size", "32"],
                            f"holds episodes of {ENV}, not thick/Corridor-Long-v0"),
                           (["--env", ENV, "--image-size", "32", "--format", "npz"], "holds a Minari dataset")):
        assert main(["collect", "--steps", "3", "--out", str(minari_dir), "--format", "minari"] + extra) == 2
        assert message in capsys.readouterr().err


def test_collecting_again_appends(tmp_path):
    out = tmp_path / "d"
    base = ["collect", "--env", ENV, "--out", str(out), "--image-size", str(SIZE), "--format", "minari", "--steps"]
    assert main(base + ["21"]) == 0
    first = [(e.observations.copy(), e.actions.copy()) for e in minari.MinariDataset(str(find_minari_data(out)))]
    assert main(base + ["10"]) == 0
    dataset = minari.MinariDataset(str(find_minari_data(out)))
    assert dataset.total_steps == 31                                 # 21 + 10 steps, nothing lost or doubled
    again = list(dataset.iterate_episodes())
    for (obs, act), ep in zip(first, again):                         # the old episodes come first, unchanged
        np.testing.assert_array_equal(ep.observations, obs)
        np.testing.assert_array_equal(ep.actions, act)
    info = json.loads((out / ".thick-episodes" / "collection.json").read_text())
    assert info["dataset_id"] == DATASET_ID and info["format"] == "minari" and info["image_size"] == SIZE


def test_box_actions_map_to_the_replay_range():
    box = spaces.Box(np.array([-2.0, 0.0], np.float32), np.array([2.0, 1.0], np.float32))
    ep = minari_to_replay(np.zeros((3, 4, 4, 3), np.uint8), np.array([[1.0, 0.0], [-2.0, 0.75]], np.float32),
                          np.array([0.5, -1.0]), np.array([False, True]), box)
    np.testing.assert_allclose(ep["action"], [[0, 0], [0.5, -1.0], [-1.0, 0.5]])   # 2 (a - low) / (high - low) - 1
    np.testing.assert_allclose(ep["reward"], [0, 0.5, -1.0])
    np.testing.assert_array_equal(ep["is_terminal"], [False, False, True])
    np.testing.assert_array_equal(ep["is_first"], [True, False, False])


def test_missing_minari_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "minari", None)
    with pytest.raises(ImportError, match=r"thick-toolkit\[minari\]"):
        require_minari()


def test_ctrl_c_keeps_every_step_and_a_rerun_appends(tmp_path, monkeypatch):
    """Ctrl-C mid-episode: the Minari dataset holds every step taken, the cut episode truncated;
    the same command again continues after it."""
    import thick_agents.data.datasets as datasets

    calls = {"n": 0}

    def interrupting_explorer(*args, **kwargs):
        def policy(obs, env):
            calls["n"] += 1
            if calls["n"] == 38:                                    # the 38th action never happens
                raise KeyboardInterrupt
            return 1                                                # always right: 2-step episodes
        return policy

    monkeypatch.setattr(datasets, "make_explorer", interrupting_explorer)
    out = tmp_path / "cut"
    r = datasets.collect_dataset(ENV, 100, out, image_size=SIZE, format="minari", progress=False)
    assert r["interrupted"] and r["minari_steps"] == 37 and r["minari_episodes"] == 19   # 18 x 2 steps + 1
    last = list(minari.MinariDataset(str(find_minari_data(out))).iterate_episodes())[-1]
    assert len(last) == 1 and last.truncations[-1] and not last.terminations[-1]
    monkeypatch.undo()
    r = datasets.collect_dataset(ENV, 10, out, image_size=SIZE, format="minari", progress=False)
    dataset = minari.MinariDataset(str(find_minari_data(out)))
    assert not r["interrupted"] and dataset.total_steps == 47
    assert len(dataset[18]) == 1 and dataset[18].truncations[-1]    # the cut episode kept in its place


def test_plan2explore_collects_a_minari_dataset_and_resumes_its_agent(tmp_path, capsys):
    """`thick collect --explorer plan2explore --format minari`: the learning explorer's steps go into
    a Minari dataset like any explorer's; the same command again continues the agent (saved in the
    working copy) and appends, every step once."""
    out = tmp_path / "p2e"
    base = ["collect", "--env", ENV, "--out", str(out), "--image-size", str(SIZE), "--format", "minari",
            "--explorer", "plan2explore", "--device", "cpu", *TINY, "--set", "prefill=20", "--set", "disag_models=2",
            "--set", "disag_units=16", "--set", "actor_units=16", "--set", "critic_units=16", "--steps"]
    assert main(base + ["40"]) == 0
    work = out / ".thick-episodes"
    assert (work / "explorer-agent.zip").is_file() and not (out / "dataset.json").exists()
    first = json.loads((work / "collection.json").read_text())
    assert first["explorer"] == "plan2explore" and first["agent_steps"] == 40 and first["agent_updates"] > 0
    dataset = minari.MinariDataset(str(find_minari_data(out)))
    assert dataset.total_steps == 40 and dataset_id_for(ENV, "plan2explore") == first["dataset_id"]
    assert main(base + ["24"]) == 0
    again = json.loads((work / "collection.json").read_text())
    assert again["agent_steps"] == 64 and again["agent_updates"] > first["agent_updates"]   # the agent continued
    assert minari.MinariDataset(str(find_minari_data(out))).total_steps == 64               # nothing lost or doubled
    assert "Minari" in capsys.readouterr().out
