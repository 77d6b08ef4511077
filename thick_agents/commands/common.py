"""What every ``thick`` command shares: one-line argparse errors, typed counts, the common
options, the output of results, and the library's messages in the command line's words."""
from __future__ import annotations

import argparse
import ast
import contextlib
import json
import re
import sys
import warnings

from thick_envs.common import MissingExtra

from thick_agents.config import parse_overrides
from thick_agents.errors import RunWarning

# Errors that are the user's to fix (bad id, preset, field, file; a missing optional extra, whose
# message names it): one line, exit code 2.
SUBGOAL_REWARDS = ("reach", "potential")  # thick_agents.sb3.wrappers' (not imported: the CLI stays light to start)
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


# The library's errors name Python parameters, as a library user passes them: ``image_size=32``,
# ``overwrite=True``, ``logdir=...`` (any value), preset fields as ``overrides={'image_size': 32}``.
# On the command line they read as the flags that set those parameters: ``--image-size 32``,
# ``--overwrite``, ``--logdir``, ``--set image_size=32``.
FLAGS = {
    "algo": "--algo", "algos": "--algo", "backend": "--backend", "collect": "--collect",
    "cpus_per_trial": "--cpus-per-trial", "dataset": "--dataset", "env_id": "--env",
    "eval_episodes": "--eval-episodes", "format": "--format", "image_size": "--image-size", "logdir": "--logdir",
    "out": "--out", "overrides": "--set", "overwrite": "--overwrite", "preset": "--preset", "resume": "--resume",
    "seed": "--seed", "zoo_conf": "--zoo-conf", "zoo_logs": "--zoo-logs",
}
# Python names in library messages that a command names otherwise.
PHRASES = {
    "thick_agents.config.field_docs() lists them": "`thick config show --docs` lists them",
    "thick_envs.ENV_IDS + thick_envs.EXTRA_IDS list them": "`thick bench env` lists them",
    "wrapper={'model': PATH}": "--features MODEL",
}
# name=value, not inside a longer name or a --set/--planner pair (those are already the command line's)
_PARAMETER = re.compile(r"(?<![\w.\-])(?<!--set )(?<!--planner )(?P<name>[a-z_]+)="
                        r"(?P<value>\.\.\.|'[^']*'|\"[^\"]*\"|\[[^\]]*\]|\{[^}]*\}|[^\s,;)]+)")


def _flag(match: re.Match) -> str:
    name, value = match["name"], match["value"]
    if name not in FLAGS:
        return match[0]
    flag, tail = FLAGS[name], ""
    if value[0] not in "'\"[{.":
        tail = value[len(value.rstrip(".:")):]           # the sentence's punctuation, not the value's
        value = value[:len(value) - len(tail)]
    if value in ("...", "True"):
        return flag + tail
    try:
        literal = ast.literal_eval(value)
    except (ValueError, SyntaxError):
        literal = value
    if name == "overrides" and isinstance(literal, dict):
        return " ".join(f"--set {k}={'...' if v is Ellipsis else v}" for k, v in literal.items()) + tail
    if isinstance(literal, list):
        return " ".join(f"{flag} {v}" for v in literal) + tail
    return f"{flag} {literal}{tail}"


def cli_message(text: str) -> str:
    """A library message as the command line says it (``FLAGS``, ``PHRASES``)."""
    for python, command in PHRASES.items():
        text = text.replace(python, command)
    return _PARAMETER.sub(_flag, text)


def parse_set(pairs: list[str] | None, flag: str = "--set") -> dict:
    """``--set KEY=VALUE`` pairs (or another flag's) -> overrides; errors name the flag."""
    return parse_overrides(pairs, what=flag)


def fail(command: str, exc: Exception) -> int:
    text = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc  # KeyError's str() adds quotes
    print(f"thick {command}: {cli_message(str(text))}", file=sys.stderr)
    return 2


def fail_disk_full(command: str, exc: Exception) -> int:
    """A write found no space: its one line, exit code 2. Whatever a library left open and
    unflushed (a writer cut short) fails again when Python closes it at exit; those second
    failures say nothing new, and are not printed."""
    import gc

    from thick_agents.errors import disk_full_cause

    previous = sys.unraisablehook

    def quiet(unraisable):
        if disk_full_cause(unraisable.exc_value) is None:
            previous(unraisable)

    sys.unraisablehook = quiet
    code = fail(command, exc)
    gc.collect()
    return code


@contextlib.contextmanager
def command_line_warnings():
    """Within it, every ``RunWarning`` of the library prints as one line, each time, in the
    command line's words (``warning: ...``); other warnings print as Python prints them."""
    with warnings.catch_warnings():
        original = warnings.showwarning

        def show(message, category, filename, lineno, file=None, line=None):
            if issubclass(category, RunWarning):
                print(f"warning: {cli_message(str(message))}", file=sys.stderr, flush=True)
            else:
                original(message, category, filename, lineno, file, line)

        warnings.simplefilter("always", RunWarning)
        warnings.showwarning = show
        yield
