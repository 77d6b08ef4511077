"""``thick bench plan-diagnosis`` on a tiny THICK PlaNet trained for 2 updates on KeyRoom's scripted
data: the reward-head groups count the dataset's true rewards, the trace is the episode the agent
played (its no-op fraction recomputed from the trace's rewards), and the start analysis scores the
scripted solution's own first actions."""
import json

import numpy as np

from thick_agents.cli import main
from thick_agents.data.datasets import collect_dataset, open_dataset
from thick_envs.minihack.scripted import make_scripted_policy

ENV = "thick/KeyRoom-Fixed-S5-v0"
TINY = {"cnn_depth": 8, "deter_dim": 32, "hidden_dim": 32, "stoch_categoricals": 4, "stoch_classes": 4,
        "context_dim": 2, "head_units": 32, "head_layers": 1, "hl_f_units": 32, "hl_ap_units": 32,
        "batch_size": 4, "seq_len": 8}
PLANNER = ["--planner", "cem_horizon=12", "--planner", "cem_candidates=12", "--planner", "cem_top_k=3",
           "--planner", "cem_iterations=2", "--planner", "mcts_simulations=4"]


def test_plan_diagnosis_reports_what_the_agent_did(tmp_path, capsys):
    import gymnasium as gym

    from thick_agents import ThickPlaNet

    data = tmp_path / "data"
    collect_dataset(ENV, 80, data, "scripted", image_size=32, seed=0, progress=False, detour_fraction=0.5)
    agent = ThickPlaNet(ENV, preset="cpu-small", seed=0, **TINY)
    agent.learn_offline(str(data), 2)
    agent.save(tmp_path / "model.zip")
    assert main(["bench", "plan-diagnosis", "--model", str(tmp_path / "model.zip"), "--dataset", str(data),
                 "--episodes", "1", "--json"] + PLANNER) == 0
    r = json.loads(capsys.readouterr().out)

    rewards = np.concatenate([e["reward"] for e in open_dataset(data, seed=0).all_episodes()])
    heads = r["reward_head"]
    assert heads["penalty"]["count"] == int((rewards < -0.005).sum())
    assert heads["positive"]["count"] == int((rewards > 0.5).sum()) > 0
    assert sum(g["count"] for g in heads.values()) == len(rewards)

    ep = r["episodes"][0]
    trace = ep["trace"]
    assert ep["steps"] == len(trace) and trace[0]["t"] == 0
    assert ep["noop_fraction"] == round(sum(abs(s["reward"] + 0.01) < 1e-6 for s in trace) / len(trace), 3)
    assert sum(ep["action_counts"].values()) == len(trace)
    assert "plan" in trace[0]                                # THICK PlaNet plans a subgoal at the first step

    env = gym.make(ENV, image_size=32)
    env.reset(seed=ep["seed"])
    first = make_scripted_policy(ENV, noise=0.0, seed=0)(None, env)
    start = ep["start"]
    assert start["scripted_solution"]["actions"][0] == env.unwrapped.ACTIONS[first]
    H = len(start["scripted_solution"]["imagined_rewards"])
    assert H == r["planner"]["cem_horizon"] == 12
    skip = start["scripted_without_pickup"]                  # KeyRoom's solution takes the key within H steps
    solution = list(start["scripted_solution"]["actions"])
    solution.remove("PICKUP")
    assert skip["actions"] == solution and len(skip["imagined_rewards"]) == H
    assert len(ep["start"]["high_level"]) == agent.cfg.high_level.hl_actions
    env.close()
