"""``thick enjoy``: watch a saved agent (an animated GIF)."""
from __future__ import annotations

from thick_agents.commands.common import add_device, add_seed, count_arg


def register(sub) -> None:
    """Add this command's parser to the ``thick`` subparsers ``sub``."""
    en = sub.add_parser("enjoy", help="watch a saved agent; writes an animated GIF")
    en.add_argument("--model", required=True, metavar="PATH")
    en.add_argument("--env", default=None, metavar="ID", help="default: the env the agent was trained on")
    en.add_argument("--episodes", type=count_arg, default=1)
    en.add_argument("--out", default=None, metavar="FILE.gif")
    add_seed(en)
    en.add_argument("--stochastic", action="store_true", help="sample actions instead of the mode")
    en.add_argument("--max-steps", type=count_arg, default=None)
    add_device(en)
    en.set_defaults(run=run)


def run(args) -> int:
    from thick_agents.train import enjoy

    result = enjoy(args.model, args.env, args.episodes, args.out, args.seed, not args.stochastic,
                   args.device, args.max_steps)
    print(f"returns: {[round(r, 3) for r in result['returns']]}" + (f"\nGIF: {result['gif']}" if result["gif"] else ""))
    return 0
