"""``thick demo``: the main job (THICK Dreamer on the corridor, the contexts figure, THICK PlaNet
zero-shot on KeyCorridor-L2, the task sheet)."""
from __future__ import annotations

from thick_agents.commands.common import add_seed, count_arg


def register(sub) -> None:
    """Add this command's parser to the ``thick`` subparsers ``sub``."""
    demo = sub.add_parser("demo", help="the main job: THICK Dreamer learns thick/Corridor-v0 on CPU (~10 min), "
                                       "evaluated against random; plus a contact sheet of every task")
    demo.add_argument("--out", default="runs/demo", help="output folder (default: runs/demo)")
    demo.add_argument("--steps", type=count_arg, default=None, help="training env steps (default 800)")
    demo.add_argument("--train-env", default=None, metavar="ID", help="task to train on (default thick/Corridor-v0)")
    demo.add_argument("--eval-episodes", type=count_arg, default=50)
    demo.add_argument("--contexts-steps", type=count_arg, default=None,
                      help="KeyCorridor-L2 scripted env steps for the contexts figure (default 3000)")
    demo.add_argument("--contexts-updates", type=count_arg, default=None,
                      help="world-model updates for the contexts figure (default 1000)")
    demo.add_argument("--planning-episodes", type=count_arg, default=None,
                      help="zero-shot KeyCorridor-L2 episodes of THICK PlaNet on the contexts model (default 3)")
    demo.add_argument("--no-tasks", action="store_true", help="skip the random-episode contact sheet of every task")
    demo.add_argument("--env", action="append", dest="env_ids", metavar="ID",
                      help="contact sheet: only this task (repeatable)")
    add_seed(demo)
    demo.add_argument("--max-steps", type=count_arg, default=None, help="contact sheet: cap each episode at N steps")
    demo.set_defaults(run=run)


def run(args) -> int:
    from thick_agents.demo import CONTEXTS_STEPS, CONTEXTS_UPDATES, DEMO_ENV, DEMO_STEPS, PLANNING_EPISODES, run_demo

    r = run_demo(out=args.out, steps=args.steps or DEMO_STEPS, seed=args.seed, env_id=args.train_env or DEMO_ENV,
                 eval_episodes=args.eval_episodes, tasks=not args.no_tasks, env_ids=args.env_ids,
                 max_steps=args.max_steps, contexts_steps=args.contexts_steps or CONTEXTS_STEPS,
                 contexts_updates=args.contexts_updates or CONTEXTS_UPDATES,
                 planning_episodes=args.planning_episodes or PLANNING_EPISODES)
    return 130 if r["interrupted"] else 0
