"""The ``thick`` command (also ``python -m thick_agents``).

    thick demo  [--out DIR] [--steps N]             train THICK Dreamer on thick/Corridor-v0, evaluate vs random,
                                                    write curves, context PNG, checkpoint, task contact sheet
    thick compare --env ID [--algo A ...] [--steps N] [--seeds K] [--out DIR] [--json]   same-budget comparison
    thick train --algo {thick-dreamer,dreamer,thick-planet,planet} --env ID --preset P --steps N --seed S --logdir DIR
                [--resume | --overwrite]                       (a run survives kill -9: --resume continues it)
    thick train --algo {thick-planet,planet} --env ID --dataset PATH --updates U   (offline, zero-shot set-up)
    thick collect --env ID --steps N --out DIR [--explorer sticky-random|random|scripted]
    thick eval --model PATH [--env ID] [--episodes N] [--out DIR] [--json]
    thick enjoy --model PATH [--env ID] [--episodes N] [--out FILE.gif]
    thick train-world-model --env ID (--dataset PATH | --collect N) --preset P --updates U
    thick viz contexts --model world_model.pt --env ID [--steps N] [--out PNG]
    thick config show [PRESET] [--set KEY=VALUE ...] [--json]   the resolved hyper-parameters
    thick bench env [--env ID ...] [--steps N] [--json]
    thick bench world-model [--preset P ...] [--updates N] [--json]
    thick bench update [--algo A ...] [--preset P ...] [--json]
    thick bench floor [--preset P ...] [--algo A ...] [--device D] [--updates N] [--json]
    thick bench contexts --env ID [--steps N] [--updates U] [--noise P] [--json]
    thick bench plan [--algo planet --algo thick-planet] [--preset P] [--env ID] [--steps N] [--json]
    thick bench zero-shot [--env ID ...] [--steps N] [--updates U] [--episodes E] [--planner K=V ...] [--json]
"""
from __future__ import annotations

import argparse
import json
import sys

from thick_agents.config import parse_overrides
from thick_agents.registry import algo_names


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors: ``thick train: error: ... (see thick train --help)``."""

    def error(self, message: str):
        print(f"{self.prog}: error: {message} (see {self.prog} --help)", file=sys.stderr)
        raise SystemExit(2)


def _count(text: str) -> int:
    """A number of things (steps, updates, episodes, envs): an integer >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"a seed must be >= 0, got {value}")
    return value


