"""``thick config show``: a preset's resolved hyper-parameters (nested by section)."""
from __future__ import annotations

import json

from thick_agents.commands.common import add_overrides, parse_set


def register(sub) -> None:
    """Add this command's parser to the ``thick`` subparsers ``sub``."""
    conf = sub.add_parser("config", help="show a preset's resolved hyper-parameters")
    conf_sub = conf.add_subparsers(dest="config", required=True)
    cshow = conf_sub.add_parser("show", help="print every field of PRESET (with --set overrides applied) as YAML, "
                                             "nested by section")
    cshow.add_argument("preset", nargs="?", default="cpu-small", help="cpu-small (default), minihack, pinpad, multiworld")
    add_overrides(cshow)
    out = cshow.add_mutually_exclusive_group()
    out.add_argument("--json", action="store_true", help="print one JSON object instead")
    out.add_argument("--docs", action="store_true", help="each field's one-line doc as a comment after it")
    cshow.set_defaults(run=run)


def run(args) -> int:
    from thick_agents.config import field_docs, load_preset

    cfg = load_preset(args.preset, **parse_set(args.overrides)).to_dict()
    if args.json:
        print(json.dumps(cfg))
    elif args.docs:
        print(_commented_yaml(cfg, field_docs()))
    else:
        import yaml

        print(yaml.safe_dump(cfg, sort_keys=False, allow_unicode=True).rstrip())
    return 0


def _commented_yaml(cfg: dict, docs: dict) -> str:
    """``cfg`` as YAML, one field per line with its doc as a trailing comment (still valid YAML)."""
    import yaml

    lines = [f"name: {cfg['name']}"]
    for section, values in cfg.items():
        if section == "name":
            continue
        lines.append(f"{section}:")
        for key, value in values.items():
            text = yaml.safe_dump({key: value}, default_flow_style=True, allow_unicode=True).strip()[1:-1]
            lines.append(f"  {text:<34} # {docs[section][key]}")
    return "\n".join(lines)
