"""The ``thick`` command (also ``python -m thick_agents``).

    thick demo  [--out DIR] [--steps N]             train THICK Dreamer on thick/Corridor-v0, evaluate vs random,
                                                    write curves, context PNG, checkpoint, task contact sheet
    thick compare --env ID [--algo A ...] [--steps N] [--seeds K] [--out DIR] [--json]   same-budget comparison
    thick compare ... --backend ray [--address ADDR] [--cpus-per-trial N]   every run one Ray Tune trial
    thick sweep --config sweep.yaml [--out DIR] [--backend ray|local]      a grid of preset overrides x algos x seeds
    thick train --algo {thick-dreamer,dreamer,thick-planet,planet} --env ID --preset P --steps N --seed S --logdir DIR
                [--resume | --overwrite]                       (a run survives kill -9: --resume continues it)
    thick train --algo {thick-planet,planet} --env ID --dataset PATH --updates U   (offline, zero-shot set-up)
    thick collect --env ID --steps N --out DIR [--explorer sticky-random|random|scripted]
    thick eval --model PATH [--env ID] [--episodes N] [--out DIR] [--json]
    thick enjoy --model PATH [--env ID] [--episodes N] [--out FILE.gif]
    thick train-world-model --env ID (--dataset PATH | --collect N) --preset P --updates U
    thick viz contexts --model world_model.pt --env ID [--steps N] [--out PNG]
    thick config show [PRESET] [--set KEY=VALUE ...] [--json]   the resolved hyper-parameters
    thick bench env [--env ID ...] [--steps N] [--json]
    thick bench world-model [--preset P ...] [--updates N] [--json]
    thick bench update [--algo A ...] [--preset P ...] [--json]
    thick bench floor [--preset P ...] [--algo A ...] [--device D] [--updates N] [--json]
    thick bench contexts --env ID [--steps N] [--updates U] [--noise P] [--json]
    thick bench plan [--algo planet --algo thick-planet] [--preset P] [--env ID] [--steps N] [--json]
    thick bench zero-shot [--env ID ...] [--steps N] [--updates U] [--episodes E] [--planner K=V ...] [--json]
"""
from __future__ import annotations

import argparse
import sys

from thick_agents.commands import COMMANDS
from thick_agents.commands.common import USER_ERRORS, Parser, command_line_warnings, fail, fail_disk_full
from thick_agents.errors import as_disk_full


def _build_parser() -> argparse.ArgumentParser:
    """The ``thick`` parser: each command module in ``thick_agents/commands`` adds its own
    subparser and sets ``run``, the function that carries it out."""
    parser = Parser(prog="thick", description="THICK hierarchical world models toolkit")
    sub = parser.add_subparsers(dest="command", required=True)
    for command in COMMANDS:
        command.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = _build_parser().parse_args(argv)
    sub = getattr(args, "bench", None) or getattr(args, "viz", None) or getattr(args, "config", None)
    name = " ".join(filter(None, [args.command, sub]))
    try:
        with command_line_warnings():
            return args.run(args)
    except Exception as exc:
        full = as_disk_full(exc)
        if full is not None:   # a write found no space, whichever writer wrapped it: one line
            return fail_disk_full(name, full)
        if isinstance(exc, USER_ERRORS):
            return fail(name, exc)
        raise
    except BrokenPipeError:  # `thick ... | head`: the reader went away
        sys.stderr.close()
        return 0
    except KeyboardInterrupt:  # outside the loops that save on Ctrl-C: nothing was under way
        print(f"thick {name}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
