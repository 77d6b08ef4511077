"""Resume equivalence: an agent saved, loaded and trained on for k more updates ends parameter for
parameter where the uninterrupted agent ends after the same k updates, Adam's moments and step
counts included.

The replay is not part of an agent's zip (``save_replay_buffer`` writes it apart) and neither is
its sampling RNG, so both agents are handed the same copy of the replay with the same sampling
RNG state, and the torch RNG is reseeded before each agent's k updates: the only state that can
differ is what the zip restored. A control agent, loaded the same way but with its optimisers'
state cleared afterwards, must end far from the uninterrupted one, so each test shows that it
would fail if Adam's state were not restored (tolerance 1e-6; measured: resumed and uninterrupted agents
agree bit for bit, and each optimiser's parameters in the control differ by 5e-4 to 5e-3 after k = 3
updates).
"""
from __future__ import annotations

import copy

import numpy as np
import pytest
import torch
from stable_baselines3.common.save_util import recursive_getattr

from toy_envs import TwoGoalCorridor

K_UPDATES = 3
TOL = 1e-6
# a very small model: each test runs in a few seconds on one CPU thread
TINY = dict(batch_size=4, seq_len=8, prefill=30, train_every=5, cnn_depth=4, deter_dim=16, hidden_dim=16,
            stoch_categoricals=2, stoch_classes=4, context_dim=2, head_units=16, head_layers=1,
            hl_ap_units=16, hl_ap_layers=1, hl_f_units=16, hl_f_layers=1, actor_units=16, actor_layers=1,
            critic_units=16, critic_layers=1, lh_critic_units=16, lh_critic_layers=1, imag_horizon=3,
            lr=1e-3, actor_lr=1e-3, critic_lr=1e-3, hl_lr=1e-3)
P2E = dict(disag_models=3, disag_layers=1, disag_units=16, disag_lr=1e-3)
# The release's Δτ head (hl_time_dist 'pos_normal', the default) gives this tiny long critic a
# steady gradient over these updates, so Adam with and without its state steps alike (the control
# moves ~8e-5 < 100 TOL) and the check could not see a lost long_critic_opt state; the
# unit-variance head keeps it visible (~8e-4). Resuming is exact with either (difference 0).
THICK = dict(hl_time_dist="unit_mse")
DIRECTOR = dict(goal_vae_units=16, goal_vae_layers=1, goal_vae_lr=1e-3, seq_len=16)


def _optimisers(agent) -> dict[str, torch.optim.Optimizer]:
    names, _ = agent._get_torch_save_params()
    found = {n: recursive_getattr(agent, n) for n in names}
    return {n: o for n, o in found.items() if isinstance(o, torch.optim.Optimizer)}


def _every_optimiser(agent) -> set[int]:
    """Every optimiser the agent's modules hold, whether or not the zip names it."""
    roots = [m for m in vars(agent).values() if isinstance(m, torch.nn.Module)]
    return {id(v) for root in roots for module in root.modules() for v in vars(module).values()
            if isinstance(v, torch.optim.Optimizer)}


def _per_optimiser_diff(a, b) -> dict[str, float]:
    """For each optimiser, the largest difference of the parameters it updates, agent a vs b."""
    out = {}
    for name, opt_a in _optimisers(a).items():
        opt_b = recursive_getattr(b, name)
        pa = [p for g in opt_a.param_groups for p in g["params"]]
        pb = [p for g in opt_b.param_groups for p in g["params"]]
        out[name] = max((x - y).abs().max().item() for x, y in zip(pa, pb))
    return out


def _state(agent) -> dict[str, torch.Tensor]:
    """Every tensor the zip holds: module parameters and buffers, and each optimiser's per-parameter
    state (exp_avg, exp_avg_sq, step)."""
    names, _ = agent._get_torch_save_params()
    out = {}
    for name in names:
        obj = recursive_getattr(agent, name)
        if isinstance(obj, torch.optim.Optimizer):
            for idx, per_param in obj.state_dict()["state"].items():
                for key, value in per_param.items():
                    out[f"{name}/{idx}/{key}"] = torch.as_tensor(value, dtype=torch.float64)
        else:
            for key, value in obj.state_dict().items():
                out[f"{name}/{key}"] = value.detach().to(torch.float64)
    return out


def _max_diff(a: dict, b: dict) -> tuple[float, str]:
    assert a.keys() == b.keys(), sorted(set(a) ^ set(b))
    worst = max(((x - b[k]).abs().max().item() if x.numel() else 0.0, k) for k, x in a.items())
    return worst


def _train_k(agent, replay, k: int = K_UPDATES) -> None:
    agent.replay = copy.deepcopy(replay)         # same windows, drawn by the same RNG state
    torch.manual_seed(1234)
    for _ in range(k):
        agent.train()