def _fraction(text: str) -> float:
    """A probability or fraction: a number in [0, 1]."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number in [0, 1], got {text!r}") from None
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"must lie in [0, 1], got {value}")
    return value


def _run_options(p: argparse.ArgumentParser, json_help: str = "print one JSON object") -> None:
    """The options every benchmark shares: --seed, --device, --set KEY=VALUE, --json."""
    p.add_argument("--seed", type=_seed, default=0)
    p.add_argument("--device", default="auto", help="auto (CUDA when present), cpu, cuda, ...")
    p.add_argument("--set", action="append", dest="overrides", metavar="KEY=VALUE", help="override a preset field")
    p.add_argument("--json", action="store_true", help=json_help)


def _build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="thick", description="THICK hierarchical world models toolkit")
    sub = parser.add_subparsers(dest="command", required=True)

    demo = sub.add_parser("demo", help="the main job: THICK Dreamer learns thick/Corridor-v0 on CPU (~10 min), "
                                       "evaluated against random; plus a contact sheet of every task")
    demo.add_argument("--out", default="runs/demo", help="output folder (default: runs/demo)")
    demo.add_argument("--steps", type=_count, default=None, help="training env steps (default 800)")
    demo.add_argument("--train-env", default=None, metavar="ID", help="task to train on (default thick/Corridor-v0)")
    demo.add_argument("--eval-episodes", type=_count, default=50)
    demo.add_argument("--contexts-steps", type=_count, default=None,
                      help="KeyRoom scripted env steps for the contexts figure (default 3000)")
    demo.add_argument("--contexts-updates", type=_count, default=None,
                      help="world-model updates for the contexts figure (default 1000)")
    demo.add_argument("--no-tasks", action="store_true", help="skip the random-episode contact sheet of every task")
    demo.add_argument("--env", action="append", dest="env_ids", metavar="ID",
                      help="contact sheet: only this task (repeatable)")
    demo.add_argument("--seed", type=_seed, default=0)
    demo.add_argument("--max-steps", type=_count, default=None, help="contact sheet: cap each episode at N steps")

    tr = sub.add_parser("train", help="train an agent (rl-zoo-like: preset + --set overrides)")
    tr.add_argument("--algo", default="thick-dreamer", help=f"one of {', '.join(algo_names())}")
    tr.add_argument("--env", required=True, metavar="ID")
    tr.add_argument("--preset", default="cpu-small")
    tr.add_argument("--steps", type=_count, default=10_000, help="env steps (default 10000)")
    tr.add_argument("--seed", type=_seed, default=0)
    tr.add_argument("--logdir", default="runs/train")
    tr.add_argument("--device", default="auto", help="auto (CUDA when present), cpu, cuda, ...")
    tr.add_argument("--n-envs", type=_count, default=1)
    tr.add_argument("--eval-every", type=_count, default=2000, help="env steps between evaluations")
    tr.add_argument("--eval-episodes", type=_count, default=5)
    tr.add_argument("--checkpoint-every", type=_count, default=5000)
    tr.add_argument("--set", action="append", dest="overrides", metavar="KEY=VALUE", help="override a preset field")
    tr.add_argument("--resume", action="store_true", help="continue the run in --logdir from its newest checkpoint")
    tr.add_argument("--overwrite", action="store_true", help="replace the run that --logdir holds")
    tr.add_argument("--quiet", action="store_true", help="no progress bar, no stdout logs")
    tr.add_argument("--dataset", default=None, metavar="PATH",
                    help="planners only: train the world model offline on this dataset (thick collect); no env steps")
    tr.add_argument("--updates", type=_count, default=1000, help="with --dataset: world-model updates (default 1000)")

    cp = sub.add_parser("compare", help="THICK Dreamer vs DreamerV2 vs SB3 PPO (vs random), same env-step budget")
    cp.add_argument("--env", default="thick/Corridor-v0", metavar="ID")
    cp.add_argument("--algo", action="append", dest="algos", metavar="ALGO",
                    help="thick-dreamer, dreamer, ppo, random (repeatable; default: all four)")
    cp.add_argument("--steps", type=_count, default=800, help="env steps per run (default 800)")
    cp.add_argument("--seeds", type=_count, default=3, help="seeds 0..K-1 per algorithm (default 3)")
    cp.add_argument("--episodes", type=_count, default=20, help="evaluation episodes per run (default 20)")
    cp.add_argument("--preset", default="cpu-small")
    cp.add_argument("--set", action="append", dest="overrides", metavar="KEY=VALUE",
                    help="world-model agents: override a field of the preset + CPU recipe")
    cp.add_argument("--out", default="runs/compare", metavar="DIR")
    cp.add_argument("--device", default="auto")
    cp.add_argument("--json", action="store_true", help="print the result as one JSON object")

    co = sub.add_parser("collect", help="collect an offline dataset with an exploring policy")
    co.add_argument("--env", required=True, metavar="ID")
    co.add_argument("--steps", type=_count, required=True, help="env steps to collect")
    co.add_argument("--out", required=True, metavar="DIR", help="dataset folder (appended to if it exists)")
    co.add_argument("--explorer", default="sticky-random", help="sticky-random (default), random or scripted (MiniHack)")
    co.add_argument("--image-size", type=_count, default=64, help="stored image size; match the preset's (cpu-small: 32)")
    co.add_argument("--repeat-prob", type=_fraction, default=0.8, help="sticky-random: probability to keep the last action")
    co.add_argument("--noise", type=_fraction, default=0.2, help="scripted: random-action probability")
    co.add_argument("--seed", type=_seed, default=0)

    ev = sub.add_parser("eval", help="evaluate a saved agent (zero-shot for planners); subgoal PNGs for THICK PlaNet")
    ev.add_argument("--model", required=True, metavar="PATH")
    ev.add_argument("--env", default=None, metavar="ID", help="default: the env the agent was made for")
    ev.add_argument("--episodes", type=_count, default=5)
    ev.add_argument("--seed", type=_seed, default=0)
    ev.add_argument("--out", default=None, metavar="DIR", help="write eval.json and subgoals_ep<k>.png here")
    ev.add_argument("--tensorboard", default=None, metavar="DIR", help="also log the subgoal strips to TensorBoard")
    ev.add_argument("--max-steps", type=_count, default=None)
    ev.add_argument("--stochastic", action="store_true", help="sample (MCTS root noise, actor sampling)")
    ev.add_argument("--device", default="auto")
    ev.add_argument("--set", action="append", dest="overrides", metavar="KEY=VALUE",
                    help="change planner settings of the loaded agent, e.g. cem_candidates=200")
    ev.add_argument("--json", action="store_true", help="print one JSON object")

    en = sub.add_parser("enjoy", help="watch a saved agent; writes an animated GIF")
    en.add_argument("--model", required=True, metavar="PATH")
    en.add_argument("--env", default=None, metavar="ID", help="default: the env the agent was trained on")
    en.add_argument("--episodes", type=_count, default=1)
    en.add_argument("--out", default=None, metavar="FILE.gif")
    en.add_argument("--seed", type=_seed, default=0)
    en.add_argument("--stochastic", action="store_true", help="sample actions instead of the mode")
    en.add_argument("--max-steps", type=_count, default=None)
    en.add_argument("--device", default="auto")

    twm = sub.add_parser("train-world-model", help="train both levels of a THICK world model from replay")
    twm.add_argument("--env", required=True, metavar="ID", help="task id, e.g. thick/KeyRoom-Fixed-S5-v0")
    data = twm.add_mutually_exclusive_group(required=True)
    data.add_argument("--dataset", metavar="PATH", help="folder of .npz episodes (image, action, reward, is_first, is_terminal)")
    data.add_argument("--collect", type=_count, metavar="N", help="first collect N steps with a random policy")
    twm.add_argument("--preset", default="cpu-small", help="hyper-parameter preset (default cpu-small)")
    twm.add_argument("--updates", type=_count, default=1000, help="training updates (default 1000)")
    twm.add_argument("--logdir", default="runs/world_model", help="logs, checkpoint and replay (default runs/world_model)")
    twm.add_argument("--set", action="append", dest="overrides", metavar="KEY=VALUE", help="override a preset field")
    twm.add_argument("--seed", type=_seed, default=0)
    twm.add_argument("--device", default="auto", help="auto (CUDA when present), cpu, cuda, ...")
    twm.add_argument("--checkpoint-every", type=_count, default=500)
    twm.add_argument("--overwrite", action="store_true", help="replace a run of another task/preset/dataset in --logdir")

    viz = sub.add_parser("viz", help="pictures of what a model learned")
    viz_sub = viz.add_subparsers(dest="viz", required=True)
    vc = viz_sub.add_parser("contexts", help="frames, contexts with change points, high-level predictions (Figs. 5/6)")
    vc.add_argument("--model", required=True, metavar="PATH",
                    help="a world_model.pt (thick train-world-model) or an agent zip (thick train's model.zip)")
    vc.add_argument("--env", required=True, metavar="ID")
    vc.add_argument("--steps", type=_count, default=16)
    vc.add_argument("--out", default="runs/contexts.png")
    vc.add_argument("--seed", type=_seed, default=0)
    vc.add_argument("--tensorboard", default=None, metavar="DIR", help="also log the figure to TensorBoard")

    conf = sub.add_parser("config", help="show a preset's resolved hyper-parameters")
    conf_sub = conf.add_subparsers(dest="config", required=True)
    cshow = conf_sub.add_parser("show", help="print every field of PRESET (with --set overrides applied) as YAML")
    cshow.add_argument("preset", nargs="?", default="cpu-small", help="cpu-small (default), minihack, pinpad, multiworld")
    cshow.add_argument("--set", action="append", dest="overrides", metavar="KEY=VALUE", help="override a preset field")
    cshow.add_argument("--json", action="store_true", help="print one JSON object instead")

    bench = sub.add_parser("bench", help="benchmarks; each prints one JSON object with --json")
    bench_sub = bench.add_subparsers(dest="bench", required=True)
    benv = bench_sub.add_parser("env", help="steps/s of each task next to its raw backend")
    benv.add_argument("--env", action="append", dest="env_ids", metavar="ID", help="only this task (repeatable)")
    benv.add_argument("--steps", type=_count, default=300, help="steps per round (default 300)")
    benv.add_argument("--rounds", type=_count, default=3, help="alternating raw/wrapped rounds; best kept (default 3)")
    benv.add_argument("--json", action="store_true", help="print one JSON object (no progress bar)")
    bwm = bench_sub.add_parser("world-model", help="seconds per update, THICK vs flat RSSM, per preset")
    bwm.add_argument("--preset", action="append", dest="presets", metavar="P", help="preset (repeatable; default cpu-small and minihack)")
    bwm.add_argument("--updates", type=_count, default=3, help="timed updates per model (default 3)")
    bwm.add_argument("--device", default="auto")
    bwm.add_argument("--json", action="store_true", help="print one JSON object")
    bup = bench_sub.add_parser("update", help="seconds per full agent update, THICK vs flat, and learn() steps/s")
    bup.add_argument("--algo", action="append", dest="algos", metavar="A",
                     help="dreamer / thick-dreamer (repeatable; default both)")
    bup.add_argument("--preset", action="append", dest="presets", metavar="P", help="preset (repeatable; default cpu-small)")
    bup.add_argument("--env", default="thick/KeyRoom-Fixed-S5-v0", metavar="ID")
    bup.add_argument("--updates", type=_count, default=3)
    bup.add_argument("--learn-steps", type=_count, default=50, help="env steps of learn() timed end to end")
    bup.add_argument("--device", default="auto")
    bup.add_argument("--json", action="store_true", help="print one JSON object")
    bfl = bench_sub.add_parser("floor", help="FLOPs per full update, the machine's matmul peak, s/update and x_floor")
    bfl.add_argument("--preset", action="append", dest="presets", metavar="P", help="preset (repeatable; default cpu-small)")
    bfl.add_argument("--algo", action="append", dest="algos", metavar="A",
                     help="dreamer / thick-dreamer (repeatable; default both)")
    bfl.add_argument("--env", default="thick/KeyRoom-Fixed-S5-v0", metavar="ID")
    bfl.add_argument("--updates", type=_count, default=5, help="timed updates per agent (default 5)")
    bfl.add_argument("--device", default="auto", help="auto (CUDA when present), cpu, cuda")
    bfl.add_argument("--json", action="store_true", help="print one JSON object")
    bctx = bench_sub.add_parser(
        "contexts", help="context changes at the task-relevant events t* (item pickups; EscapeRoom: in front of "
                         "the boulder), against chance (paper Table 2)",
        description="Train a THICK world model on scripted data and report the % of events t* with a context "
                    "change within ±1 step (table2_pct; EscapeRoom: the boulder event, pickups too), the chance "
                    "level of random changes at the measured change rate (chance_pct), the events and the "
                    "dataset's mix.")
    bctx.add_argument("--env", default="thick/KeyRoom-Fixed-S5-v0", metavar="ID",
                      help="thick/KeyRoom-Fixed-S5-v0 (default), thick/WaterCrossing-Ring-v0, "
                           "thick/WandOfDeath-Advanced-v0 or thick/EscapeRoom-v0")
    bctx.add_argument("--steps", type=_count, default=3000, help="dataset size in env steps (default 3000)")
    bctx.add_argument("--updates", type=_count, default=1250, help="world-model updates (default 1250)")
    bctx.add_argument("--noise", type=_fraction, default=0.2, help="random-action probability of the scripted policy")
    bctx.add_argument("--detour-fraction", type=_fraction, default=0.5,
                      help="fraction of episodes in which the policy first tries the item's use without it, e.g. "
                           "APPLY at the door before taking the key (default 0.5)")
    bctx.add_argument("--preset", default="cpu-small")
    _run_options(bctx, "print one JSON object (no progress bar)")
    bpl = bench_sub.add_parser("plan", help="seconds per executed action, PlaNet vs THICK PlaNet")
    bpl.add_argument("--algo", action="append", dest="algos", metavar="A",
                     help="planet / thick-planet (repeatable; default both)")
    bpl.add_argument("--preset", default="cpu-small")
    bpl.add_argument("--env", default="thick/Door-v0", metavar="ID")
    bpl.add_argument("--steps", type=_count, default=50, help="executed actions per agent (default 50)")
    bpl.add_argument("--model", action="append", dest="models", metavar="ALGO=PATH",
                     help="time a saved agent instead of an untrained one (repeatable)")
    _run_options(bpl)
    bzs = bench_sub.add_parser("zero-shot", help="PlaNet vs THICK PlaNet zero-shot from one offline dataset")
    bzs.add_argument("--env", action="append", dest="env_ids", metavar="ID",
                     help="task (repeatable; default thick/Door-v0 and thick/Pusher-Sparse-v0)")
    bzs.add_argument("--steps", type=_count, default=5000, help="dataset env steps per task (default 5000)")
    bzs.add_argument("--updates", type=_count, default=500, help="offline world-model updates per agent (default 500)")
    bzs.add_argument("--episodes", type=_count, default=5, help="zero-shot evaluation episodes (default 5)")
    bzs.add_argument("--preset", default="cpu-small")
    bzs.add_argument("--out", default="runs/zero_shot", metavar="DIR", help="datasets, agents, evals (reused)")
    bzs.add_argument("--explorer", default="sticky-random", help="dataset explorer: sticky-random, random, scripted")
    bzs.add_argument("--planner", action="append", dest="planner", metavar="KEY=VALUE",
                     help="planner setting for both agents, e.g. cem_candidates=200 (default: the preset's)")
    _run_options(bzs, "print one JSON object (no progress bars)")
    return parser


def _fail(command: str, exc: Exception) -> int:
    text = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc  # KeyError's str() adds quotes
    print(f"thick {command}: {text}", file=sys.stderr)
    return 2


# Errors that are the user's to fix (bad id, preset, field, file): one line, exit code 2.
USER_ERRORS = (KeyError, TypeError, ValueError, FileNotFoundError)


def _emit(args, result: dict, rows: str, line) -> int:
    """One JSON object with --json, else one formatted line per result row."""
    if args.json:
        print(json.dumps(result))
    else:
        for row in result[rows]:
            print(line(row))
    return 0


def _bench_zero_shot(args) -> int:
    from thick_agents.benchmarks.zero_shot_bench import bench

    kwargs = {"env_ids": args.env_ids} if args.env_ids else {}
    result = bench(steps=args.steps, updates=args.updates, episodes=args.episodes, preset=args.preset, seed=args.seed,
                   out=args.out, planner=parse_overrides(args.planner), overrides=parse_overrides(args.overrides),
                   device=args.device, progress=not args.json, explorer=args.explorer, **kwargs)
    return _emit(args, result, "results", lambda r: f"{r['env']:24s} {r['algo']:13s} return {r['mean_return']:.3f} "
                                                    f"± {r['stderr']:.3f}, success {r['success_rate']:.2f}, "
                                                    f"{r['s_per_action']:.2f} s/action")


def _demo(args) -> int:
    from thick_agents.demo import CONTEXTS_STEPS, CONTEXTS_UPDATES, DEMO_ENV, DEMO_STEPS, run_demo

    r = run_demo(out=args.out, steps=args.steps or DEMO_STEPS, seed=args.seed, env_id=args.train_env or DEMO_ENV,
                 eval_episodes=args.eval_episodes, tasks=not args.no_tasks, env_ids=args.env_ids,
                 max_steps=args.max_steps, contexts_steps=args.contexts_steps or CONTEXTS_STEPS,
                 contexts_updates=args.contexts_updates or CONTEXTS_UPDATES)
    return 130 if r["interrupted"] else 0


def _train(args) -> int:
    from thick_agents.train import train_agent, train_offline

    if args.dataset:
        result = train_offline(args.algo, args.env, args.dataset, args.preset, args.updates, args.seed, args.logdir,
                               args.device, parse_overrides(args.overrides), args.checkpoint_every,
                               progress_bar=not args.quiet, verbose=0 if args.quiet else 1, overwrite=args.overwrite)
        print(f"agent: {result['model']} ({result['updates']} offline updates on {result['dataset']})\n"
              f"evaluate it zero-shot: thick eval --model {result['model']} --episodes 5 --out {args.logdir}/eval\n"
              f"TensorBoard: tensorboard --logdir {args.logdir}")
        return 130 if result["interrupted"] else 0
    result = train_agent(args.algo, args.env, args.preset, args.steps, args.seed, args.logdir, args.device,
                         parse_overrides(args.overrides), args.n_envs, args.eval_every, args.eval_episodes,
                         args.checkpoint_every, args.resume, progress_bar=not args.quiet,
                         verbose=0 if args.quiet else 1, overwrite=args.overwrite)
    print(f"agent: {result['model']} ({result['steps']} steps, {result['updates']} updates)\n"
          f"replay: {result['replay']}\nlearning curve: {result['learning_curve']}\n"
          f"TensorBoard: tensorboard --logdir {args.logdir}")
    return 130 if result["interrupted"] else 0


def _compare(args) -> int:
    from thick_agents.compare import ALGOS, CPU_RECIPE, compare

    r = compare(args.env, args.algos or ALGOS, args.steps, tuple(range(args.seeds)), args.episodes, args.preset,
                {**CPU_RECIPE, **parse_overrides(args.overrides)}, args.out, args.device, progress=not args.json)
    if args.json:
        print(json.dumps({k: v for k, v in r.items() if k != "runs"}))
        return 0
    print(f"{r['env']}, {r['steps']} env steps per run, {r['episodes']} evaluation episodes:")
    for s in r["summary"]:
        print(f"  {s['algo']:>14}: success {s['success_rate']:.2f} ± {s['success_stderr']:.2f}, return "
              f"{s['mean_return']:.2f} ± {s['stderr']:.2f} (mean ± s.e., {s['n_seeds']} seeds), {s['train_s']:.0f} s/run")
    print(f"results: {r['json']}\nfigure:  {r['png']}")
    return 0


def _collect(args) -> int:
    from thick_agents.datasets import collect_dataset

    r = collect_dataset(args.env, args.steps, args.out, args.explorer, args.image_size, args.seed,
                        args.repeat_prob, args.noise)
    print(f"dataset: {r['path']}  ({r['episodes']} episodes, {r['steps']} steps, explorer {r['explorer']}, "
          f"mean return of the new episodes {r['mean_return']})")
    return 130 if r["interrupted"] else 0


def _eval(args) -> int:
    from thick_agents.evaluate import evaluate_agent
    from thick_agents.train import load_agent

    overrides = parse_overrides(args.overrides)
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


def _enjoy(args) -> int:
    from thick_agents.train import enjoy

    result = enjoy(args.model, args.env, args.episodes, args.out, args.seed, not args.stochastic,
                   args.device, args.max_steps)
    print(f"returns: {[round(r, 3) for r in result['returns']]}" + (f"\nGIF: {result['gif']}" if result["gif"] else ""))
    return 0


def _train_world_model(args) -> int:
    from thick_agents.train_world_model import train_world_model

    result = train_world_model(args.env, args.preset, args.updates, args.logdir, args.dataset,
                               args.collect or 0, args.seed, args.device, parse_overrides(args.overrides),
                               checkpoint_every=args.checkpoint_every, overwrite=args.overwrite)
    print(f"world model: {result['checkpoint']}  (updates {result['updates']}, logs in {result['logdir']})")
    return 0


def _config_show(args) -> int:
    import yaml

    from thick_agents.config import load_preset

    cfg = load_preset(args.preset, **parse_overrides(args.overrides)).to_dict()
    print(json.dumps(cfg) if args.json else yaml.safe_dump(cfg, sort_keys=False).rstrip())
    return 0


def _viz_contexts(args) -> int:
    from thick_agents.viz_contexts import viz_contexts

    result = viz_contexts(args.model, args.env, args.out, args.steps, args.seed, tensorboard_dir=args.tensorboard)
    print(f"contexts figure: {result['png']} ({result['changes']} context changes in {result['steps']} steps)")
    return 0


def _bench_world_model(args) -> int:
    from thick_agents.benchmarks.world_model_bench import run

    return _emit(args, run(args.presets, args.updates, args.device), "results",
                 lambda r: f"{r['preset']:10s} THICK {r['thick_s_per_update']:.3f} s/update  flat "
                           f"{r['flat_s_per_update']:.3f} s/update  ratio {r['ratio']:.2f}")


def _bench_contexts(args) -> int:
    from thick_agents.benchmarks.contexts_bench import run

    result = run(args.env, args.steps, args.updates, args.noise, args.preset, args.seed, args.device,
                 progress=not args.json, detour_fraction=args.detour_fraction, **parse_overrides(args.overrides))
    print(json.dumps(result) if args.json else _contexts_summary(result))
    return 0


def _contexts_summary(result: dict) -> str:
    events = "; ".join(f"{kind}{' (Table 2)' if kind == result['table2_event'] else ''}: {e['change_pct']:.1f} % "
                       f"of {e['count']} with a context change within ±1 step (chance {e['chance_pct']:.1f} %)"
                       for kind, e in result["events"].items())
    d = result["dataset"]
    return (f"{result['env']}: {events}; change rate {result['change_rate']:.3f} ({result['updates']} updates, "
            f"{result['dataset_steps']} steps, {d['solved_episodes']}/{d['episodes']} episodes solved, "
            f"{d['detour_episodes']} with the detour)")


def _bench_update(args) -> int:
    from thick_agents.benchmarks.update_bench import bench

    result = bench(args.algos or ["dreamer", "thick-dreamer"], args.presets or ["cpu-small"], args.env,
                   args.updates, args.learn_steps, args.device)
    return _emit(args, result, "results", lambda r: f"{r['preset']:10s} {r['algo']:14s} {r['s_per_update']:.3f} "
                                                    f"s/update  {r['env_steps_per_s']:.1f} env steps/s")


def _bench_floor(args) -> int:
    from thick_agents.benchmarks.floor_bench import run

    result = run(args.presets or ["cpu-small"], args.algos or ["dreamer", "thick-dreamer"], args.device, args.updates,
                 args.env)
    return _emit(args, result, "results", lambda r: f"{r['preset']:10s} {r['algo']:14s} {r['gflop']:8.1f} GFLOP  "
                                                    f"{r['s_per_update']:.3f} s/update  x{r['x_floor']:.2f} the floor "
                                                    f"(peak {result['peak_gflops']:.0f} GFLOP/s)")


def _bench_plan(args) -> int:
    from thick_agents.benchmarks.plan_bench import bench

    models = {}
    for pair in args.models or []:
        if "=" not in pair:
            raise ValueError(f"--model expects ALGO=PATH, got {pair!r}")
        algo, path = pair.split("=", 1)
        models[algo] = path
    result = bench(args.algos, args.preset, args.env, args.steps, args.device, args.seed, models,
                   parse_overrides(args.overrides))
    return _emit(args, result, "results", lambda r: f"{r['algo']:13s} {r['s_per_action']:.3f} s/action "
                                                    f"({r['episode_50_steps_s']:.0f} s per 50-step episode)")


def _bench_env(args) -> int:
    from thick_agents.benchmarks.env_bench import run

    result = run(args.env_ids, steps=args.steps, rounds=args.rounds, progress=not args.json)
    return _emit(args, result, "envs", lambda r: f"{r['id']:32s} raw {r['raw_steps_per_s']:8.1f}/s  env "
                                                 f"{r['steps_per_s']:8.1f}/s  overhead x{r['overhead']:.3f}")


HANDLERS = {
    ("demo", None): _demo, ("compare", None): _compare, ("train", None): _train, ("enjoy", None): _enjoy,
    ("train-world-model", None): _train_world_model, ("viz", "contexts"): _viz_contexts, ("config", "show"): _config_show,
    ("bench", "world-model"): _bench_world_model, ("bench", "contexts"): _bench_contexts, ("bench", "env"): _bench_env,
    ("bench", "update"): _bench_update, ("bench", "floor"): _bench_floor, ("bench", "plan"): _bench_plan, ("bench", "zero-shot"): _bench_zero_shot, ("collect", None): _collect,
    ("eval", None): _eval,
}


def main(argv: list[str] | None = None) -> int:
    args = _build_parser().parse_args(argv)
    sub = getattr(args, "bench", None) or getattr(args, "viz", None) or getattr(args, "config", None)
    name = " ".join(filter(None, [args.command, sub]))
    try:
        return HANDLERS[(args.command, sub)](args)
    except USER_ERRORS as exc:
        return _fail(name, exc)
    except BrokenPipeError:  # `thick ... | head`: the reader went away
        sys.stderr.close()
        return 0
    except KeyboardInterrupt:  # outside the loops that save on Ctrl-C: nothing was under way
        print(f"thick {name}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
