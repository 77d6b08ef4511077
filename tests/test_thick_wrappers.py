"""ThickFeatures / ThickSubgoals: a world model's filter (and subgoals) as observations for any SB3 agent.

A tiny randomly initialised cpu-small model and a toy image env (frames that depend on the
agent's cell, an episode that ends at a goal cell or a time limit) keep every test a few seconds.
"""
from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces
from stable_baselines3.common.vec_env import DummyVecEnv, VecFrameStack, VecNormalize

import thick_agents  # noqa: F401  (registers thick/*)
from thick_agents.config import load_preset
from thick_agents.sb3.wrappers import (ThickFeatures, ThickSubgoals, VecThickFeatures, VecThickSubgoals,
                                       record_world_model, wrap_like)
from thick_agents.world_model.thick_world_model import ThickWorldModel

SMALL = dict(gate_layers=0, context_dim=4, deter_dim=32, stoch_categoricals=4, stoch_classes=4, hidden_dim=32,
             cnn_depth=4, head_layers=1, head_units=32, hl_ap_layers=1, hl_ap_units=32, hl_f_layers=1,
             hl_f_units=32, mcts_simulations=4)


class Walk(gym.Env):
    """A 32x32 frame with a bright column at the agent's cell 0..7; LEFT / STAY / RIGHT; the goal
    cell 6 ends the episode with reward 1, else -0.01 a step; 12 steps truncate."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(self, size: int = 32, render_mode=None):
        self.size, self.render_mode = size, render_mode
        self.observation_space = spaces.Box(0, 255, (size, size, 3), np.uint8)
        self.action_space = spaces.Discrete(3)

    def _frame(self):
        frame = np.full((self.size, self.size, 3), 20, np.uint8)
        w = self.size // 8
        frame[:, self.x * w:(self.x + 1) * w] = (200, 120 + 10 * self.t % 100, 40)
        return frame

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x, self.t = int(self.np_random.integers(0, 4)), 0
        return self._frame(), {"start": self.x}

    def step(self, action):
        self.x = int(np.clip(self.x + int(action) - 1, 0, 7))
        self.t += 1
        goal = self.x == 6
        return self._frame(), (1.0 if goal else -0.01), goal, self.t >= 12 and not goal, \
            {"cell": self.x, "is_success": goal}

    def render(self):
        return self._frame()


@pytest.fixture(scope="module")
def wm():
    torch.manual_seed(0)
    return ThickWorldModel(load_preset("cpu-small", **SMALL), action_dim=3).eval()


@pytest.fixture(scope="module")
def flat_wm():
    torch.manual_seed(1)
    return ThickWorldModel(load_preset("cpu-small", **SMALL, use_context=False), action_dim=3).eval()


def play(env, actions, seed=0):
    """(observations, rewards, infos) of one reset and the given actions (stops at the episode's end)."""
    obs, info = env.reset(seed=seed)
    out, rewards, infos = [obs], [], [info]
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        out.append(obs)
        rewards.append(r)
        infos.append(info)
        if term or trunc:
            break
    return out, rewards, infos


def test_features_are_the_world_models_own_observe_on_the_same_sequence(wm):
    env = ThickFeatures(Walk(), wm)
    F = wm.rssm.feat_dim
    space = env.observation_space
    assert space.shape == (F,) and space.dtype == np.float32 and space.low.min() == -1 and space.high.max() == 1
    actions = [2, 2, 1, 0, 2, 2, 2, 2]
    raw_obs, _, _ = play(Walk(), actions)
    feats, _, _ = play(env, actions)
    T = len(raw_obs)
    assert all(f.shape == (F,) and f.dtype == np.float32 and env.observation_space.contains(f) for f in feats)
    a = np.zeros((1, T, 3), np.float32)
    a[0, np.arange(1, T), actions[:T - 1]] = 1.0                       # a_{t-1} at index t, zeros at t = 0
    batch = {"image": np.stack(raw_obs)[None], "action": a, "reward": np.zeros((1, T), np.float32),
             "is_first": np.eye(1, T, dtype=bool)}
    with torch.no_grad():
        posts, _ = wm.observe(batch, sample=False, noise=False)
    expected = wm.rssm.features(posts)[0].numpy()
    np.testing.assert_allclose(np.stack(feats), expected, atol=1e-5)


def test_reset_starts_the_filter_afresh(wm):
    env = ThickFeatures(Walk(), wm)
    play(env, [2, 0, 2, 1, 1])
    again, _ = env.reset(seed=3)
    fresh, _ = ThickFeatures(Walk(), wm).reset(seed=3)
    np.testing.assert_array_equal(again, fresh)
    assert not np.array_equal(play(env, [2, 2])[0][2], play(env, [0, 0])[0][2])  # the actions do matter


def test_flat_rssm_gives_h_and_z_only_and_refuses_subgoals(flat_wm):
    env = ThickFeatures(Walk(), flat_wm)
    assert env.observation_space.shape == (flat_wm.rssm.H + flat_wm.rssm.Z,)
    obs, info = env.reset(seed=0)
    assert obs.shape == env.observation_space.shape and info["thick"] == {"context_changed": False}
    with pytest.raises(ValueError, match="high level"):
        ThickSubgoals(Walk(), flat_wm)


def test_keep_image_gives_a_dict_with_the_pixels(wm):
    env = ThickSubgoals(Walk(64), wm, keep_image=True, resize=True)
    obs, _ = env.reset(seed=0)
    raw, _ = Walk(64).reset(seed=0)
    assert set(obs) == {"image", "features", "subgoal"} and env.observation_space.contains(obs)
    np.testing.assert_array_equal(obs["image"], raw)
    assert obs["features"].shape == (wm.rssm.feat_dim,) and obs["subgoal"].shape == (wm.rssm.Z + 1,)


def test_bad_image_size_and_action_space_give_clear_errors(wm):
    with pytest.raises(ValueError, match=r"64x64 images but the world model reads 32x32.*image_size=32"):
        ThickFeatures(Walk(64), wm)
    with pytest.raises(ValueError, match=r"image_size=32"):
        VecThickFeatures(DummyVecEnv([lambda: Walk(64)]), wm)
    with pytest.raises(ValueError, match="does not fit the world model"):
        ThickFeatures(gym.make("thick/KeyRoom-Fixed-S5-v0", image_size=32), wm)   # Discrete(6), model has 3
    with pytest.raises(ValueError, match="uint8 image observations"):
        ThickFeatures(gym.make("CartPole-v1"), wm)


def _thick_infos_without_bonus_noise(infos):
    """``info["thick"]`` without its floats (compared to 1e-5 apart: a batched forward pass rounds
    differently, and SB3's VecEnvs hold rewards as float32)."""
    floats = ("subgoal_similarity", "bonus", "extrinsic_reward", "potential")
    return ([{k: v for k, v in i["thick"].items() if k not in floats} for i in infos],
            np.array([[i["thick"].get(k, 0.0) for k in floats] for i in infos]))


@pytest.mark.parametrize("subgoals", [False, "reach", "potential"], ids=["features", "subgoals", "potential"])
def test_vecenv_form_equals_n_single_wrappers(wm, subgoals):
    n, single, vec = 4, (ThickSubgoals if subgoals else ThickFeatures), (VecThickSubgoals if subgoals else VecThickFeatures)
    kw = dict(subgoal_bonus=0.5, reach_threshold=0.5, subgoal_reward=subgoals) if subgoals else {}
    singles = DummyVecEnv([lambda: single(Walk(), wm, **kw) for _ in range(n)])
    batched = single(DummyVecEnv([Walk] * n), wm, **kw)
    assert type(batched) is vec                          # ThickFeatures(venv, ...) is the VecEnv form
    for e in (singles, batched):
        e.seed(7)
    a, b = singles.reset(), batched.reset()
    np.testing.assert_allclose(a, b, atol=1e-5)
    rng, ends = np.random.default_rng(0), 0
    for _ in range(30):
        act = rng.integers(0, 3, n)
        oa, ra, da, ia = singles.step(act)
        ob, rb, db, ib = batched.step(act)
        np.testing.assert_allclose(oa, ob, atol=1e-5)
        np.testing.assert_allclose(ra, rb, atol=1e-5)
        np.testing.assert_array_equal(da, db)
        (exact_a, floats_a), (exact_b, floats_b) = _thick_infos_without_bonus_noise(ia), _thick_infos_without_bonus_noise(ib)
        assert exact_a == exact_b
        np.testing.assert_allclose(floats_a, floats_b, atol=1e-5)
        for i in np.flatnonzero(da):
            ends += 1
            np.testing.assert_allclose(ia[i]["terminal_observation"], ib[i]["terminal_observation"], atol=1e-5)
            assert ib[i]["terminal_observation"].shape == batched.observation_space.shape
            assert ia[i]["cell"] == ib[i]["cell"] and ia[i]["TimeLimit.truncated"] == ib[i]["TimeLimit.truncated"]
    assert ends >= 4                                     # episode ends (goal and time limit) were crossed


def test_subgoals_observation_replans_by_thick_planets_rule(wm):
    env = ThickSubgoals(Walk(), wm, reach_threshold=2.0)   # never reached: only starts and context changes replan
    inhibit = wm.cfg.planner.replan_inhibit
    Z = wm.rssm.Z
    obs, info = env.reset(seed=0)
    assert info["thick"]["replanned"] and info["thick"]["subgoal_age"] == 0
    assert obs.shape == (wm.rssm.feat_dim + Z + 1,) and env.observation_space.contains(obs)
    goal = obs[wm.rssm.feat_dim:-1].reshape(wm.rssm.n_cat, wm.rssm.n_cls)
    np.testing.assert_array_equal(goal.sum(-1), np.ones(wm.rssm.n_cat))   # a one-hot mode per categorical
    age, replans = 0, 0
    for a in [2, 0, 1, 2, 0, 0, 1, 1, 0, 0, 1]:
        obs, _, term, trunc, info = env.step(a)
        t = info["thick"]
        if term or trunc:
            break
        if t["replanned"]:
            replans += 1
            assert t["context_changed"] and age + 1 >= inhibit and t["subgoal_age"] == 0
        else:
            assert t["subgoal_age"] == age + 1 and not (t["context_changed"] and age + 1 >= inhibit)
            np.testing.assert_array_equal(obs[wm.rssm.feat_dim:-1].reshape(goal.shape), goal)   # kept
        age = t["subgoal_age"]
        goal = obs[wm.rssm.feat_dim:-1].reshape(goal.shape)
        assert 0.0 <= obs[-1] <= wm.cfg.data.seq_len and not t["subgoal_reached"] and t["bonus"] == 0.0


def test_bonus_is_paid_once_per_subgoal_and_extrinsic_reward_and_info_pass_through(wm):
    bonus = 0.5
    env = ThickSubgoals(Walk(), wm, subgoal_bonus=bonus, reach_threshold=0.5)   # the untrained model: sim ~ 1
    actions = [2, 0, 1, 2, 2, 2, 2]
    _, rewards, infos = play(env, actions)
    _, raw_rewards, raw_infos = play(Walk(), actions)
    assert len(rewards) == len(raw_rewards)
    paid = 0
    for k, (r, raw, info, raw_info) in enumerate(zip(rewards, raw_rewards, infos[1:], raw_infos[1:])):
        t = info.pop("thick")
        assert info == raw_info                                  # the env's info, untouched
        assert t["extrinsic_reward"] == raw
        assert r == pytest.approx(raw + t["bonus"])
        if t["subgoal_reached"]:
            paid += 1
            assert t["bonus"] == pytest.approx(bonus * t["subgoal_similarity"]) and t["subgoal_similarity"] >= 0.5
            assert t["replanned"] or k == len(rewards) - 1      # replaced at once (but the episode's last frame)
        else:
            assert t["bonus"] == 0.0
    assert paid >= 1
    # without a bonus the rewards are the env's own
    _, plain, _ = play(ThickSubgoals(Walk(), wm, reach_threshold=0.5), actions)
    assert plain == raw_rewards


def test_require_progress_pays_nothing_for_a_subgoal_that_held_where_it_was_set(wm, monkeypatch):
    """The farm: where every new subgoal is the state the agent stands in (here: the similarity is
    1 everywhere), the default reaches one at every step; ``require_progress`` never does. Where no
    new subgoal holds where it is set, ``require_progress`` changes nothing."""
    actions = [2, 0, 1, 2, 2, 2, 2, 0]

    def run(require_progress, held):
        env = ThickSubgoals(Walk(), wm, subgoal_bonus=0.5, require_progress=require_progress)
        monkeypatch.setattr(env.core, "similarity", lambda logits, goal: torch.ones(logits.shape[0]))
        if held is not None:
            monkeypatch.setattr(env.core, "planned_similarity", lambda logits, goal: np.full(len(goal), float(held)))
        _, rewards, infos = play(env, actions)
        return rewards, [i["thick"] for i in infos[1:]]

    rewards, farmed = run(False, None)
    assert all(t["subgoal_reached"] and t["bonus"] == 0.5 for t in farmed[:-1])    # one at every step
    assert all(t["replanned"] for t in farmed[:-1])
    rewards, guarded = run(True, None)                           # held where set (sim 1): never reached
    assert not any(t["subgoal_reached"] for t in guarded) and all(t["bonus"] == 0.0 for t in guarded)
    assert rewards == play(Walk(), actions)[1]                   # the env's own rewards
    _, moved = run(True, False)                                  # none held where set: as the default
    assert [t["subgoal_reached"] for t in moved] == [t["subgoal_reached"] for t in farmed]
    assert run(True, True)[1] == guarded


def test_potential_shaping_is_gamma_phi_now_minus_phi_before_and_telescopes(wm):
    """``subgoal_reward="potential"``: each step's bonus is b (γ Φ_t − Φ_{t-1}) with Φ the
    similarity of the state to the subgoal shown with it, 0 at the start and Φ = 0 after a
    termination; the discounted sum is b (γ^T Φ_T − Φ_0) whichever way the agent walked."""
    b, gamma = 0.5, 0.9
    for actions in ([2, 2, 2, 2, 2, 2], [0, 2, 0, 2, 2, 1, 2, 2, 2, 2, 2]):    # to the goal: terminated
        env = ThickSubgoals(Walk(), wm, subgoal_bonus=b, reach_threshold=0.5, subgoal_reward="potential",
                            shaping_gamma=gamma)
        _, rewards, infos = play(env, actions)
        _, raw_rewards, _ = play(Walk(), actions)
        t = [i["thick"] for i in infos]
        assert t[-1]["potential"] == 0.0 and infos[-1]["is_success"]             # Φ after a termination
        phi = [x["potential"] for x in t]
        assert all(0.0 <= p <= 1.0 for p in phi) and phi[0] > 0                 # a subgoal from the start
        for k in range(1, len(t)):
            assert t[k]["bonus"] == pytest.approx(b * (gamma * phi[k] - phi[k - 1]), abs=1e-6)
            assert rewards[k - 1] == pytest.approx(raw_rewards[k - 1] + t[k]["bonus"])
            assert not t[k]["replanned"] or t[k]["subgoal_age"] == 0
        T = len(t) - 1
        discounted = sum(gamma ** (k - 1) * t[k]["bonus"] for k in range(1, T + 1))
        assert discounted == pytest.approx(b * (gamma ** T * phi[T] - phi[0]), abs=1e-5)   # = -b Φ_0


def test_potential_shaping_cannot_be_farmed_where_reaching_pays_every_step(wm, monkeypatch):
    """Where every state is its own subgoal (similarity 1 everywhere: reached, replanned at every
    step), "reach" pays b a step; "potential" pays b (γ − 1) a step and −b at the termination."""
    actions, b, gamma = [2, 0, 2, 2, 2, 2, 2, 2], 0.5, 0.99

    def run(mode):
        env = ThickSubgoals(Walk(), wm, subgoal_bonus=b, subgoal_reward=mode, shaping_gamma=gamma)
        monkeypatch.setattr(env.core, "similarity", lambda logits, goal: torch.ones(logits.shape[0]))
        _, rewards, infos = play(env, actions)
        return rewards, [i["thick"] for i in infos[1:]]

    _, reach = run("reach")
    _, shaped = run("potential")
    assert all(t["subgoal_reached"] and t["bonus"] == b for t in reach[:-1])
    assert [t["subgoal_reached"] for t in shaped] == [t["subgoal_reached"] for t in reach]   # same replans
    assert all(t["bonus"] == pytest.approx(b * (gamma - 1)) for t in shaped[:-1])
    assert shaped[-1]["bonus"] == pytest.approx(-b)                              # Φ = 0 after the goal
    with pytest.raises(ValueError, match="subgoal_reward"):
        ThickSubgoals(Walk(), wm, subgoal_reward="dense")
    with pytest.raises(ValueError, match="shaping_gamma"):
        ThickSubgoals(Walk(), wm, subgoal_reward="potential", shaping_gamma=0.0)


def test_checkers_pass_as_errors_on_the_wrapped_envs(wm):
    from gymnasium.utils.env_checker import check_env as gym_check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    gym.register("test/Walk-v0", entry_point=Walk, max_episode_steps=20)   # the checker remakes the env
    for env in (ThickFeatures(gym.make("test/Walk-v0"), wm), ThickSubgoals(gym.make("test/Walk-v0"), wm, **{}),
                ThickSubgoals(gym.make("test/Walk-v0", size=64), wm, keep_image=True, resize=True)):
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            # gymnasium's own advice to check the raw env is not a finding about the wrapper
            warnings.filterwarnings("ignore", message=".*is different from the unwrapped version.*")
            gym_check_env(env)
            sb3_check_env(env, warn=True)


@pytest.mark.parametrize("cls", [ThickFeatures, ThickSubgoals])
def test_checkers_pass_as_errors_on_a_wrapped_thick_task(cls):
    from gymnasium.utils.env_checker import check_env as gym_check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    torch.manual_seed(0)
    keyroom = ThickWorldModel(load_preset("cpu-small", **SMALL), action_dim=6).eval()
    env = cls(gym.make("thick/KeyRoom-Fixed-S5-v0", image_size=32), keyroom)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warnings.filterwarnings("ignore", message=".*is different from the unwrapped version.*")
        gym_check_env(env)
        sb3_check_env(env, warn=True)


def test_composes_with_monitor_vecnormalize_and_framestack(wm):
    from stable_baselines3.common.monitor import Monitor

    venv = VecThickFeatures(DummyVecEnv([lambda: Monitor(Walk())] * 2), wm)
    stacked = VecFrameStack(venv, 3)
    assert stacked.observation_space.shape == (3 * wm.rssm.feat_dim,)
    assert stacked.reset().shape == (2, 3 * wm.rssm.feat_dim)
    normed = VecNormalize(VecThickFeatures(DummyVecEnv([lambda: Monitor(Walk())] * 2), wm))
    normed.reset()
    episodes = []
    for _ in range(30):
        obs, _, dones, infos = normed.step(np.array([2, 2]))
        assert obs.shape == (2, wm.rssm.feat_dim) and np.isfinite(obs).all()
        episodes += [i["episode"] for i, d in zip(infos, dones) if d]
    assert len(episodes) >= 4      # Monitor inside logs the env's own returns: 1 at the goal, -0.01 a step before
    assert all(e["r"] == pytest.approx(1.0 - 0.01 * (e["l"] - 1), abs=1e-4) for e in episodes)


def test_ppo_on_wrapped_observations_saves_loads_and_records_its_world_model(wm, tmp_path):
    from stable_baselines3 import PPO

    path = tmp_path / "world_model.pt"
    wm.save(path)
    venv = VecThickSubgoals(DummyVecEnv([Walk]), str(path), subgoal_bonus=0.1)
    model = PPO("MlpPolicy", venv, n_steps=16, batch_size=16, n_epochs=1, seed=0, device="cpu").learn(16)
    record = record_world_model(model)
    assert record["wrapper"] == "ThickSubgoals" and record["world_model"]["path"] == str(path.resolve())
    assert record["options"]["subgoal_bonus"] == 0.1 and len(record["world_model"]["sha256"]) == 64
    model.save(tmp_path / "ppo.zip")
    loaded = PPO.load(tmp_path / "ppo.zip", device="cpu")
    assert loaded.thick_wrapper == record
    env = wrap_like(loaded, Walk())                        # a single env wrapped as in training
    assert isinstance(env, ThickSubgoals) and env.observation_space == venv.observation_space
    obs, _ = env.reset(seed=0)
    np.testing.assert_array_equal(loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0])
    torch.save({"format": "thick-world-model", "version": 1}, tmp_path / "other.pt")
    (tmp_path / "world_model.pt").write_bytes((tmp_path / "other.pt").read_bytes())   # retrained since
    with pytest.raises(ValueError, match="sha256"):
        wrap_like(loaded, Walk())