def check_resume_equivalence(agent, path, train_k=_train_k, **load_kwargs):
    """``agent`` has trained (its optimisers hold state). Save, load, train both k updates on the
    same data (``train_k(agent, replay)``); return the largest difference of resumed vs
    uninterrupted (every tensor of the zip), and of the control vs uninterrupted (parameters)."""
    cls = type(agent)
    assert all(o.state for o in _optimisers(agent).values()), "the agent must have trained before the save"
    assert {id(o) for o in _optimisers(agent).values()} == _every_optimiser(agent), "an optimiser is not saved"
    agent.save(path)
    resumed = cls.load(path, device="cpu", **load_kwargs)
    control = cls.load(path, device="cpu", **load_kwargs)
    for opt in _optimisers(control).values():
        opt.state.clear()                        # what a load that drops Adam's state would leave
    diff_at_load = _max_diff(_state(agent), _state(resumed))
    assert diff_at_load[0] == 0.0, diff_at_load
    replay = copy.deepcopy(agent.replay)
    replay.rng = np.random.default_rng(99)
    for a in (agent, resumed, control):
        train_k(a, replay)
    return _max_diff(_state(agent), _state(resumed)), _per_optimiser_diff(agent, control)


def _assert_equivalent(resumed_diff, control_diff):
    assert resumed_diff[0] <= TOL, f"resumed agent differs from the uninterrupted one: {resumed_diff}"
    # each optimiser's parameters move visibly when that optimiser's state is lost
    assert min(control_diff.values()) > 100 * TOL, f"the check cannot see a lost optimiser state: {control_diff}"


@pytest.mark.parametrize("algo", ["DreamerV2", "ThickDreamer", "Plan2Explore", "Director"])
def test_online_agent_resumes_exactly_where_it_stopped(algo, tmp_path):
    import thick_agents

    cls = getattr(thick_agents, algo)
    extra = {"Plan2Explore": P2E, "Director": DIRECTOR, "ThickDreamer": THICK}.get(algo, {})
    torch.manual_seed(0)
    agent = cls(TwoGoalCorridor(), preset="cpu-small", seed=0, device="cpu", **{**TINY, **extra})
    agent.learn(50)                              # 30 prefill steps, the pretrain update, then 4 updates
    assert agent._n_updates == 5
    resumed_diff, control_diff = check_resume_equivalence(agent, tmp_path / "agent.zip", env=TwoGoalCorridor())
    _assert_equivalent(resumed_diff, control_diff)


def test_planet_offline_resumes_exactly_where_it_stopped(tmp_path):
    from thick_agents import PlaNet
    from thick_agents.data.replay import SequenceReplay

    rng = np.random.default_rng(0)
    env = TwoGoalCorridor()
    replay = SequenceReplay(seq_len=TINY["seq_len"], batch_size=TINY["batch_size"], seed=0)
    for episode in range(6):                     # random-policy episodes, as `thick collect` writes them
        obs, _ = env.reset(seed=episode)
        steps = [dict(image=obs, action=np.zeros(2, np.float32), reward=0.0, is_first=True, is_terminal=False)]
        done = False
        while not done:
            a = int(rng.integers(2))
            obs, r, term, trunc, _ = env.step(a)
            done = term or trunc
            steps.append(dict(image=obs, action=np.eye(2, dtype=np.float32)[a], reward=r, is_first=False,
                              is_terminal=term))
        replay.add_episode({k: np.stack([s[k] for s in steps]) for k in steps[0]})
    torch.manual_seed(0)
    agent = PlaNet(TwoGoalCorridor(), preset="cpu-small", seed=0, device="cpu", **TINY)
    agent.learn_offline(replay, n_updates=4, log_interval=0)
    assert agent._n_updates == 4

    def offline_k(a, data):                      # the k updates through learn_offline itself
        torch.manual_seed(1234)
        a.learn_offline(copy.deepcopy(data), n_updates=K_UPDATES, log_interval=0)

    resumed_diff, control_diff = check_resume_equivalence(agent, tmp_path / "planet.zip", train_k=offline_k)
    _assert_equivalent(resumed_diff, control_diff)


def test_ctrl_c_inside_an_update_stops_after_the_whole_update(tmp_path):
    """Ctrl-C lands between the world model's step and the behaviour's: the update still ends
    (every optimiser one step more, one more update counted), then KeyboardInterrupt stops
    learn(), so the save that follows holds a consistent model. Before the update was held
    whole, the world model stepped and the behaviour did not (Adam step counts 5 vs 4 in the
    crash driver's double Ctrl-C)."""
    import os
    import signal

    from thick_agents import ThickDreamer

    torch.manual_seed(0)
    agent = ThickDreamer(TwoGoalCorridor(), preset="cpu-small", seed=0, device="cpu", **TINY)
    agent.learn(35)                              # prefill, the pretrain update, then 1 update
    assert agent._n_updates == 2
    wm_step = agent.world_model.train_step

    def interrupted_step(*args, **kwargs):
        out = wm_step(*args, **kwargs)
        os.kill(os.getpid(), signal.SIGINT)      # arrives here, in the main thread, before the behaviour's step
        return out

    agent.world_model.train_step = interrupted_step
    with pytest.raises(KeyboardInterrupt):
        agent.learn(20, reset_num_timesteps=False)
    assert agent._n_updates == 3
    assert agent._steps_since_train < TINY["train_every"]  # counted off: a resume does not make it again
    steps = {name: sorted({int(s["step"]) for s in opt.state.values()}) for name, opt in _optimisers(agent).items()}
    assert len(steps) >= 5 and all(v == [3] for v in steps.values()), steps
