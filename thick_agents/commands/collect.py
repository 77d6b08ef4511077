"""``thick collect``: an offline dataset from an exploring policy."""
from __future__ import annotations

from thick_agents.commands.common import (add_device, add_overrides, add_preset, add_seed, count_arg, fraction_arg,
                                          parse_set)
from thick_agents.data.datasets import FORMATS


def register(sub) -> None:
    """Add this command's parser to the ``thick`` subparsers ``sub``."""
    co = sub.add_parser("collect", help="collect an offline dataset with an exploring policy")
    co.add_argument("--env", required=True, metavar="ID")
    co.add_argument("--steps", type=count_arg, required=True, help="env steps to collect")
    co.add_argument("--out", required=True, metavar="DIR", help="dataset folder (appended to if it exists)")
    co.add_argument("--explorer", default="sticky-random",
                    help="sticky-random (default), random, scripted (MiniHack) or plan2explore (a Plan2Explore agent "
                         "learning online; --preset/--set/--device are its; a second run on DIR continues the agent "
                         "from DIR/explorer-agent.zip)")
    co.add_argument("--image-size", type=count_arg, default=64, help="stored image size; match the preset's (cpu-small: 32)")
    co.add_argument("--repeat-prob", type=fraction_arg, default=0.8, help="sticky-random: probability to keep the last action")
    co.add_argument("--action-repeat", type=count_arg, default=1, dest="action_repeat",
                    help="plan2explore: its agent acts every R env steps; the dataset keeps every env step (default 1)")
    co.add_argument("--noise", type=fraction_arg, default=0.2, help="scripted: random-action probability")
    co.add_argument("--format", default="npz", choices=FORMATS,
                    help="npz (default: .npz episodes + dataset.json) or minari (a Minari dataset; DIR becomes its "
                         "datasets root, MINARI_DATASETS_PATH=DIR; needs the minari extra)")
    add_seed(co)
    add_preset(co)
    add_overrides(co, help="plan2explore: override a preset field of its agent (repeatable)")
    add_device(co)
    co.set_defaults(run=run)


def run(args) -> int:
    from thick_agents.data.datasets import collect_dataset

    explorer, overrides = args.explorer, parse_set(args.overrides)    # a bad --set fails whatever the explorer
    if explorer == "plan2explore":     # the learning explorer: --preset, --set and --device are its agent's
        from thick_agents.algorithms.plan2explore import Plan2ExploreExplorer

        explorer = Plan2ExploreExplorer(args.preset, overrides, args.device, action_repeat=args.action_repeat)
    elif args.action_repeat != 1:
        raise ValueError(f"an action repeat is the plan2explore explorer's setting, not {explorer!r}'s: "
                         f"leave it at 1, or collect with the plan2explore explorer")
    r = collect_dataset(args.env, args.steps, args.out, explorer, args.image_size, args.seed,
                        args.repeat_prob, args.noise, format=args.format)
    if r["format"] == "minari":
        print(f"dataset: Minari {r['dataset_id']} in {r['path']}  ({r['minari_episodes']} episodes, "
              f"{r['minari_steps']} steps, explorer {r['explorer']}, mean return of the new episodes "
              f"{r['mean_return']})\n  load it: MINARI_DATASETS_PATH={r['path']} python -c \"import minari; "
              f"minari.load_dataset('{r['dataset_id']}')\"  or  thick train --dataset {r['path']} ...")
    else:
        print(f"dataset: {r['path']}  ({r['episodes']} episodes, {r['steps']} steps, explorer {r['explorer']}, "
              f"mean return of the new episodes {r['mean_return']})")
    return 130 if r["interrupted"] else 0
