"""What every ``thick`` command shares: one-line argparse errors, typed counts, the common
options and the output of results."""
from __future__ import annotations

import argparse
import json
import sys

from thick_envs.common import MissingExtra

# Errors that are the user's to fix (bad id, preset, field, file; a missing optional extra, whose
# message names it): one line, exit code 2.
USER_ERRORS = (KeyError, TypeError, ValueError, FileNotFoundError, MissingExtra)


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors: ``thick train: error: ... (see thick train --help)``."""

    def error(self, message: str):
        print(f"{self.prog}: error: {message} (see {self.prog} --help)", file=sys.stderr)
        raise SystemExit(2)


def _typed(text: str, convert, expected: str, ok, out_of_range: str):
    """``convert(text)``, or argparse's one-line error naming what was expected."""
    try:
        value = convert(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}") from None
    if not ok(value):
        raise argparse.ArgumentTypeError(f"{out_of_range}, got {value}")
    return value


def count_arg(text: str) -> int:
    """A number of things (steps, updates, episodes, envs): an integer >= 1."""
    return _typed(text, int, "an integer >= 1", lambda v: v >= 1, "must be at least 1")


def seed_arg(text: str) -> int:
    """A random seed: an integer >= 0."""
    return _typed(text, int, "an integer >= 0", lambda v: v >= 0, "a seed must be >= 0")


def fraction_arg(text: str) -> float:
    """A probability or fraction: a number in [0, 1]."""
    return _typed(text, float, "a number in [0, 1]", lambda v: 0.0 <= v <= 1.0, "must lie in [0, 1]")


def add_seed(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seed", type=seed_arg, default=0, help="random seed, an integer >= 0 (default 0)")


def add_device(p: argparse.ArgumentParser) -> None:
    p.add_argument("--device", default="auto", help="auto (CUDA when present), cpu, cuda, ...")


def add_preset(p: argparse.ArgumentParser, default: str = "cpu-small") -> None:
    p.add_argument("--preset", default=default,
                   help=f"hyper-parameter preset: cpu-small, minihack, pinpad, multiworld (default {default}; "
                        f"`thick config show P` prints one)")


def add_overrides(p: argparse.ArgumentParser, help: str = "override a preset field (repeatable)") -> None:
    p.add_argument("--set", action="append", dest="overrides", metavar="KEY=VALUE", help=help)


def add_run_options(p: argparse.ArgumentParser, json_help: str = "print one JSON object") -> None:
    """The options every benchmark shares: --seed, --device, --set KEY=VALUE, --json."""
    add_seed(p)
    add_device(p)
    add_overrides(p)
    p.add_argument("--json", action="store_true", help=json_help)


def emit(args, result: dict, rows: str, line) -> int:
    """One JSON object with --json, else one formatted line per result row."""
    if args.json:
        print(json.dumps(result))
    else:
        for row in result[rows]:
            print(line(row))
    return 0


def fail(command: str, exc: Exception) -> int:
    text = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc  # KeyError's str() adds quotes
    print(f"thick {command}: {text}", file=sys.stderr)
    return 2
