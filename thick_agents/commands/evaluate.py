"""``thick eval``: evaluate a saved agent (zero-shot for planners)."""
from __future__ import annotations

import json

from thick_agents.commands.common import add_device, add_overrides, add_seed, count_arg, parse_set


def register(sub) -> None:
    """Add this command's parser to the ``thick`` subparsers ``sub``."""
    ev = sub.add_parser("eval", help="evaluate a saved agent (zero-shot for planners); subgoal PNGs for THICK PlaNet")
    ev.add_argument("--model", required=True, metavar="PATH")
    ev.add_argument("--env", default=None, metavar="ID", help="default: the env the agent was made for")
    ev.add_argument("--episodes", type=count_arg, default=5)
    add_seed(ev)
    ev.add_argument("--out", default=None, metavar="DIR", help="write eval.json and subgoals_ep<k>.png here")
    ev.add_argument("--tensorboard", default=None, metavar="DIR", help="also log the subgoal strips to TensorBoard")
    ev.add_argument("--max-steps", type=count_arg, default=None)
    ev.add_argument("--stochastic", action="store_true", help="sample (MCTS root noise, actor sampling)")
    add_device(ev)
    add_overrides(ev, "change planner settings of the loaded agent, e.g. cem_candidates=200")
    ev.add_argument("--json", action="store_true", help="print one JSON object")
    ev.set_defaults(run=run)


def run(args) -> int:
    from thick_agents.evaluate import evaluate_agent
    from thick_agents.train import load_agent

    overrides = parse_set(args.overrides)
    agent = load_agent(args.model, device=args.device)
    if overrides:
        if not hasattr(agent, "set_planner"):
            raise ValueError(f"--set changes planner settings; a {type(agent).__name__} agent has no planner")
        agent.set_planner(**overrides)
    r = evaluate_agent(agent, args.env, args.episodes, args.seed, args.out, not args.stochastic, args.device,
                       args.max_steps, args.tensorboard, progress=not args.json)
    if args.json:
        print(json.dumps(r))
        return 0
    print(f"{r['algo']} on {r['env']}: return {r['mean_return']:.3f} ± {r['stderr']:.3f} (s.e., {r['episodes']} "
          f"episodes), success {r['success_rate']:.2f}, {r['s_per_action']:.3f} s/action")
    for png in r["subgoal_pngs"]:
        print(f"subgoals: {png}")
    return 0