def test_model_may_be_an_agent_zip_or_a_logdir(tmp_path):
    from thick_agents import ThickDreamer

    agent = ThickDreamer(Walk(), preset="cpu-small", seed=0, device="cpu", **SMALL)
    agent.save(tmp_path / "agent.zip")
    env = ThickFeatures(Walk(), tmp_path / "agent.zip")
    assert env.source["kind"] == "ThickDreamer" and env.observation_space.shape == (agent.world_model.rssm.feat_dim,)
    ref, _ = ThickFeatures(Walk(), agent.world_model).reset(seed=0)
    np.testing.assert_allclose(env.reset(seed=0)[0], ref, atol=1e-6)
    agent.world_model.save(tmp_path / "world_model.pt")
    assert ThickFeatures(Walk(), tmp_path).source["kind"] == "world-model checkpoint"
    with pytest.raises(FileNotFoundError, match="world_model.pt"):
        ThickFeatures(Walk(), tmp_path / "nothing")


def test_thick_compare_gives_ppo_rows_on_features_and_subgoals_beside_ppo(tmp_path, capsys):
    import json

    from thick_agents.cli import main

    torch.manual_seed(0)
    ThickWorldModel(load_preset("cpu-small", **SMALL), action_dim=3).save(tmp_path / "keyroom.pt")
    assert main(["compare", "--env", "thick/Corridor-v0", "--algo", "ppo", "--features", str(tmp_path / "keyroom.pt"),
                 "--out", str(tmp_path / "bad")]) != 0                    # Discrete(2) task, 3-action model
    assert "does not fit the world model" in capsys.readouterr().err
    assert not (tmp_path / "bad" / "compare.json").exists()             # refused before any run
    ThickWorldModel(load_preset("cpu-small", **SMALL), action_dim=2).save(tmp_path / "world_model.pt")
    argv = ["compare", "--env", "thick/Corridor-v0", "--algo", "ppo", "--features", str(tmp_path), "--subgoals",
            "--subgoal-bonus", "0.1", "--mcts-simulations", "2", "--subgoal-reward", "potential", "--steps", "32", "--seeds", "1", "--episodes", "2",
            "--out", str(tmp_path / "cmp"), "--json"]
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert [s["algo"] for s in out["summary"]] == ["ppo", "ppo:features", "ppo:subgoals"]
    saved = json.loads((tmp_path / "cmp" / "compare.json").read_text())
    assert saved["wrapper"]["model"] == str((tmp_path / "world_model.pt").resolve())
    assert saved["wrapper"]["subgoal_bonus"] == 0.1 and saved["wrapper"]["simulations"] == 2
    assert saved["wrapper"]["subgoal_reward"] == "potential" and "require_progress" not in saved["wrapper"]
    assert all(0.0 <= s["success_rate"] <= 1.0 for s in out["summary"])
    assert main(["compare", "--algo", "ppo", "--subgoals", "--out", str(tmp_path / "x")]) != 0  # no --features
    assert "--features MODEL" in capsys.readouterr().err


