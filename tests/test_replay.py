"""Sequence replay: windows across episode boundaries, prioritised ends, capacity, disk."""
import numpy as np
import pytest

from thick_agents.data.replay import SequenceReplay, load_episode


def make_episode(length, start_value=0, terminal=True, size=4):
    """An episode whose reward is a running counter, so windows can be checked for order."""
    image = np.zeros((length, size, size, 3), np.uint8)
    image[:, 0, 0, 0] = np.arange(length) % 256
    return {
        "image": image,
        "action": np.eye(3, dtype=np.float32)[np.arange(length) % 3],
        "reward": np.arange(start_value, start_value + length, dtype=np.float32),
        "is_first": np.arange(length) == 0,
        "is_terminal": (np.arange(length) == length - 1) & terminal,
    }


def test_batch_shapes_and_dtypes():
    replay = SequenceReplay(seq_len=50, batch_size=16, seed=0)
    replay.add_episode(make_episode(120))
    batch = replay.sample()
    assert batch["image"].shape == (16, 50, 4, 4, 3) and batch["image"].dtype == np.uint8
    assert batch["action"].shape == (16, 50, 3) and batch["action"].dtype == np.float32
    for key in ("reward", "is_first", "is_terminal"):
        assert batch[key].shape == (16, 50)
    assert batch["is_first"].dtype == bool


def test_windows_are_contiguous_and_cross_episode_boundaries_with_is_first():
    replay = SequenceReplay(seq_len=30, batch_size=64, seed=1)
    replay.add_episode(make_episode(10, start_value=0))
    replay.add_episode(make_episode(10, start_value=1000))
    batch = replay.sample()
    for rewards, firsts in zip(batch["reward"], batch["is_first"]):
        steps = np.diff(rewards)
        # inside an episode the counter advances by one; it jumps only where is_first is set
        assert np.all((steps == 1) | firsts[1:])
        assert firsts[1:].sum() >= 2  # 30 steps of 10-step episodes cross at least twice
        np.testing.assert_array_equal(firsts, np.isin(rewards, [0, 1000]))


def test_prioritize_ends_samples_the_last_steps_more_often():
    def starts(prioritize):
        replay = SequenceReplay(seq_len=10, batch_size=4000, prioritize_ends=prioritize, seed=2)
        replay.add_episode(make_episode(200))
        return replay.sample()["reward"][:, 0]                  # make_episode's reward t marks step t

    # uniform starts: any of the 200 steps (windows cross into the next episode), 1/200 at 190;
    # DreamerV2's and the release's min(randint(200 - 10 + 1 + 10), 190) clips the top 11 of 201
    # draws onto start 190, the window that ends with the episode, and never crosses it
    uniform, prioritised = starts(False), starts(True)
    assert abs((uniform == 190).mean() - 1 / 200) < 0.004 and uniform.max() > 190
    assert abs((prioritised == 190).mean() - 11 / 201) < 0.012
    assert prioritised.max() == 190 and abs((prioritised == 0).mean() - 1 / 201) < 0.004


def test_capacity_drops_the_oldest_episodes():
    replay = SequenceReplay(capacity=25, seq_len=5, seed=0)
    for i in range(4):
        replay.add_episode(make_episode(10, start_value=100 * i))
    assert replay.num_steps <= 25 and replay.num_episodes == 2
    assert replay.episodes[0]["reward"][0] == 200  # episodes 0 and 1 are gone


def test_streaming_steps_from_two_workers():
    replay = SequenceReplay(seq_len=4, seed=0)
    eps = [make_episode(6, 0), make_episode(6, 100)]
    for t in range(6):
        for w, ep in enumerate(eps):
            replay.add_step({k: v[t] for k, v in ep.items()}, worker=w, last=(t == 5))
    assert replay.num_episodes == 2
    np.testing.assert_array_equal(replay.episodes[0]["reward"], eps[0]["reward"])
    np.testing.assert_array_equal(replay.episodes[1]["reward"], eps[1]["reward"])


def test_unfinished_episodes_can_be_sampled_and_survive_save_and_load(tmp_path):
    replay = SequenceReplay(seq_len=3, seed=0)
    ep = make_episode(8, terminal=False)
    for t in range(5):
        replay.add_step({k: v[t] for k, v in ep.items()})
    assert replay.num_episodes == 0 and len(replay) == 5
    assert replay.sample(2)["reward"].shape == (2, 3)
    replay.save(tmp_path)
    resumed = SequenceReplay.from_directory(tmp_path, seq_len=3)
    for t in range(5, 8):
        resumed.add_step({k: v[t] for k, v in ep.items()}, last=(t == 7))
    np.testing.assert_array_equal(resumed.episodes[0]["reward"], ep["reward"])


