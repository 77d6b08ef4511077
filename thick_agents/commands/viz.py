"""``thick viz contexts``: pictures of what a world model learned."""
from __future__ import annotations

from thick_agents.commands.common import add_seed, count_arg


def register(sub) -> None:
    """Add this command's parser to the ``thick`` subparsers ``sub``."""
    viz = sub.add_parser("viz", help="pictures of what a model learned")
    viz_sub = viz.add_subparsers(dest="viz", required=True)
    vc = viz_sub.add_parser("contexts", help="frames, contexts with change points, high-level predictions (Figs. 5/6)")
    vc.add_argument("--model", required=True, metavar="PATH",
                    help="a world_model.pt (thick train-world-model) or an agent zip (thick train's model.zip)")
    vc.add_argument("--env", required=True, metavar="ID")
    vc.add_argument("--steps", type=count_arg, default=16)
    vc.add_argument("--out", default="runs/contexts.png")
    add_seed(vc)
    vc.add_argument("--tensorboard", default=None, metavar="DIR", help="also log the figure to TensorBoard")
    vc.set_defaults(run=run)


def run(args) -> int:
    from thick_agents.viz.contexts import viz_contexts

    result = viz_contexts(args.model, args.env, args.out, args.steps, args.seed, tensorboard_dir=args.tensorboard)
    print(f"contexts figure: {result['png']} ({result['changes']} context changes in {result['steps']} steps)")
    return 0
