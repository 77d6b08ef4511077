"""``thick config show``: a preset's resolved hyper-parameters."""
from __future__ import annotations

from thick_agents.commands.common import add_overrides
import json

from thick_agents.config import parse_overrides


def register(sub) -> None:
    """Add this command's parser to the ``thick`` subparsers ``sub``."""
    conf = sub.add_parser("config", help="show a preset's resolved hyper-parameters")
    conf_sub = conf.add_subparsers(dest="config", required=True)
    cshow = conf_sub.add_parser("show", help="print every field of PRESET (with --set overrides applied) as YAML")
    cshow.add_argument("preset", nargs="?", default="cpu-small", help="cpu-small (default), minihack, pinpad, multiworld")
    add_overrides(cshow)
    cshow.add_argument("--json", action="store_true", help="print one JSON object instead")
    cshow.set_defaults(run=run)


def run(args) -> int:
    import yaml

    from thick_agents.config import load_preset

    cfg = load_preset(args.preset, **parse_overrides(args.overrides)).to_dict()
    print(json.dumps(cfg) if args.json else yaml.safe_dump(cfg, sort_keys=False).rstrip())
    return 0