def test_save_load_round_trip_and_incremental_saving(tmp_path):
    replay = SequenceReplay(seq_len=8, seed=3)
    replay.add_episode(make_episode(20))
    replay.save(tmp_path)
    replay.add_episode(make_episode(15, start_value=50))
    replay.save(tmp_path)  # writes only the new episode
    assert sorted(p.name for p in tmp_path.glob("*.npz")) == ["0000000-20.npz", "0000001-15.npz"]
    loaded = SequenceReplay.from_directory(tmp_path, seq_len=8, seed=3)
    for original, restored in zip(replay.episodes, loaded.episodes):
        for key in original:
            np.testing.assert_array_equal(original[key], restored[key])
    again = SequenceReplay.from_directory(tmp_path, seq_len=8, seed=3)
    np.testing.assert_array_equal(loaded.sample()["image"], again.sample()["image"])  # same seed, same batch
    loaded.add_episode(make_episode(5))
    loaded.save(tmp_path)  # resumed numbering, nothing overwritten
    assert sorted(p.name for p in tmp_path.glob("*.npz"))[-1] == "0000002-5.npz"
    assert len(list(tmp_path.glob("*.npz"))) == 3


def test_corrupt_or_foreign_files_give_clear_errors(tmp_path):
    bad = tmp_path / "0000000-10.npz"
    bad.write_bytes(b"not a zip at all")
    with pytest.raises(ValueError, match="not a readable episode file"):
        load_episode(bad)
    foreign = tmp_path / "foreign.npz"
    np.savez(foreign, obs=np.zeros(3))
    with pytest.raises(ValueError, match="missing key"):
        load_episode(foreign)
    with pytest.raises(FileNotFoundError, match="no replay"):
        SequenceReplay.from_directory(tmp_path / "nope")
    with pytest.raises(ValueError, match="empty"):
        SequenceReplay().sample()


def test_collect_follows_the_step_convention():
    import gymnasium as gym

    from thick_agents.data.collect import collect

    env = gym.make("thick/PinPadThree-v0", max_episode_steps=30)
    replay = collect(env, steps=70, seed=0)
    assert replay.num_episodes == 2 and len(replay) == 2 * 31 + 11
    ep = replay.episodes[0]
    assert ep["image"].shape == (31, 64, 64, 3)
    np.testing.assert_array_equal(ep["action"][0], np.zeros(5))  # no action before the first frame
    assert (ep["action"][1:].sum(axis=1) == 1).all()  # one-hot afterwards
    assert ep["is_first"][0] and not ep["is_first"][1:].any()
    assert not ep["is_terminal"].any()  # truncated, not terminated


def test_short_episodes_are_kept_and_their_last_step_is_sampled():
    """Episodes shorter than seq_len (a quickly solved task) stay in the replay and their
    terminal, rewarded step is drawn; the release's replay (minlen 50) would drop them."""
    replay = SequenceReplay(seq_len=50, batch_size=64, seed=3, prioritize_ends=True)
    for k in range(3):
        replay.add_episode(make_episode(200, start_value=10_000 * (k + 1), terminal=False))
    short = make_episode(7, start_value=0)
    replay.add_episode(short)
    assert replay.num_episodes == 4 and len(replay) == 607
    batch = replay.sample()
    hit = batch["is_terminal"] & (batch["reward"] == 6)    # the short episode's last step
    assert hit.any()
    t = np.argwhere(hit)
    b, i = t[0]
    np.testing.assert_array_equal(batch["reward"][b, i - 6 : i + 1] if i >= 6 else batch["reward"][b, : i + 1],
                                  np.arange(7, dtype=np.float32)[-min(i + 1, 7):])


def test_sample_by_step_weights_episodes_by_their_length():
    """A dataset-like replay: 9 short episodes (rewards 1000+) and one long one (rewards 0..89).
    By episode the long one starts 1 window in 10; by step 90 / (90 + 9 * 10) = 1 in 2."""
    shares = {}
    for by in ("episode", "step"):
        replay = SequenceReplay(seq_len=1, batch_size=4000, seed=0, sample_by=by)
        replay.add_episode(make_episode(90))
        for k in range(9):
            replay.add_episode(make_episode(10, start_value=1000 + 10 * k))
        shares[by] = float((replay.sample()["reward"] < 1000).mean())
    assert abs(shares["episode"] - 0.1) < 0.02 and abs(shares["step"] - 0.5) < 0.03, shares
    with pytest.raises(ValueError, match="sample_by must be one of episode, step"):
        SequenceReplay(sample_by="uniform")


def test_replay_sampling_reaches_the_agents_replay():
    from thick_agents.algorithms.dreamer import DreamerV2

    agent = DreamerV2("thick/Corridor-v0", seed=0, device="cpu", replay_sampling="step")
    assert agent.replay.sample_by == "step"
    assert DreamerV2("thick/Corridor-v0", seed=0, device="cpu").replay.sample_by == "episode"
