"""``thick train``: an agent online (run folders, resume) or a planner offline on a dataset."""
from __future__ import annotations

from thick_agents.commands.common import add_device, add_overrides, add_preset, add_seed, count_arg, parse_set
from thick_agents.registry import algo_names


def register(sub) -> None:
    """Add this command's parser to the ``thick`` subparsers ``sub``."""
    tr = sub.add_parser("train", help="train an agent (rl-zoo-like: preset + --set overrides)")
    tr.add_argument("--algo", default="thick-dreamer", help=f"one of {', '.join(algo_names())}")
    tr.add_argument("--env", required=True, metavar="ID")
    add_preset(tr)
    tr.add_argument("--steps", type=count_arg, default=10_000, help="env steps (default 10000)")
    add_seed(tr)
    tr.add_argument("--logdir", default="runs/train")
    add_device(tr)
    tr.add_argument("--n-envs", type=count_arg, default=1)
    tr.add_argument("--eval-every", type=count_arg, default=2000, help="env steps between evaluations")
    tr.add_argument("--eval-episodes", type=count_arg, default=5)
    tr.add_argument("--checkpoint-every", type=count_arg, default=5000)
    add_overrides(tr)
    tr.add_argument("--resume", action="store_true", help="continue the run in --logdir from its newest checkpoint")
    tr.add_argument("--overwrite", action="store_true", help="replace the run that --logdir holds")
    tr.add_argument("--quiet", action="store_true", help="no progress bar, no stdout logs")
    tr.add_argument("--dataset", default=None, metavar="PATH",
                    help="a thick collect dataset (npz or Minari). Planners (planet, thick-planet): train the world "
                         "model offline on it, no env steps (--updates). Online agents (dreamer, thick-dreamer, "
                         "plan2explore, ...): start the replay with its episodes (copied into the run's replay/; the "
                         "dataset is only read), then learn online for --steps")
    tr.add_argument("--updates", type=count_arg, default=1000,
                    help="planners with --dataset: world-model updates (default 1000)")
    tr.set_defaults(run=run)


def run(args) -> int:
    from thick_agents.train import train_agent, train_offline

    from thick_agents.registry import spec

    if args.dataset and spec(args.algo).kind == "planner":
        result = train_offline(args.algo, args.env, args.dataset, args.preset, args.updates, args.seed, args.logdir,
                               args.device, parse_set(args.overrides), args.checkpoint_every,
                               progress_bar=not args.quiet, verbose=0 if args.quiet else 1, overwrite=args.overwrite)
        print(f"agent: {result['model']} ({result['updates']} offline updates on {result['dataset']})\n"
              f"evaluate it zero-shot: thick eval --model {result['model']} --episodes 5 --out {args.logdir}/eval\n"
              f"TensorBoard: tensorboard --logdir {args.logdir}")
        return 130 if result["interrupted"] else 0
    result = train_agent(args.algo, args.env, args.preset, args.steps, args.seed, args.logdir, args.device,
                         parse_set(args.overrides), args.n_envs, args.eval_every, args.eval_episodes,
                         args.checkpoint_every, args.resume, progress_bar=not args.quiet,
                         verbose=0 if args.quiet else 1, overwrite=args.overwrite, dataset=args.dataset)
    print(f"agent: {result['model']} ({result['steps']} steps, {result['updates']} updates)\n"
          f"replay: {result['replay']}\nlearning curve: {result['learning_curve']}\n"
          f"TensorBoard: tensorboard --logdir {args.logdir}")
    return 130 if result["interrupted"] else 0
