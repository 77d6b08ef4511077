"""Plan2Explore and replays initialised from a dataset.

Hand-computed intrinsic rewards and ensemble loss on fixed small ensembles, a save/load round
trip, exploration against uniform random on a chain whose random walk drifts back to the start,
``thick train --dataset`` / ``load_replay_buffer`` for online agents (dataset episodes in the
replay and in the run's replay/, the dataset folder unchanged, resume keeps them) and a
resumable ``thick collect --explorer plan2explore``. Tiny models throughout.
"""
from __future__ import annotations

import hashlib
import json
from pathlib import Path
from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces

from thick_agents.behavior.disagreement import Disagreement, EnsembleMLP, disagreement

# a tiny model (seconds per hundred updates on CPU)
TINY = dict(image_size=32, cnn_depth=4, deter_dim=32, stoch_categoricals=4, stoch_classes=4, hidden_dim=32,
            head_layers=1, head_units=32, batch_size=8, seq_len=10, imag_horizon=8, actor_layers=1, actor_units=32,
            critic_layers=1, critic_units=32, disag_models=5, disag_layers=1, disag_units=32, prefill=100,
            train_every=4, predict_discount=False, lr=1e-3, actor_lr=1e-3, critic_lr=1e-3, disag_lr=1e-3)


def _cfg(**kw):
    from thick_agents.config import load_preset

    return load_preset("cpu-small", **{**TINY, **kw})


def _fixed_ensemble(weights, biases, cfg, feat_dim, action_dim):
    """A Disagreement whose K members are single linear maps y = x W_k + b_k (layers 0)."""
    rssm = SimpleNamespace(Z=weights.shape[-1], H=3, feat_dim=feat_dim)
    d = Disagreement(rssm, action_dim, cfg)
    with torch.no_grad():
        d.ensemble.weights[0].copy_(weights)
        d.ensemble.biases[0].copy_(biases[:, None])
    return d


# ----------------------------------------------------------------------------- the reward
@pytest.mark.parametrize("stat", ["std", "var"])
def test_intrinsic_reward_is_the_ensembles_disagreement(stat):
    """r̂_{t+1} = mean_d std_k (or var_k) of the members' predictions from [s_t, a_t]; r̂_0 = 0."""
    cfg = _cfg(disag_models=3, disag_layers=0, disag_stat=stat)
    # 3 members, input [feat (2), action (1)] -> 2 target dims
    W = torch.tensor([[[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]],
                      [[2.0, 0.0], [0.0, 0.0], [0.0, 1.0]],
                      [[0.0, 0.0], [0.0, 3.0], [1.0, 0.0]]])
    b = torch.tensor([[0.0, 0.0], [1.0, -1.0], [0.0, 2.0]])
    d = _fixed_ensemble(W, b, cfg, feat_dim=2, action_dim=1)
    feat = torch.tensor([[[1.0, 2.0], [0.0, 1.0], [5.0, 5.0]]])      # (N=1, H+1=3, F)
    action = torch.tensor([[[1.0], [0.0]]])                         # (N=1, H=2, A)
    reward = d.reward({"feat": feat, "action": action, "reward": torch.full((1, 3), 7.0)})
    # by hand: x_0 = [1, 2, 1] -> members [2, 3], [3, 0], [1, 8];  x_1 = [0, 1, 0] -> [0, 1], [1, -1], [0, 5]
    preds = {0: [[2, 3], [3, 0], [1, 8]], 1: [[0, 1], [1, -1], [0, 5]]}

    def spread(rows):
        rows = np.array(rows, float)
        v = ((rows - rows.mean(0)) ** 2).mean(0)               # population variance per dim
        return float((np.sqrt(v) if stat == "std" else v).mean())

    expected = [0.0, spread(preds[0]), spread(preds[1])]
    assert reward.shape == (1, 3)
    np.testing.assert_allclose(reward[0].detach().numpy(), expected, rtol=1e-5)
    # the default mixes no extrinsic reward; expl_extr_scale adds the reward head's r̂_t
    d.cfg = _cfg(disag_models=3, disag_layers=0, disag_stat=stat, expl_extr_scale=0.5, expl_intr_scale=2.0).plan2explore
    mixed = d.reward({"feat": feat, "action": action, "reward": torch.full((1, 3), 7.0)})
    np.testing.assert_allclose(mixed[0].detach().numpy(), [2 * e + 3.5 for e in expected], rtol=1e-5)


