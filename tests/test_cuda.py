"""On a CUDA device: one update equals the CPU's, every world-model agent learns and acts there,
and a checkpoint saved on the GPU loads on the CPU. Skipped on machines without CUDA (the CPU
suite covers the same code); ``make bench-gpu`` runs these beside the GPU timing."""
import math

import numpy as np
import pytest
import torch

from thick_agents import DreamerV2, ThickDreamer
from thick_agents.registry import algo_class, algo_names

pytestmark = [pytest.mark.cuda,
              pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")]

ENV = "thick/Corridor-v0"
TINY = dict(batch_size=4, seq_len=12, prefill=40, train_every=10, cnn_depth=8, deter_dim=32, hidden_dim=32,
            stoch_categoricals=4, stoch_classes=4, context_dim=4, head_units=32, head_layers=1,
            hl_ap_units=32, hl_ap_layers=1, hl_f_units=32, hl_f_layers=1, actor_units=32, actor_layers=1,
            critic_units=32, critic_layers=1, lh_critic_units=32, lh_critic_layers=1, imag_horizon=5,
            cem_candidates=16, cem_top_k=4, cem_iterations=2, mcts_simulations=4, image_size=32)


@pytest.fixture(autouse=True)
def no_tf32():
    old = torch.backends.cuda.matmul.allow_tf32, torch.backends.cudnn.allow_tf32
    torch.backends.cuda.matmul.allow_tf32 = torch.backends.cudnn.allow_tf32 = False
    yield
    torch.backends.cuda.matmul.allow_tf32, torch.backends.cudnn.allow_tf32 = old


@pytest.mark.parametrize("cls", [DreamerV2, ThickDreamer])
def test_one_update_on_the_gpu_equals_the_cpu(cls):
    from test_update_equivalence import fixed_batch

    metrics = {}
    for device in ("cpu", "cuda"):
        agent = cls(ENV, preset="cpu-small", seed=0, device=device)
        batch = fixed_batch(agent, 0)
        agent.replay.sample = lambda: batch
        torch.manual_seed(0)
        metrics[device] = agent.train()
        agent.env.close()
    for key in ("wm/loss", "wm/pred_image", "wm/kl"):          # deterministic given the batch and seed
        assert math.isclose(metrics["cuda"][key], metrics["cpu"][key], rel_tol=1e-3), key


@pytest.mark.parametrize("algo", algo_names())
def test_every_agent_learns_and_acts_on_the_gpu(algo, tmp_path):
    agent = algo_class(algo)(ENV, preset="cpu-small", seed=0, device="cuda", **TINY)
    assert agent.device.type == "cuda"
    agent.learn(60)
    assert agent._n_updates >= 1
    obs = np.stack([agent.env.observation_space.sample()])
    action, _ = agent.predict(obs, deterministic=True)
    assert agent.action_space.contains(action[0])
    agent.save(tmp_path / "model.zip")
    back = type(agent).load(tmp_path / "model.zip", device="cpu")   # saved on the GPU, read on the CPU
    assert back.device.type == "cpu"
    for (name, p), q in zip(agent.policy.state_dict().items(), back.policy.state_dict().values()):
        assert torch.equal(p.cpu(), q), name


def test_auto_picks_the_gpu():
    agent = DreamerV2(ENV, preset="cpu-small", seed=0, device="auto", **TINY)
    assert agent.device.type == "cuda"
