"""The ``thick`` command (also ``python -m thick_agents``).

    thick demo  [--out DIR] [--env ID ...]          random episodes -> contact sheet + step rates
    thick bench env [--env ID ...] [--steps N] [--json]
"""
from __future__ import annotations

import argparse
import json
import sys


def _build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="thick", description="THICK hierarchical world models toolkit")
    sub = parser.add_subparsers(dest="command", required=True)

    demo = sub.add_parser("demo", help="play every registered task with a random policy; write a contact sheet")
    demo.add_argument("--out", default="runs/demo", help="output folder (default: runs/demo)")
    demo.add_argument("--env", action="append", dest="env_ids", metavar="ID", help="only this task (repeatable)")
    demo.add_argument("--seed", type=int, default=0)
    demo.add_argument("--max-steps", type=int, default=None, help="cap each episode at N steps")

    bench = sub.add_parser("bench", help="benchmarks; each prints one JSON object with --json")
    bench_sub = bench.add_subparsers(dest="bench", required=True)
    benv = bench_sub.add_parser("env", help="steps/s of each task next to its raw backend")
    benv.add_argument("--env", action="append", dest="env_ids", metavar="ID", help="only this task (repeatable)")
    benv.add_argument("--steps", type=int, default=300, help="steps per round (default 300)")
    benv.add_argument("--rounds", type=int, default=3, help="alternating raw/wrapped rounds; best kept (default 3)")
    benv.add_argument("--json", action="store_true", help="print one JSON object (no progress bar)")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = _build_parser().parse_args(argv)
    if args.command == "demo":
        from thick_agents.demo import run_demo

        run_demo(out=args.out, env_ids=args.env_ids, seed=args.seed, max_steps=args.max_steps)
        return 0
    if args.command == "bench" and args.bench == "env":
        from benchmarks.env_bench import run

        try:
            result = run(args.env_ids, steps=args.steps, rounds=args.rounds, progress=not args.json)
        except ValueError as exc:
            print(f"thick bench env: {exc}", file=sys.stderr)
            return 2
        if args.json:
            print(json.dumps(result))
        else:
            for row in result["envs"]:
                print(f"{row['id']:32s} raw {row['raw_steps_per_s']:8.1f}/s  env {row['steps_per_s']:8.1f}/s  "
                      f"overhead x{row['overhead']:.3f}")
        return 0
    return 2


if __name__ == "__main__":
    raise SystemExit(main())