def test_changing_a_handed_out_observation_leaves_the_filter_alone(wm):
    a, b = VecThickFeatures(DummyVecEnv([Walk] * 2), wm), VecThickFeatures(DummyVecEnv([Walk] * 2), wm)
    for e in (a, b):
        e.seed(0)
    a.reset()[:] = 0.0                                   # whoever receives it may write into it
    b.reset()
    for _ in range(3):
        obs_a, *_ = a.step(np.array([2, 0]))
        obs_b, *_ = b.step(np.array([2, 0]))
        np.testing.assert_array_equal(obs_a, obs_b)
        obs_a *= 7.0


def test_bench_wrappers_prints_steps_per_second_with_and_without_the_wrappers(capsys):
    import json

    from thick_agents.cli import main

    assert main(["bench", "wrappers", "--env", "thick/Corridor-v0", "--n-envs", "2", "--steps", "5", "--rounds", "1",
                 "--mcts-simulations", "2", "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["n_envs"] == 2 and r["torch_threads"] == 1 and r["mcts_simulations"] == 2 and r["image_size"] == 32
    for kind in ("plain", "features", "subgoals"):
        row = r[kind]
        # both rates are rounded to 0.1: 2 x a rounded rate is off by up to 0.1, the other by 0.05
        assert row["env_steps_per_s"] == pytest.approx(2 * row["vec_steps_per_s"], rel=1e-3, abs=0.15)
        assert row["ms_per_vec_step"] == pytest.approx(1000 / row["vec_steps_per_s"], rel=1e-2)
    for kind in ("features", "subgoals"):
        added = r[kind]["ms_per_vec_step"] - r["plain"]["ms_per_vec_step"]
        assert r[kind]["added_ms_per_vec_step"] == pytest.approx(added, abs=2e-3)
        assert r[kind]["added_ms_per_env_step"] == pytest.approx(added / 2, abs=2e-3)
    plans = r["subgoal_plans"]
    assert plans["plans"] == 2 and plans["batched_ms_per_plan"] > 0 and plans["one_by_one_ms_per_plan"] > 0
    assert plans["batch_speedup"] == pytest.approx(plans["one_by_one_ms_per_plan"] / plans["batched_ms_per_plan"],
                                                   rel=0.05, abs=0.01)
    assert 0.0 <= r["subgoals"]["replans_per_env_step"] <= 1.0
