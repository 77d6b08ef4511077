"""``thick sweep --config sweep.yaml``: every (grid point, algo, seed) one run, by default one Ray
Tune trial; the rows land in ``<out>/compare.json`` as ``thick compare`` writes them."""
from __future__ import annotations

from thick_envs.common import MissingExtra
from thick_agents.commands.common import fail


def register(sub) -> None:
    """Add this command's parser to the ``thick`` subparsers ``sub``."""
    from thick_agents.commands.compare import add_backend

    sp = sub.add_parser("sweep", help="a grid of preset overrides x algos x seeds from one YAML file (Ray Tune trials)")
    sp.add_argument("--config", required=True, metavar="YAML", dest="sweep_file",
                    help="the sweep file (keys: see thick_agents/sweep.py; examples/sweeps/thick_beta.yaml)")
    sp.add_argument("--out", default=None, metavar="DIR", help="instead of the file's out:")
    add_backend(sp)
    sp.add_argument("--json", action="store_true", help="print the result as one JSON object")
    sp.set_defaults(run=run)


def run(args) -> int:
    from thick_agents.commands.compare import check_backend, report
    from thick_agents.ray_tune import TrialsUnfinished
    from thick_agents.sweep import read_sweep, run_sweep

    sweep = read_sweep(args.sweep_file)
    given = {"out": args.out, "backend": args.backend, "address": args.address, "cpus_per_trial": args.cpus_per_trial}
    sweep.update({k: v for k, v in given.items() if v is not None})
    check_backend(args, sweep["backend"])
    if sweep["backend"] != "ray" and (sweep["address"] is not None or sweep["cpus_per_trial"] != 1):
        raise ValueError(f"{args.sweep_file}: address and cpus_per_trial need backend: ray")
    try:
        r = run_sweep(sweep, progress=not args.json)
    except (MissingExtra, TrialsUnfinished) as exc:  # no ray extra; trials failed or stopped (rows kept)
        return fail("sweep", exc)
    return report(args, r)
