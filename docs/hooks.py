"""MkDocs hooks: the reference pages that are generated from the code at build time.

A page holds a marker comment where a generated part goes:

``<!-- thick:config-reference -->``
    every section of ``thick_agents.config`` (``SECTIONS``): field, type, default, constraints,
    the one-line doc, and the value each preset file sets where it differs from the default.
``<!-- thick:cli-reference -->``
    every ``thick`` command and subcommand, from the argparse parsers that ``thick`` itself builds
    (``thick_agents.cli._build_parser``): usage, description and each option with its default.

Nothing is written to ``docs/``: the markdown is replaced in memory, so the pages can never be
stale. The build needs no network.
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # the checkout's own package, also when it is not installed
    sys.path.insert(0, str(ROOT))

CONFIG_MARKER = "<!-- thick:config-reference -->"
CLI_MARKER = "<!-- thick:cli-reference -->"


def _cell(text: object) -> str:
    """Text safe inside a markdown table cell."""
    return str(text).replace("|", "\\|").replace("\n", " ").strip()


def _code(value: object) -> str:
    return "`" + repr(value).replace("|", "\\|").replace("`", "'") + "`"


# ----------------------------------------------------------------------------- configuration
def _constraints(f: dataclasses.Field) -> str:
    meta, kind = f.metadata, str(f.type)
    parts = []
    if meta.get("choices") is not None:
        return "one of " + ", ".join(f"`{c}`" for c in meta["choices"])
    if kind == "int":
        low = meta.get("minimum") if meta.get("minimum") is not None else 0
        parts.append(f">= {low}")
    elif kind == "float":
        parts.append("in [0, 1]" if meta.get("unit") else "> 0" if meta.get("positive") else ">= 0")
    return "; ".join(parts)


def config_reference() -> str:
    from thick_agents.config import SECTIONS, available_presets, preset_overlay

    overlays = {name: preset_overlay(name) for name in available_presets()}
    lines = []
    for section, cls in SECTIONS.items():
        doc = (cls.__doc__ or "").strip().splitlines()[0] if cls.__doc__ else ""
        lines += [f"## `{section}`", "", f"`{cls.__module__}.{cls.__name__}`" + (f": {doc}" if doc else ""), "",
                  "| field | type | default | allowed | presets | doc |", "|---|---|---|---|---|---|"]
        for f in dataclasses.fields(cls):
            presets = [f"{name}: {_code(ov[section][f.name])}" for name, ov in overlays.items()
                       if f.name in (ov.get(section) or {})]
            lines.append("| " + " | ".join([
                f"`{f.name}`", _cell(f"`{f.type}`"), _code(f.default), _cell(_constraints(f)),
                "<br>".join(presets), _cell(f.metadata.get("doc", "")),
            ]) + " |")
        lines.append("")
    return "\n".join(lines)


# ----------------------------------------------------------------------------- command line
def _option_rows(parser: argparse.ArgumentParser) -> list[str]:
    formatter = parser._get_formatter()
    rows = []
    for action in parser._actions:
        if isinstance(action, (argparse._HelpAction, argparse._SubParsersAction)):
            continue
        if action.help == argparse.SUPPRESS:
            continue
        name = ", ".join(f"`{s}`" for s in action.option_strings) or f"`{action.dest}` (positional)"
        if action.option_strings and action.nargs != 0:
            metavar = formatter._format_args(action, action.dest.upper())
            name += f" `{metavar}`"
        default = action.default
        shown = "" if default in (None, argparse.SUPPRESS) or action.nargs == 0 else _code(default)
        if action.required:
            shown = "required"
        choices = ", ".join(f"`{c}`" for c in action.choices) if action.choices else ""
        help_text = formatter._expand_help(action) if action.help else ""
        rows.append("| " + " | ".join([_cell(name), shown, _cell(choices), _cell(help_text)]) + " |")
    return rows


def _subparsers(parser: argparse.ArgumentParser):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return action.choices
    return {}


def _command_section(name: str, parser: argparse.ArgumentParser, level: int) -> list[str]:
    usage = parser.format_usage().strip().removeprefix("usage: ")
    lines = [f"{'#' * level} `{name}`", ""]
    if parser.description:
        lines += [parser.description.strip(), ""]
    lines += ["```text", usage, "```", ""]
    rows = _option_rows(parser)
    if rows:
        lines += ["| option | default | choices | what |", "|---|---|---|---|", *rows, ""]
    for sub_name, sub in _subparsers(parser).items():
        lines += _command_section(f"{name} {sub_name}", sub, min(level + 1, 4))
    return lines


def cli_reference() -> str:
    from thick_agents.cli import _build_parser

    parser = _build_parser()
    lines = []
    for name, sub in _subparsers(parser).items():
        lines += _command_section(f"thick {name}", sub, 2)
    return "\n".join(lines)


# ----------------------------------------------------------------------------- the hook
def on_page_markdown(markdown: str, page, config, files) -> str:
    if CONFIG_MARKER in markdown:
        markdown = markdown.replace(CONFIG_MARKER, config_reference())
    if CLI_MARKER in markdown:
        markdown = markdown.replace(CLI_MARKER, cli_reference())
    return markdown
