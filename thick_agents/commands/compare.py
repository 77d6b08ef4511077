"""``thick compare``: THICK Dreamer, DreamerV2, SB3 PPO and random at the same env-step budget."""
from __future__ import annotations

import json

from thick_agents.commands.common import add_device, add_overrides, add_preset, count_arg
from thick_agents.config import parse_overrides


def register(sub) -> None:
    """Add this command's parser to the ``thick`` subparsers ``sub``."""
    cp = sub.add_parser("compare", help="THICK Dreamer vs DreamerV2 vs SB3 PPO (vs random), same env-step budget")
    cp.add_argument("--env", default="thick/Corridor-v0", metavar="ID")
    cp.add_argument("--algo", action="append", dest="algos", metavar="ALGO",
                    help="thick-dreamer, dreamer, ppo, random (repeatable; default: all four)")
    cp.add_argument("--steps", type=count_arg, default=800, help="env steps per run (default 800)")
    cp.add_argument("--seeds", type=count_arg, default=3, help="seeds 0..K-1 per algorithm (default 3)")
    cp.add_argument("--episodes", type=count_arg, default=20, help="evaluation episodes per run (default 20)")
    add_preset(cp)
    add_overrides(cp, "world-model agents: override a field of the preset + CPU recipe")
    cp.add_argument("--out", default="runs/compare", metavar="DIR")
    add_device(cp)
    cp.add_argument("--json", action="store_true", help="print the result as one JSON object")
    cp.set_defaults(run=run)


def run(args) -> int:
    from thick_agents.compare import ALGOS, CPU_RECIPE, compare

    r = compare(args.env, args.algos or ALGOS, args.steps, tuple(range(args.seeds)), args.episodes, args.preset,
                {**CPU_RECIPE, **parse_overrides(args.overrides)}, args.out, args.device, progress=not args.json)
    if args.json:
        print(json.dumps({k: v for k, v in r.items() if k != "runs"}))
        return 0
    print(f"{r['env']}, {r['steps']} env steps per run, {r['episodes']} evaluation episodes:")
    for s in r["summary"]:
        print(f"  {s['algo']:>14}: success {s['success_rate']:.2f} ± {s['success_stderr']:.2f}, return "
              f"{s['mean_return']:.2f} ± {s['stderr']:.2f} (mean ± s.e., {s['n_seeds']} seeds), {s['train_s']:.0f} s/run")
    print(f"results: {r['json']}\nfigure:  {r['png']}")
    return 0