def test_reward_norm_divides_by_a_running_mean_magnitude_and_is_off_by_default():
    """The release's StreamNorm (expl_reward_norm = momentum m): mag <- m mag + (1 - m) mean|r|, r / mag."""
    d = _fixed_ensemble(torch.zeros(2, 1, 1), torch.zeros(2, 1), _cfg(disag_models=2, disag_layers=0), 1, 0)
    r = torch.tensor([[0.02, 0.04]])
    assert torch.equal(d.normalise(r), r) and d.reward_mag.item() == 1.0           # default m = 1: off
    d.cfg = _cfg(expl_reward_norm=0.5).plan2explore
    first = d.normalise(r)                                                       # mag = 0.5 + 0.5 * 0.03
    np.testing.assert_allclose(first.numpy(), [[0.02 / 0.515, 0.04 / 0.515]], rtol=1e-6)
    second = d.normalise(r)                                                      # mag = 0.5 * 0.515 + 0.015
    np.testing.assert_allclose(second.numpy(), [[0.02 / 0.2725, 0.04 / 0.2725]], rtol=1e-6)


def test_disagreement_of_agreeing_members_is_zero_and_log_option():
    preds = torch.ones(4, 6, 3) * torch.arange(3.0)                    # every member says the same
    assert torch.equal(disagreement(preds), torch.zeros(6))
    spread = torch.tensor([[0.0, 0.0], [2.0, 4.0]])[:, None, :]        # (K=2, N=1, D=2): std 1 and 2
    assert disagreement(spread, "std").item() == pytest.approx(1.5)
    assert disagreement(spread, "var").item() == pytest.approx(2.5)
    cfg = _cfg(disag_models=2, disag_layers=0, disag_log=True, disag_action_cond=False)
    W = torch.tensor([[[0.0, 0.0]], [[2.0, 4.0]]])                     # input feat (1) -> 2 dims
    d = _fixed_ensemble(W, torch.zeros(2, 2), cfg, feat_dim=1, action_dim=1)
    r = d.intrinsic(torch.tensor([[1.0]]), torch.zeros(1, 1))
    assert r.item() == pytest.approx(np.log(1.5))


def test_ensemble_members_are_independent_mlps():
    """The batched ensemble equals K separate MLPs with the same weights."""
    torch.manual_seed(0)
    ens = EnsembleMLP(3, 5, 4, layers=2, units=7, init="tf")
    x = torch.randn(2, 6, 5)
    out = ens(x)
    assert out.shape == (3, 2, 6, 4)
    for k in range(3):
        h = x
        for i, (w, b) in enumerate(zip(ens.weights, ens.biases)):
            h = h @ w[k] + b[k, 0]
            if i < 2:
                h = torch.nn.functional.elu(h)
        torch.testing.assert_close(out[k], h)


