"""Fuzz of the ``thick`` command: every subcommand with bad input exits 2 with one line on
stderr and no traceback.

The cases are generated from the parser itself, so a new subcommand or flag is fuzzed
without a change here: for each subcommand, (a) no arguments where some are required,
then for each typed flag (b) a value of the wrong type and (c) one out of range, for each
``--set`` (d) an unknown field, a wrong type and a value out of range, and for each flag
that reads a file or folder (e) a missing path and (f) a path of the wrong kind."""
from __future__ import annotations

import argparse

import pytest

from thick_agents import cli
from thick_agents.commands import common

ENV = "thick/Corridor-v0"


def _leaves(parser: argparse.ArgumentParser, prefix=()):
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        yield prefix, parser
        return
    for name, child in subs[0].choices.items():
        yield from _leaves(child, prefix + (name,))


LEAVES = dict(_leaves(cli._build_parser()))
# The least each subcommand needs to get past argparse (its required flags, with valid values).
REQUIRED = {
    ("train",): ["--env", ENV], ("collect",): ["--env", ENV, "--steps", "5", "--out", "{tmp}/data"],
    ("eval",): ["--model", "{tmp}/agent.zip"], ("enjoy",): ["--model", "{tmp}/agent.zip"],
    ("train-world-model",): ["--env", ENV, "--collect", "5", "--logdir", "{tmp}/wm"],
    ("viz", "contexts"): ["--model", "{tmp}/wm.pt", "--env", ENV],
}
# Flags that read an existing file or folder, with the minimal other flags to reach the read.
READS = {
    ("eval",): ("--model", []), ("enjoy",): ("--model", []), ("viz", "contexts"): ("--model", ["--env", ENV]),
    ("train",): ("--dataset", ["--algo", "planet", "--env", ENV, "--logdir", "{tmp}/run"]),
    ("train-world-model",): ("--dataset", ["--env", ENV, "--logdir", "{tmp}/wm"]),
    ("compare",): ("--zoo-logs", ["--algo", "zoo:ppo", "--out", "{tmp}/cmp"]),
    ("sweep",): ("--config", []),
}
BAD_VALUES = {common.count_arg: ("abc", "0"), common.seed_arg: ("x1", "-1"), common.fraction_arg: ("half", "1.5")}


def _cases():
    for path, parser in LEAVES.items():
        required = [a for a in parser._actions if a.required]
        base = REQUIRED.get(path, [])
        if required:
            yield pytest.param(path, [], id=f"{' '.join(path)}:missing-required")
        for action in parser._actions:
            flag = action.option_strings[-1] if action.option_strings else None
            if flag is None:
                continue
            for kind, value in zip(("wrong-type", "out-of-range"), BAD_VALUES.get(action.type, ())):
                yield pytest.param(path, base + [flag, value], id=f"{' '.join(path)}:{flag}:{kind}")
            if action.dest == "overrides":
                for kind, value in (("unknown-field", "nope=1"), ("wrong-type", "batch_size=abc"),
                                    ("out-of-range", "batch_size=0"), ("no-value", "batch_size")):
                    yield pytest.param(path, base + [flag, value], id=f"{' '.join(path)}:--set:{kind}")
        if path in READS:
            flag, others = READS[path]
            yield pytest.param(path, others + [flag, "{tmp}/missing"], id=f"{' '.join(path)}:{flag}:missing-path")
            yield pytest.param(path, others + [flag, "{tmp}/notes.txt"], id=f"{' '.join(path)}:{flag}:wrong-kind")


def test_every_subcommand_runs_a_function():
    import types

    for path, parser in LEAVES.items():
        assert isinstance(parser.get_default("run"), types.FunctionType), path


def test_every_subcommand_is_fuzzed():
    assert {p[0] for p in LEAVES} >= {"demo", "train", "compare", "collect", "eval", "enjoy", "train-world-model",
                                      "viz", "bench"}
    assert len(LEAVES) >= 14


@pytest.mark.parametrize("path, args", list(_cases()))
def test_bad_input_exits_2_with_one_line_and_no_traceback(path, args, tmp_path, capsys):
    (tmp_path / "notes.txt").write_text("not a model, not a dataset\n")
    argv = list(path) + [a.replace("{tmp}", str(tmp_path)) for a in args]
    try:
        code = cli.main(argv)
    except SystemExit as exit_:  # argparse
        code = exit_.code
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip() and "\r" not in line]
    assert code == 2, (argv, err)
    assert len(lines) == 1, (argv, err)
    assert "Traceback" not in err and lines[0].startswith("thick "), (argv, err)
