"""``thick compare``: THICK Dreamer, DreamerV2, SB3 PPO and random at the same env-step budget."""
from __future__ import annotations

import json

from thick_envs.common import MissingExtra
from thick_agents.commands.common import SUBGOAL_REWARDS, add_device, add_overrides, add_preset, count_arg, fail, parse_set


def register(sub) -> None:
    """Add this command's parser to the ``thick`` subparsers ``sub``."""
    cp = sub.add_parser("compare", help="THICK Dreamer vs DreamerV2 vs SB3 PPO (vs random), same env-step budget")
    cp.add_argument("--env", default="thick/Corridor-v0", metavar="ID")
    cp.add_argument("--algo", action="append", dest="algos", metavar="ALGO",
                    help="thick-dreamer, dreamer, director, plan2explore, ppo, ppo:features, ppo:subgoals, random "
                         "(repeatable; default: thick-dreamer, dreamer, ppo and random), or zoo:ppo (SB3 PPO "
                         "trained by rl-zoo3 from thick_agents/zoo/ppo.yml; needs pip install thick-toolkit[zoo])")
    cp.add_argument("--features", default=None, metavar="MODEL",
                    help="a trained world model (thick train-world-model's world_model.pt or logdir, or an agent "
                         "zip): ppo also runs on its ThickFeatures observations (row ppo:features)")
    cp.add_argument("--subgoals", action="store_true",
                    help="with --features: and on its ThickSubgoals observations (row ppo:subgoals)")
    cp.add_argument("--subgoal-bonus", type=float, default=None, metavar="B",
                    help="ppo:subgoals: reward B x sim(s_t, subgoal) once per reached subgoal (default 0)")
    cp.add_argument("--reach-threshold", type=float, default=None, metavar="S",
                    help="ppo:subgoals: a subgoal is reached at Eq. 24 similarity >= S (default 0.9)")
    cp.add_argument("--mcts-simulations", type=count_arg, default=None, metavar="N",
                    help="ppo:subgoals: MCTS simulations per subgoal plan (default: the world model's preset)")
    cp.add_argument("--require-progress", action="store_true", default=None,
                    help="ppo:subgoals: a subgoal that already holds where it is set is never reached (no bonus)")
    cp.add_argument("--subgoal-reward", choices=SUBGOAL_REWARDS, default=None,
                    help="ppo:subgoals: 'reach' (default: the bonus once per reached subgoal) or 'potential' "
                         "(B x (0.99 sim_t - sim_{t-1}) toward the shown subgoal at every step)")
    cp.add_argument("--steps", type=count_arg, default=800, help="env steps per run (default 800)")
    cp.add_argument("--seeds", type=count_arg, default=3, help="seeds 0..K-1 per algorithm (default 3)")
    cp.add_argument("--episodes", type=count_arg, default=20, help="evaluation episodes per run (default 20)")
    add_preset(cp)
    add_overrides(cp, "world-model agents: override a field of the preset + CPU recipe")
    cp.add_argument("--dataset", default=None, metavar="DIR",
                    help="a thick collect dataset of --env: every world-model agent's replay starts with it (the "
                         "paper's PinPad protocol); ppo and random learn without it")
    cp.add_argument("--out", default="runs/compare", metavar="DIR")
    cp.add_argument("--zoo-logs", default=None, metavar="DIR",
                    help="zoo:ppo: train nothing, evaluate the finished runs in this rl-zoo3 log folder "
                         "(python -m rl_zoo3.train ... -f DIR), one per seed")
    cp.add_argument("--zoo-conf", default=None, metavar="FILE",
                    help="zoo:ppo: rl-zoo3 hyper-parameter file (default: the shipped thick_agents/zoo/ppo.yml)")
    add_device(cp)
    add_backend(cp)
    cp.add_argument("--json", action="store_true", help="print the result as one JSON object")
    cp.set_defaults(run=run)


def add_backend(p) -> None:
    """--backend, --address, --cpus-per-trial (``thick compare`` and ``thick sweep``)."""
    p.add_argument("--backend", choices=("local", "ray"), default=None,
                   help="local: one run after another in this process (thick compare's default); ray: every run one "
                        "Ray Tune trial (needs pip install thick-toolkit[ray]; thick sweep's default unless its file "
                        "says backend: local)")
    p.add_argument("--address", default=None, metavar="ADDR",
                   help="--backend ray: join the running Ray cluster at ADDR (default: start Ray on this machine)")
    p.add_argument("--cpus-per-trial", type=count_arg, default=None, metavar="N",
                   help="--backend ray: CPUs (and torch threads) per trial (default 1)")