def test_ensemble_loss_pairs_state_and_action_with_the_next_target():
    """The predictors read [s_t, a_t] (a_t = the replay's action at t + 1) and regress z_{t+1};
    pairs across an episode start are left out."""
    cfg = _cfg(disag_models=2, disag_layers=0)
    rssm = SimpleNamespace(Z=2, H=1, feat_dim=3, features=lambda s: torch.cat([s["h"], s["z"].flatten(-2)], -1))
    d = Disagreement(rssm, 1, cfg)
    with torch.no_grad():
        d.ensemble.weights[0].zero_()
        d.ensemble.biases[0].zero_()
        d.ensemble.weights[0][1, 3, :] = 1.0     # member 1 predicts [a_t, a_t]; member 0 predicts [0, 0]
    z = torch.tensor([[[[1.0, 0.0]], [[0.0, 1.0]], [[1.0, 1.0]], [[2.0, 0.0]]]])  # (B=1, T=4, 1, 2)
    posts = {"h": torch.zeros(1, 4, 1), "z": z}
    actions = torch.tensor([[[0.0], [1.0], [2.0], [3.0]]])                      # actions[:, t] = a_{t-1}
    is_first = torch.tensor([[True, False, False, True]])                          # step 3 starts an episode
    loss = d.loss(rssm, posts, actions, is_first)
    # valid pairs t = 0, 1 (t = 2 -> 3 crosses the start): targets z_1 = [0, 1], z_2 = [1, 1];
    # a_0 = 1, a_1 = 2.  member 0: 0.5 (1) + 0.5 (2) ; member 1: 0.5 ((1-0)^2 + 0) + 0.5 ((2-1)^2 + (2-1)^2)
    expected = (0.5 * 1 + 0.5 * 2) / 2 + (0.5 * 1 + 0.5 * 2) / 2
    assert loss.item() == pytest.approx(expected)


# ------------------------------------------------------------------------- the agent
class DriftChain(gym.Env):
    """A chain of ``n`` cells drawn as a bright column on 32x32 pixels; the agent starts at
    cell 0; two of the three actions step left, one steps right, so uniform random actions drift
    back to the start, and only a directed explorer gets far. ``info["cell"]`` is the state."""

    def __init__(self, n: int = 16, horizon: int = 15):
        self.n, self.horizon = n, horizon
        self.observation_space = spaces.Box(0, 255, (32, 32, 3), np.uint8)
        self.action_space = spaces.Discrete(3)

    def _obs(self):
        img = np.zeros((32, 32, 3), np.uint8)
        img[:, 2 * self.pos:2 * self.pos + 2] = 255
        return img

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.pos, self.t = 0, 0
        return self._obs(), {"cell": 0}

    def step(self, action):
        self.pos = int(np.clip(self.pos + (1 if int(action) == 2 else -1), 0, self.n - 1))
        self.t += 1
        return self._obs(), 0.0, False, self.t >= self.horizon, {"cell": self.pos}


# the exploration test's agent: cheaper still, and an update every 2 env steps
EXPLORE = {**TINY, "batch_size": 4, "imag_horizon": 6, "train_every": 2}


def _p2e_cells(steps: int, seed: int) -> int:
    from stable_baselines3.common.callbacks import BaseCallback

    from thick_agents import Plan2Explore

    seen: set[int] = set()

    class Cells(BaseCallback):
        def _on_step(self) -> bool:
            seen.update(info["cell"] for info in self.locals["infos"])
            return True

    Plan2Explore(DriftChain(), preset="cpu-small", seed=seed, device="cpu", **EXPLORE).learn(steps, callback=Cells())
    return len(seen)


def _random_cells(steps: int, seed: int) -> int:
    env = DriftChain()
    env.action_space.seed(seed)
    env.reset(seed=seed)
    seen = set()
    for _ in range(steps):
        _, _, _, truncated, info = env.step(env.action_space.sample())
        seen.add(info["cell"])
        if truncated:
            env.reset()
    return len(seen)


def test_plan2explore_visits_more_states_than_uniform_random():
    """1000 env steps (100 random prefill, 450 updates): uniform random reaches 6-8 of the 16 cells,
    Plan2Explore all 16 on most seeds; about one seed in six stays near random with either value of
    the layer fields (docs/results/release-fidelity.md), so the test asks for a margin of 4 cells
    on the mean over four seeds and more cells than random on each."""
    steps, seeds = 1000, (0, 1, 2, 3)
    p2e = [_p2e_cells(steps, s) for s in seeds]
    rand = [_random_cells(steps, s) for s in seeds]
    assert np.mean(p2e) >= np.mean(rand) + 4 and all(p > r for p, r in zip(p2e, rand)), (p2e, rand)


