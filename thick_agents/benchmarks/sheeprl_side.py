"""SheepRL 0.8.4's DreamerV2 update, timed at this toolkit's sizes: the other side of
``thick_agents.benchmarks.sheeprl_anchor``.

Run by that module with the Python of SheepRL's own virtual environment (``.venv-sheeprl``,
``make bench-sheeprl`` builds it): it imports ``sheeprl`` and never ``thick_agents``, so neither
package's dependencies reach the other's environment. Prints one JSON line:
``{"s_per_update": median, "times": [...], "sheeprl": version, "threads": n}``.

Sizes (arguments, defaults = the ``minihack`` preset's flat DreamerV2): deter (GRU) 256, the
prior / posterior hidden layer 256, 32 x 32 categorical latents, CNN depth 48, every MLP 4 x 400,
batch 16 x 50 steps of 64 x 64 RGB, imagination horizon 15, 6 discrete actions. SheepRL's
update is its ``dreamer_v2.train``: world model, actor and critic, one step each, on one batch
(random pixels and actions: the time does not depend on their values).
"""
from __future__ import annotations

import argparse
import json
import statistics
import time


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--updates", type=int, default=5, help="timed updates (after one warm-up)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--deter", type=int, default=256)
    ap.add_argument("--hidden", type=int, default=256)
    ap.add_argument("--stoch", type=int, default=32)
    ap.add_argument("--classes", type=int, default=32)
    ap.add_argument("--cnn-depth", type=int, default=48)
    ap.add_argument("--units", type=int, default=400)
    ap.add_argument("--layers", type=int, default=4)
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--seq-len", type=int, default=50)
    ap.add_argument("--horizon", type=int, default=15)
    ap.add_argument("--image-size", type=int, default=64)
    ap.add_argument("--actions", type=int, default=6)
    args = ap.parse_args(argv)

    import gymnasium as gym
    import numpy as np
    import sheeprl
    import torch
    from hydra import compose, initialize_config_module
    from lightning import Fabric

    torch.set_num_threads(args.threads)
    from sheeprl.algos.dreamer_v2 import dreamer_v2
    from sheeprl.algos.dreamer_v2.agent import build_agent
    from sheeprl.algos.dreamer_v2.utils import build_optimizer

    overrides = [
        "exp=dreamer_v2", "env=dummy", "fabric.accelerator=cpu", "metric.log_level=0",
        f"env.screen_size={args.image_size}", "algo.cnn_keys.encoder=[rgb]", "algo.mlp_keys.encoder=[]",
        f"algo.world_model.recurrent_model.recurrent_state_size={args.deter}",
        f"algo.world_model.transition_model.hidden_size={args.hidden}",
        f"algo.world_model.representation_model.hidden_size={args.hidden}",
        f"algo.world_model.stochastic_size={args.stoch}", f"algo.world_model.discrete_size={args.classes}",
        f"algo.world_model.encoder.cnn_channels_multiplier={args.cnn_depth}",
        f"algo.dense_units={args.units}", f"algo.mlp_layers={args.layers}",
        f"algo.per_rank_batch_size={args.batch}", f"algo.per_rank_sequence_length={args.seq_len}",
        f"algo.horizon={args.horizon}", "algo.world_model.use_continues=True",
    ]
    with initialize_config_module(config_module="sheeprl.configs", version_base="1.3"):
        cfg = compose(config_name="config", overrides=overrides)
    from omegaconf import OmegaConf

    cfg = OmegaConf.to_container(cfg, resolve=True)
    from sheeprl.utils.utils import dotdict

    cfg = dotdict(cfg)
    torch.distributions.Distribution.set_default_validate_args(cfg.distribution.validate_args)  # as sheeprl.cli
    fabric = Fabric(accelerator="cpu", devices=1, precision="32-true")
    S = args.image_size
    obs_space = gym.spaces.Dict({"rgb": gym.spaces.Box(0, 255, (3, S, S), np.uint8)})
    actions_dim = (args.actions,)
    world_model, actor, critic, target_critic, _ = build_agent(fabric, actions_dim, False, cfg, obs_space)
    opts = [build_optimizer(cfg.algo.world_model.optimizer, world_model.parameters()),
            build_optimizer(cfg.algo.actor.optimizer, actor.parameters()),
            build_optimizer(cfg.algo.critic.optimizer, critic.parameters())]
    opts = fabric.setup_optimizers(*opts)

    T, B = args.seq_len, args.batch
    g = torch.Generator().manual_seed(0)

    def batch() -> dict:
        act = torch.nn.functional.one_hot(torch.randint(0, args.actions, (T, B), generator=g), args.actions)
        return {"rgb": torch.randint(0, 256, (T, B, 3, S, S), generator=g).float(),
                "actions": act.float(), "rewards": torch.rand(T, B, 1, generator=g),
                "terminated": torch.zeros(T, B, 1), "truncated": torch.zeros(T, B, 1),
                "is_first": torch.zeros(T, B, 1)}

    times = []
    for i in range(args.updates + 1):
        data = batch()
        start = time.perf_counter()
        dreamer_v2.train(fabric, world_model, actor, critic, target_critic, *opts, data, None, cfg, actions_dim)
        if i:                                   # the first update warms the allocator up
            times.append(time.perf_counter() - start)
    print(json.dumps({"s_per_update": statistics.median(times), "times": times,
                      "sheeprl": sheeprl.__version__, "threads": args.threads}))


if __name__ == "__main__":
    main()