def check_backend(args, backend: str) -> None:
    """--address / --cpus-per-trial only mean something with the ray backend."""
    if backend != "ray":
        given = [flag for flag, value in (("--address", args.address), ("--cpus-per-trial", args.cpus_per_trial))
                 if value is not None]
        if given:
            raise ValueError(f"{' and '.join(given)} {'needs' if len(given) == 1 else 'need'} --backend ray")


def run(args) -> int:
    from thick_agents.ray_tune import TrialsUnfinished
    from thick_agents.compare import CPU_RECIPE, DEFAULT_ALGOS, compare

    backend = args.backend or "local"
    check_backend(args, backend)
    try:
        r = compare(args.env, args.algos or DEFAULT_ALGOS, args.steps, tuple(range(args.seeds)), args.episodes, args.preset,
                    {**CPU_RECIPE, **parse_set(args.overrides)}, args.out, args.device, progress=not args.json,
                    backend=backend, address=args.address, cpus_per_trial=args.cpus_per_trial or 1,
                    zoo_logs=args.zoo_logs, zoo_conf=args.zoo_conf, dataset=args.dataset, wrapper=wrapper_args(args))
    except (MissingExtra, TrialsUnfinished) as exc:  # no ray extra; trials failed or stopped (rows kept)
        return fail("compare", exc)
    return report(args, r)


def wrapper_args(args) -> dict | None:
    """``compare``'s ``wrapper`` from --features, --subgoals and the subgoal options."""
    options = {"subgoal_bonus": args.subgoal_bonus, "reach_threshold": args.reach_threshold,
               "simulations": args.mcts_simulations, "require_progress": args.require_progress,
               "subgoal_reward": args.subgoal_reward}
    if args.features is None:
        given = [f"--{k.replace('_', '-')}" for k, v in options.items() if v is not None] + ["--subgoals"] * args.subgoals
        if given:
            raise ValueError(f"{', '.join(given)}: give the world model with --features MODEL")
        return None
    return {"model": args.features, "subgoals": args.subgoals, **{k: v for k, v in options.items() if v is not None}}


def report(args, r: dict) -> int:
    """The comparison's summary: one JSON object with --json, else a line per (algo, overrides)."""
    if args.json:
        print(json.dumps({k: v for k, v in r.items() if k != "runs"}))
        return 0
    print(format_report(r))
    return 0


def _ci(lo_hi) -> str:
    return f"[{lo_hi[0]:.2f}, {lo_hi[1]:.2f}]"


def format_report(r: dict) -> str:
    """The printed table: per algorithm success and return (mean ± s.e.), the return's IQM with
    its 95 % CI, then P(X > Y) for each pair."""
    from thick_agents.compare import group_label

    lines = [f"{r['env']}, {r['steps']} env steps per run, {r['episodes']} evaluation episodes "
             "(score: a run's mean evaluation return):",
             f"  {'algo':>14}  seeds  {'success (mean ± s.e.)':>21}  {'return (mean ± s.e.)':>20}  "
             f"{'return IQM [95% CI]':>22}  s/run"]
    for s in r["summary"]:
        iqm = f"{s['iqm']:.2f} {_ci(s['iqm_ci95'])}" if s.get("iqm_ci95") is not None else "–"
        lines.append(f"  {group_label(s):>14}  {s['n_seeds']:>5}  {s['success_rate']:>12.2f} ± "
                     f"{s['success_stderr']:<6.2f}  {s['mean_return']:>11.2f} ± {s['stderr']:<6.2f}  {iqm:>22}  "
                     f"{s['train_s']:>5.0f}")
    note = r.get("statistics") or {}
    if r.get("probability_of_improvement"):
        lines.append(f"probability of improvement P(X > Y) [95% CI] (stratified bootstrap, {note.get('reps')} reps):")
        for key, v in r["probability_of_improvement"].items():
            x, y = key.split(">", 1)
            lines.append(f"  P({x} > {y}) = {v['p']:.2f} {_ci(v['ci95'])}")
    elif note.get("note"):
        lines.append(note["note"])
    lines.append(f"results: {r['json']}\nfigure:  {r['png']}")
    return "\n".join(lines)