def test_save_load_round_trip_keeps_the_ensemble(tmp_path):
    from thick_agents import Plan2Explore
    from thick_agents.registry import algo_class

    assert algo_class("plan2explore") is Plan2Explore
    agent = Plan2Explore("thick/Corridor-v0", preset="cpu-small", seed=0, device="cpu", **{**TINY, "prefill": 40})
    agent.learn(60)
    assert agent._n_updates > 0 and agent.disagreement.opt.state_dict()["state"]
    agent.save(tmp_path / "p2e.zip")
    loaded = Plan2Explore.load(tmp_path / "p2e.zip", device="cpu")
    for key, value in agent.disagreement.state_dict().items():
        assert torch.equal(value, loaded.disagreement.state_dict()[key]), key
    assert loaded.disagreement.opt.state_dict()["state"].keys() == agent.disagreement.opt.state_dict()["state"].keys()
    assert loaded.cfg.disag_models == TINY["disag_models"] and loaded.num_timesteps == 60
    obs = np.stack([gym.make("thick/Corridor-v0", image_size=32).reset(seed=0)[0]])
    a1, _ = agent.predict(obs, deterministic=True)
    a2, _ = loaded.predict(obs, deterministic=True)
    assert np.array_equal(a1, a2)
    with pytest.raises(ValueError, match="Plan2Explore"):
        from thick_agents import DreamerV2

        DreamerV2.load(tmp_path / "p2e.zip")


# ------------------------------------------------------------------ replay from a dataset
def _folder_digest(path: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(path.iterdir())}


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    from thick_agents.data.datasets import collect_dataset

    out = tmp_path_factory.mktemp("ds") / "corridor"
    collect_dataset("thick/Corridor-v0", 60, out, "sticky-random", image_size=32, seed=0, progress=False)
    return out


def test_load_replay_buffer_from_a_dataset_leaves_it_unchanged(dataset):
    from thick_agents import DreamerV2, ThickDreamer
    from thick_agents.data.replay import SequenceReplay
    from thick_agents.registry import algo_class

    before = _folder_digest(dataset)
    episodes = [e for e in SequenceReplay().load(dataset).all_episodes() if len(e["image"]) > 1]  # a lone reset frame is dropped
    transitions = sum(len(e["image"]) - 1 for e in episodes)
    for cls in (DreamerV2, ThickDreamer, algo_class("director")):
        agent = cls("thick/Corridor-v0", preset="cpu-small", seed=0, device="cpu", **{**TINY, "prefill": 50})
        agent.load_replay_buffer(dataset)
        assert agent.replay.directory is None                        # a dataset is never attached
        assert agent.replay.num_episodes == len(episodes) and agent.dataset_steps == transitions
        np.testing.assert_array_equal(agent.replay.episodes[0]["image"], episodes[0]["image"])
        if cls is not DreamerV2:      # the same inherited method; only DreamerV2 also learns (time)
            continue
        agent.learn(12)
        assert agent._n_updates > 0              # the dataset's transitions counted toward the prefill of 50
        assert agent.replay.num_episodes > len(episodes)              # new episodes join in memory ...
        assert _folder_digest(dataset) == before                      # ... and not in the dataset
    with pytest.raises(ValueError, match="Corridor"):
        DreamerV2("thick/PinPadThree-v0", preset="cpu-small", device="cpu", **TINY).load_replay_buffer(dataset)


