"""``thick train-world-model``: both levels of a THICK world model from replay."""
from __future__ import annotations

from thick_agents.commands.common import add_device, add_overrides, add_preset, add_seed, count_arg, parse_set


def register(sub) -> None:
    """Add this command's parser to the ``thick`` subparsers ``sub``."""
    twm = sub.add_parser("train-world-model", help="train both levels of a THICK world model from replay")
    twm.add_argument("--env", required=True, metavar="ID", help="task id, e.g. thick/KeyRoom-Fixed-S5-v0")
    data = twm.add_mutually_exclusive_group(required=True)
    data.add_argument("--dataset", metavar="PATH", help="a thick collect dataset (npz: .npz episodes with image, action, reward, "
                      "is_first, is_terminal; or Minari)")
    data.add_argument("--collect", type=count_arg, metavar="N", help="first collect N steps with a random policy")
    add_preset(twm)
    twm.add_argument("--updates", type=count_arg, default=1000, help="training updates (default 1000)")
    twm.add_argument("--logdir", default="runs/world_model", help="logs, checkpoint and replay (default runs/world_model)")
    add_overrides(twm)
    add_seed(twm)
    add_device(twm)
    twm.add_argument("--checkpoint-every", type=count_arg, default=500)
    twm.add_argument("--overwrite", action="store_true", help="replace a run of another task/preset/dataset in --logdir")
    twm.set_defaults(run=run)


def run(args) -> int:
    from thick_agents.train_world_model import train_world_model

    result = train_world_model(args.env, args.preset, args.updates, args.logdir, args.dataset,
                               args.collect or 0, args.seed, args.device, parse_set(args.overrides),
                               checkpoint_every=args.checkpoint_every, overwrite=args.overwrite)
    print(f"world model: {result['checkpoint']}  (updates {result['updates']}, logs in {result['logdir']})")
    return 0