def test_thick_train_dataset_initialises_the_run_replay_and_resumes(dataset, tmp_path):
    from thick_agents.cli import main
    from thick_agents.data.replay import SequenceReplay

    before = _folder_digest(dataset)
    n_data = SequenceReplay().load(dataset).num_episodes
    logdir = tmp_path / "run"
    sets = [x for k, v in {**TINY, "prefill": 50}.items() for x in ("--set", f"{k}={v}")]
    args = ["train", "--algo", "plan2explore", "--env", "thick/Corridor-v0", "--dataset", str(dataset),
            "--steps", "16", "--logdir", str(logdir), "--eval-every", "1000", "--eval-episodes", "1",
            "--checkpoint-every", "8", "--quiet", "--device", "cpu", *sets]
    assert main(args) == 0
    assert _folder_digest(dataset) == before
    run_replay = SequenceReplay().load(logdir / "replay")
    data = SequenceReplay().load(dataset).episodes
    assert run_replay.num_episodes > n_data                       # the dataset's episodes, then the run's
    for mine, theirs in zip(run_replay.episodes[:n_data], data):
        np.testing.assert_array_equal(mine["image"], theirs["image"])
    manifest = json.loads((logdir / "run.json").read_text())
    assert manifest["dataset"] == str(dataset) and manifest["checkpoint"]["step"] == 16
    resume = [a if a != "16" else "24" for a in args] + ["--resume"]
    assert main(resume) == 0
    from thick_agents.train import load_agent

    agent = load_agent(logdir / "model.zip", device="cpu")
    assert agent.num_timesteps == 24 and agent.dataset_steps == sum(len(e["image"]) - 1 for e in data)
    assert SequenceReplay().load(logdir / "replay").num_episodes >= run_replay.num_episodes
    assert _folder_digest(dataset) == before


def test_collect_with_plan2explore_writes_a_dataset_and_resumes_the_agent(tmp_path):
    from thick_agents.algorithms.plan2explore import Plan2ExploreExplorer
    from thick_agents.data.datasets import collect_dataset
    from thick_agents.data.replay import SequenceReplay

    out = tmp_path / "p2e"
    over = {k: v for k, v in TINY.items() if k != "image_size"} | {"prefill": 20}
    explorer = Plan2ExploreExplorer(overrides=over, device="cpu")
    r1 = collect_dataset("thick/Corridor-v0", 40, out, explorer, image_size=32, seed=0, progress=False)
    assert r1["explorer"] == "plan2explore" and r1["agent_steps"] == 40 and r1["agent_updates"] > 0
    assert (out / "explorer-agent.zip").is_file()
    first = SequenceReplay().load(out)
    assert sum(len(e["image"]) - 1 for e in first.all_episodes()) == 40   # every transition it saw, once
    r2 = collect_dataset("thick/Corridor-v0", 24, out, explorer, image_size=32, seed=0, progress=False)
    assert r2["agent_steps"] == 64 and r2["agent_updates"] > r1["agent_updates"]   # the agent continued
    again = SequenceReplay().load(out)
    assert sum(len(e["image"]) - 1 for e in again.all_episodes()) == 64
    meta = json.loads((out / "dataset.json").read_text())
    finished = sum(len(e["image"]) - 1 for e in again.episodes)      # as the other explorers count them
    assert meta["env_id"] == "thick/Corridor-v0" and meta["steps"] == finished and meta["image_size"] == 32


def test_coverage_counts_of_the_readme_table():
    """The coverage benchmark's counts on a hand-made stream of steps."""
    from thick_agents.benchmarks.coverage_bench import Coverage

    cov = Coverage()
    for reward, info, done in [(0.0, {"sequence": (1,)}, False), (0.0, {"sequence": (1,)}, False),
                               (0.0, {"sequence": (1, 2)}, False), (10.0, {"sequence": (1, 2, 3)}, True),
                               (0.0, {"sequence": (2,)}, False)]:
        cov(reward, info, done)
    assert (cov.presses, cov.rewarded, cov.steps) == (4, 1, 5)       # (1), (1,2), (1,2,3), then (2) after the reset
    push = Coverage()
    for d in (0.300, 0.305, 0.32, 0.28):
        push(0.0, {"distance": d, "initial_distance": 0.3}, False)
    assert push.moved == 2
    door = Coverage()
    for angle in (0.0, 0.4, 0.2):
        door(angle, {"door_angle": angle}, False)
    assert door.max_angle == 0.4 and door.rewarded == 2
    assert set(door.row("thick/Door-v0", "x", 1.0)) >= {"max_door_angle", "rewarded_steps"}
    # an agent step with action repeat may hold two presses; env steps = agent steps x R
    rep = Coverage()
    for info in ({"sequence": ()}, {"sequence": (1, 2)}, {"sequence": (1, 2, 3)}):
        rep(0.0, info, False)
    assert rep.presses == 3 and rep.row("thick/PinPadThree-v0", "x", 1.0, action_repeat=4)["steps"] == 12
    # ActionRepeat's outer steps: each inner step counted, the last with the outer info and done
    sub = Coverage()
    sub(0.5, {"door_angle": 0.2, "substeps": [(0.0, {"door_angle": 0.0}), (0.3, {"door_angle": 0.3}),
                                              (0.2, {"door_angle": 0.2})]}, True)
    assert (sub.steps, sub.rewarded, sub.max_angle) == (3, 2, 0.3)
    assert sub.row("thick/Door-v0", "x", 1.0, action_repeat=3)["steps"] == 3


def test_thick_bench_coverage_runs_both_explorers_for_the_same_steps(capsys):
    """`thick bench coverage`: one row per (task, explorer), each over exactly --steps env steps
    (40 steps stay inside Plan2Explore's random prefill, so this checks the wiring, not learning)."""
    from thick_agents.benchmarks.coverage_bench import bench
    from thick_agents.cli import main

    assert main(["bench", "coverage", "--env", "thick/PinPadThree-v0", "--steps", "40", "--seed", "1",
                 "--device", "cpu", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert (result["benchmark"], result["steps"], result["seed"]) == ("coverage", 40, 1)
    assert [r["explorer"] for r in result["rows"]] == ["sticky-random", "uniform-random", "plan2explore"]
    assert {r["task"] for r in result["rows"]} == {"thick/PinPadThree-v0"}
    for row in result["rows"]:
        assert row["steps"] == 40 and "puck_moved_steps" not in row
    repeated = bench(["thick/PinPadThree-v0"], 40, seed=1, action_repeat=4)
    assert [r["explorer"] for r in repeated["rows"]] == ["sticky-random", "uniform-random", "uniform-random-repeat",
                                                        "plan2explore"]
    assert [r["steps"] for r in repeated["rows"]] == [40] * 4
    assert [r.get("action_repeat", 1) for r in repeated["rows"]] == [1, 1, 4, 4]
    assert repeated["rows"][:2] == [{**r, "seconds": repeated["rows"][i]["seconds"]} for i, r in enumerate(result["rows"][:2])]
    # a Sawyer task acts every R of its env steps through ActionRepeat; its rows still count env
    # steps, and inside the prefill Plan2Explore's repeated random actions are the ablation row's
    door = bench(["thick/Door-v0"], 40, seed=1, action_repeat=5)
    assert [r["steps"] for r in door["rows"]] == [40] * 4
    ablation, p2e = door["rows"][2:]
    assert (ablation["rewarded_steps"], ablation["max_door_angle"]) == (p2e["rewarded_steps"], p2e["max_door_angle"])
    # the random explorers' presses, counted here from the same explorer and seed: each step on which
    # the env's pad sequence grows by one (it restarts empty with each episode)
    from thick_agents.data.datasets import StickyRandomPolicy

    for row, repeat in zip(result["rows"][:2], (0.8, 0.0)):
        env = gym.make("thick/PinPadThree-v0", image_size=32)
        policy, presses, before = StickyRandomPolicy(repeat, 1), 0, 0
        env.action_space.seed(1)
        obs, _ = env.reset(seed=1)
        for _ in range(40):
            obs, _, terminated, truncated, info = env.step(policy(obs, env))
            presses += len(info["sequence"]) == before + 1
            before = 0 if terminated or truncated else len(info["sequence"])
            if terminated or truncated:
                obs, _ = env.reset()
        assert row["pad_presses"] == presses, (row, presses)


def test_collect_dataset_takes_a_policy_object_and_refuses_the_learning_explorer_by_name(tmp_path):
    """The data layer takes an explorer object: a policy ``(obs, env) -> action`` collects like the
    named ones (its name recorded); Plan2Explore, which learns, is an object too, not a name there."""
    from thick_agents.data.datasets import collect_dataset
    from thick_agents.data.replay import SequenceReplay

    def always_left(obs, env):
        return 0

    r = collect_dataset("thick/Corridor-v0", 12, tmp_path / "left", always_left, image_size=32, progress=False)
    assert r["explorer"] == "always_left" == json.loads((tmp_path / "left" / "dataset.json").read_text())["explorer"]
    episodes = SequenceReplay().load(tmp_path / "left").all_episodes()
    assert all((e["action"][1:, 0] == 1).all() for e in episodes)     # one-hot action 0 at every step
    with pytest.raises(ValueError, match="Plan2ExploreExplorer"):
        collect_dataset("thick/Corridor-v0", 12, tmp_path / "p2e", "plan2explore", image_size=32, progress=False)


def test_plan2explore_with_action_repeat_writes_every_env_step_and_resumes(tmp_path):
    """Acting every 4 env steps: its own replay holds 4-step transitions (out/.agent-replay), the
    dataset one transition per env step, each action held for 4 steps (fewer where an episode ends)."""
    from thick_agents.algorithms.plan2explore import Plan2ExploreExplorer
    from thick_agents.data.datasets import collect_dataset
    from thick_agents.data.replay import SequenceReplay

    out = tmp_path / "p2e"
    over = {k: v for k, v in TINY.items() if k != "image_size"} | {"prefill": 6}
    explorer = Plan2ExploreExplorer(overrides=over, device="cpu", action_repeat=4)
    r1 = collect_dataset("thick/Corridor-v0", 40, out, explorer, image_size=32, seed=0, progress=False)
    assert r1["agent_steps"] == 10 and r1["action_repeat"] == 4
    data = SequenceReplay().load(out).all_episodes()
    own = SequenceReplay().load(out / ".agent-replay").all_episodes()
    assert sum(len(e["image"]) - 1 for e in own) == 10
    n_data = sum(len(e["image"]) - 1 for e in data)
    assert 10 < n_data <= 40
    for ep, mine in zip(data, own):                       # episode by episode, the same start frame
        np.testing.assert_array_equal(ep["image"][0], mine["image"][0])
        actions = ep["action"][1:].argmax(-1)
        blocks = [actions[i:i + 4] for i in range(0, len(actions), 4)]
        assert all((b == b[0]).all() for b in blocks)
        np.testing.assert_array_equal([b[0] for b in blocks], mine["action"][1:].argmax(-1))
    assert json.loads((out / "dataset.json").read_text())["steps"] == sum(len(e["image"]) - 1 for e in
                                                                           SequenceReplay().load(out).episodes)
    r2 = collect_dataset("thick/Corridor-v0", 24, out, explorer, image_size=32, seed=0, progress=False)
    assert r2["agent_steps"] == 16 and r2["agent_updates"] > r1["agent_updates"]
    assert sum(len(e["image"]) - 1 for e in SequenceReplay().load(out / ".agent-replay").all_episodes()) == 16
    assert sum(len(e["image"]) - 1 for e in SequenceReplay().load(out).all_episodes()) > n_data
    with pytest.raises(ValueError, match="npz datasets only"):
        collect_dataset("thick/Corridor-v0", 8, tmp_path / "m", explorer, image_size=32, format="minari")
    with pytest.raises(ValueError, match="action_repeat must be an integer"):
        Plan2ExploreExplorer(action_repeat=0)


def test_thick_collect_refuses_an_action_repeat_for_a_fixed_policy(tmp_path, capsys):
    from thick_agents.cli import main

    assert main(["collect", "--env", "thick/Corridor-v0", "--steps", "4", "--out", str(tmp_path / "d"),
                 "--action-repeat", "2"]) == 2
    assert "plan2explore explorer's setting" in capsys.readouterr().err and not (tmp_path / "d").exists()
