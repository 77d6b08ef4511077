"""``thick bench ...``: the benchmarks, each one JSON object with ``--json``."""
from __future__ import annotations

import json

from thick_agents.commands.common import (SUBGOAL_REWARDS, add_device, add_overrides, add_preset, add_run_options, count_arg, emit,
                                          fraction_arg, parse_set)
from thick_agents.config import parse_pairs
from thick_agents.data.datasets import EXPLORERS

ZS_MIX = "scripted+sticky-random"   # zero_shot_bench.MIX_NAME (not imported here: the CLI stays light to start)


def register(sub) -> None:
    """Add this command's parser to the ``thick`` subparsers ``sub``."""
    bench = sub.add_parser("bench", help="benchmarks; each prints one JSON object with --json")
    bench_sub = bench.add_subparsers(dest="bench", required=True)
    benv = bench_sub.add_parser("env", help="steps/s of each task next to its raw backend")
    benv.add_argument("--env", action="append", dest="env_ids", metavar="ID", help="only this task (repeatable)")
    benv.add_argument("--steps", type=count_arg, default=300, help="steps per round (default 300)")
    benv.add_argument("--rounds", type=count_arg, default=3, help="alternating raw/wrapped rounds; best kept (default 3)")
    benv.add_argument("--json", action="store_true", help="print one JSON object (no progress bar)")
    bwm = bench_sub.add_parser("world-model", help="seconds per update, THICK vs flat RSSM, per preset")
    bwm.add_argument("--preset", action="append", dest="presets", metavar="P", help="preset (repeatable; default cpu-small and minihack)")
    bwm.add_argument("--updates", type=count_arg, default=3, help="timed updates per model (default 3)")
    add_device(bwm)
    bwm.add_argument("--json", action="store_true", help="print one JSON object")
    bup = bench_sub.add_parser("update", help="seconds per full agent update, THICK vs flat, and learn() steps/s")
    bup.add_argument("--algo", action="append", dest="algos", metavar="A",
                     help="dreamer / thick-dreamer (repeatable; default both)")
    bup.add_argument("--preset", action="append", dest="presets", metavar="P", help="preset (repeatable; default cpu-small)")
    bup.add_argument("--env", default="thick/KeyRoom-Fixed-S5-v0", metavar="ID")
    bup.add_argument("--updates", type=count_arg, default=3)
    bup.add_argument("--learn-steps", type=count_arg, default=50, help="env steps of learn() timed end to end")
    add_device(bup)
    bup.add_argument("--json", action="store_true", help="print one JSON object")
    bfl = bench_sub.add_parser("floor", help="FLOPs per full update, the machine's matmul peak, s/update and x_floor (split: kernels / the rest)")
    bfl.add_argument("--preset", action="append", dest="presets", metavar="P", help="preset (repeatable; default cpu-small)")
    bfl.add_argument("--algo", action="append", dest="algos", metavar="A",
                     help="dreamer / thick-dreamer (repeatable; default both)")
    bfl.add_argument("--env", default="thick/KeyRoom-Fixed-S5-v0", metavar="ID")
    bfl.add_argument("--updates", type=count_arg, default=5, help="timed updates per agent (default 5)")
    add_device(bfl)
    add_overrides(bfl, "override a preset field of every agent (repeatable), e.g. gate_layers=0")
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
    bctx.add_argument("--steps", type=count_arg, default=3000, help="dataset size in env steps (default 3000)")
    bctx.add_argument("--updates", type=count_arg, default=2000, help="world-model updates (default 2000)")
    bctx.add_argument("--noise", type=fraction_arg, default=0.2, help="random-action probability of the scripted policy")
    bctx.add_argument("--detour-fraction", type=fraction_arg, default=0.5,
                      help="fraction of episodes in which the policy first tries the item's use without it, e.g. "
                           "APPLY at the door before taking the key (default 0.5)")
    bctx.add_argument("--trace-every", type=count_arg, default=0, metavar="N",
                      help="also score the model every N updates (JSON key trace; default 0: only at the end)")
    bctx.add_argument("--policy", action="append", dest="policy_options", metavar="KEY=VALUE",
                      help="an option of the task's scripted policy for the data (repeatable), e.g. "
                           "answer_random_zaps=true on WandOfDeath")
    bctx.add_argument("--values", action="store_true",
                      help="also measure what each context change is worth to the loss and what it costs "
                           "(JSON key values; re-filters every episode once per change)")
    add_preset(bctx)
    add_run_options(bctx, "print one JSON object (no progress bar)")
    bpl = bench_sub.add_parser("plan", help="seconds per executed action, PlaNet vs THICK PlaNet")
    bpl.add_argument("--algo", action="append", dest="algos", metavar="A",
                     help="planet / thick-planet (repeatable; default both)")
    add_preset(bpl)
    bpl.add_argument("--env", default="thick/Door-v0", metavar="ID")
    bpl.add_argument("--steps", type=count_arg, default=50, help="executed actions per agent (default 50)")
    bpl.add_argument("--model", action="append", dest="models", metavar="ALGO=PATH",
                     help="time a saved agent instead of an untrained one (repeatable)")
    add_run_options(bpl)
    bzs = bench_sub.add_parser("zero-shot", help="PlaNet vs THICK PlaNet zero-shot from one offline dataset",
                               description="Both planners learn from the same dataset per task, then plan zero-shot. "
                                           "The bench sets target_change_rate=0.2 (cpu-small: 0.1) under --set; "
                                           "datasets, agents and evaluations under --out are reused.")
    bzs.add_argument("--env", action="append", dest="env_ids", metavar="ID",
                     help="task (repeatable; default the KeyCorridor series, thick/KeyCorridor-L{2,4,...,12}-v0)")
    bzs.add_argument("--steps", type=count_arg, default=None,
                     help="dataset env steps per task (default 3000 for the scripted+sticky-random mix and "
                          "--explorer scripted, 5000 otherwise)")
    bzs.add_argument("--updates", type=count_arg, default=1500,      # zero_shot_bench.UPDATES: the series' budget
                     help="offline world-model updates per agent (default 1500)")
    bzs.add_argument("--episodes", type=count_arg, default=20,       # zero_shot_bench.EPISODES
                     help="zero-shot evaluation episodes per row (default 20)")
    add_preset(bzs)
    bzs.add_argument("--out", default="runs/zero_shot", metavar="DIR", help="datasets, agents, evals (reused)")
    bzs.add_argument("--explorer", default="auto", choices=("auto", ZS_MIX, *EXPLORERS),
                     help="dataset explorer (default auto: the scripted+sticky-random mix where the task has a "
                          "scripted policy, else sticky-random; plan2explore: the paper's, learns while it "
                          "collects, with --preset and --set)")
    bzs.add_argument("--sticky-share", type=fraction_arg, default=0.3, dest="sticky_share",
                     help="the mix's share of env steps from sticky-random episodes (default 0.3)")
    bzs.add_argument("--no-eval-cap", action="store_false", dest="cap_episodes",
                     help="play evaluation episodes to the env's own limit, not 2 x shortest solution + 10")
    bzs.add_argument("--action-repeat", type=count_arg, default=1, dest="action_repeat",
                     help="plan2explore: its agent acts every R env steps; the dataset keeps every env step (default 1)")
    bzs.add_argument("--planner", action="append", dest="planner", metavar="KEY=VALUE",
                     help="planner setting for both agents, e.g. cem_candidates=200 (default: the preset's)")
    add_run_options(bzs, "print one JSON object (no progress bars)")
    bcov = bench_sub.add_parser("coverage", help="exploration coverage: Plan2Explore vs sticky-random at one step budget")
    bcov.add_argument("--env", action="append", dest="env_ids", metavar="ID",
                      help="task (repeatable; default PinPadThree, Pusher-Sparse, Door)")
    bcov.add_argument("--steps", type=count_arg, default=10_000, help="env steps per explorer per task (default 10000)")
    bcov.add_argument("--action-repeat", type=count_arg, default=1, dest="action_repeat",
                      help="Plan2Explore acts every R env steps (default 1)")
    add_run_options(bcov)
    bdg = bench_sub.add_parser("director-goal", help="Director's worker reaching a shown goal vs a random walk")
    bdg.add_argument("--updates", type=count_arg, default=300, help="Director updates on random data (default 300)")
    add_run_options(bdg)
    bpd = bench_sub.add_parser("plan-diagnosis", help="why a trained PlaNet / THICK PlaNet acts as it does on a "
                                                      "MiniHack task: reward head per true reward, traced episodes")
    bpd.add_argument("--model", required=True, metavar="ZIP", help="a trained planner (model.zip)")
    bpd.add_argument("--dataset", default=None, metavar="DIR", help="the dataset it learnt from (reward-head check)")
    bpd.add_argument("--env", default=None, metavar="ID", help="task (default: the agent's own)")
    bpd.add_argument("--episodes", type=count_arg, default=2, help="traced episodes (default 2)")
    bpd.add_argument("--planner", action="append", dest="planner", metavar="KEY=VALUE",
                     help="planner setting, e.g. cem_candidates=200 (default: the zero-shot bench's cheap planner)")
    add_device(bpd)
    bpd.add_argument("--json", action="store_true", help="print one JSON object (the traces included)")
    bpd.set_defaults(run=bench_plan_diagnosis)
    bhz = bench_sub.add_parser(
        "horizon", help="THICK Dreamer vs DreamerV2 (Director, PPO) learning MiniHack tasks from a scripted "
                        "dataset, then online: success, IQM, learning curves (paper Fig. 7)",
        description="Every world-model agent starts its replay with the same scripted dataset per seed and learns "
                    "online for --steps env steps; PPO learns from the env alone for the same steps. Runs are "
                    "run folders under --out, resumed or read back when the command runs again.")
    bhz.add_argument("--env", action="append", dest="env_ids", metavar="ID",
                     help="task (repeatable; default thick/KeyRoom-Fixed-S5-v0 and thick/EscapeRoom-v0)")
    bhz.add_argument("--algo", action="append", dest="algos", metavar="A",
                     help="thick-dreamer, dreamer, director, ppo (repeatable; default all four), or ppo:features / "
                          "ppo:subgoals (PPO on ThickFeatures / ThickSubgoals of a world model trained offline on the "
                          "dataset)")
    bhz.add_argument("--steps", type=count_arg, default=None,
                     help="online env steps per run (default 10000; with --series 4000, the series' budget)")
    bhz.add_argument("--seeds", type=count_arg, default=3, help="seeds 0..K-1 (default 3)")
    bhz.add_argument("--dataset-steps", type=count_arg, default=3000,
                     help="env steps of each seed's scripted dataset (default 3000)")
    bhz.add_argument("--eval-every", type=count_arg, default=1000, help="env steps between curve points (default 1000)")
    bhz.add_argument("--eval-episodes", type=count_arg, default=10, help="episodes per curve point (default 10)")
    bhz.add_argument("--episodes", type=count_arg, default=20, help="final scoring episodes per run (default 20)")
    bhz.add_argument("--workers", type=count_arg, default=None, help="runs at once, one thread each (default: cores)")
    bhz.add_argument("--out", default=None, metavar="DIR",
                     help="datasets and run folders (resumed; default runs/horizon, with --series runs/horizon_series)")
    bhz.add_argument("--series", action="store_true",
                     help="the KeyCorridor series: thick/KeyCorridor-L{2,4,6,8}-v0, dreamer, thick-dreamer and ppo, "
                          "--ppo-factor 50, --steps 4000, target_change_rate=0.2 under --set (--env, --algo, "
                          "--ppo-factor, --steps and --set still choose)")
    bhz.add_argument("--ppo-factor", type=count_arg, default=None, dest="ppo_factor", metavar="F",
                     help="PPO learns min(F x --steps env steps, DreamerV2's seconds on the same task and seed), "
                          "whichever comes first (needs --algo dreamer; default: the same env steps)")
    bhz.add_argument("--budget-threshold", type=fraction_arg, default=0.8, dest="budget_threshold",
                     help="budget_search: the first curve point with success at least this (default 0.8)")
    add_preset(bhz)
    add_overrides(bhz, "override a preset field of the world-model agents, over the MiniHack CPU recipe "
                       "(thick_agents.config.MINIHACK_CPU_RECIPE) unless --no-recipe (repeatable)")
    bhz.add_argument("--no-recipe", action="store_true", help="the preset alone (with --set), without the recipe")
    bhz.add_argument("--wm-updates", type=count_arg, default=2000,
                     help="ppo:features / ppo:subgoals: offline world-model updates on each seed's dataset (default 2000)")
    bhz.add_argument("--wm-dataset", choices=(ZS_MIX, "scripted"), default=ZS_MIX,
                     help="ppo:features / ppo:subgoals: their world model's dataset, the zero-shot bench's mix of "
                          "--dataset-steps (default) or the agents' scripted one")
    bhz.add_argument("--subgoal-bonus", type=float, default=0.1, metavar="B",
                     help="ppo:subgoals: reward B x sim(s_t, subgoal) once per reached subgoal (default 0.1)")
    bhz.add_argument("--mcts-simulations", type=count_arg, default=None, metavar="N",
                     help="ppo:subgoals: MCTS simulations per subgoal plan (default: the preset's)")
    bhz.add_argument("--require-progress", action="store_true",
                     help="ppo:subgoals: a subgoal that already holds where it is set is never reached (pays no "
                          "bonus); against a bonus farmed where the contexts change at every step")
    bhz.add_argument("--subgoal-reward", choices=SUBGOAL_REWARDS, default="reach",
                     help="ppo:subgoals: 'reach', B x sim once per reached subgoal (default), or 'potential', "
                          "B x (0.99 sim_t - sim_{t-1}) toward the shown subgoal at every step (cannot be farmed)")
    add_device(bhz)
    bhz.add_argument("--json", action="store_true", help="print one JSON object (no progress bars)")
    bhz.set_defaults(run=bench_horizon)
    bwr = bench_sub.add_parser("wrappers", help="steps/s of a VecEnv with and without VecThickFeatures / "
                                                "VecThickSubgoals (the wrapper's cost per env step)")
    bwr.add_argument("--env", default="thick/KeyRoom-Fixed-S5-v0", metavar="ID")
    bwr.add_argument("--n-envs", type=count_arg, default=8, help="envs in the VecEnv (default 8)")
    add_preset(bwr)
    bwr.add_argument("--model", default=None, metavar="PATH",
                     help="a trained world model (world_model.pt, logdir or agent zip; default: an untrained --preset "
                          "model)")
    bwr.add_argument("--steps", type=count_arg, default=200, help="VecEnv steps per round (default 200)")
    bwr.add_argument("--rounds", type=count_arg, default=3, help="alternating rounds; best kept (default 3)")
    bwr.add_argument("--mcts-simulations", type=count_arg, default=None, metavar="N",
                     help="MCTS simulations per subgoal plan (default: the model's preset)")
    bwr.add_argument("--threads", type=count_arg, default=1, help="torch threads (default 1)")
    bwr.add_argument("--json", action="store_true", help="print one JSON object")
    bwr.set_defaults(run=bench_wrappers)
    benv.set_defaults(run=bench_env)
    bwm.set_defaults(run=bench_world_model)
    bup.set_defaults(run=bench_update)
    bfl.set_defaults(run=bench_floor)
    bctx.set_defaults(run=bench_contexts)
    bpl.set_defaults(run=bench_plan)
    bzs.set_defaults(run=bench_zero_shot)
    bcov.set_defaults(run=bench_coverage)
    bdg.set_defaults(run=bench_director_goal)


def bench_wrappers(args) -> int:
    from thick_agents.benchmarks.wrapper_bench import bench

    r = bench(args.env, args.n_envs, args.preset, args.steps, args.rounds, model=args.model,
              simulations=args.mcts_simulations, threads=args.threads)
    if args.json:
        print(json.dumps(r))
        return 0
    print(f"{r['env']}, {r['n_envs']} envs, {r['model']}, {r['torch_threads']} torch thread(s):")
    for kind in ("plain", "features", "subgoals"):
        row = r[kind]
        extra = (f"  +{row['added_ms_per_vec_step']:.2f} ms per VecEnv step (+{row['added_ms_per_env_step']:.3f} "
                 f"ms per env step)" if kind != "plain" else "")
        print(f"  {kind:9s} {row['env_steps_per_s']:9.1f} env steps/s  {row['ms_per_vec_step']:.2f} ms per VecEnv "
              f"step{extra}")
    plans = r["subgoal_plans"]
    print(f"  subgoal plans for {plans['plans']} envs: {plans['batched_ms_per_plan']:.1f} ms each in one batched "
          f"search, {plans['one_by_one_ms_per_plan']:.1f} ms one by one (x{plans['batch_speedup']:.2f})")
    return 0


def bench_env(args) -> int:
    from thick_agents.benchmarks.env_bench import run

    result = run(args.env_ids, steps=args.steps, rounds=args.rounds, progress=not args.json)
    return emit(args, result, "envs", lambda r: f"{r['id']:32s} raw {r['raw_steps_per_s']:8.1f}/s  env "
                                                 f"{r['steps_per_s']:8.1f}/s  overhead x{r['overhead']:.3f}")


def bench_world_model(args) -> int:
    from thick_agents.benchmarks.world_model_bench import run

    return emit(args, run(args.presets, args.updates, args.device), "results",
                 lambda r: f"{r['preset']:10s} THICK {r['thick_s_per_update']:.3f} s/update  flat "
                           f"{r['flat_s_per_update']:.3f} s/update  ratio {r['ratio']:.2f}")


def bench_update(args) -> int:
    from thick_agents.benchmarks.update_bench import bench

    result = bench(args.algos or ["dreamer", "thick-dreamer"], args.presets or ["cpu-small"], args.env,
                   args.updates, args.learn_steps, args.device)
    return emit(args, result, "results", lambda r: f"{r['preset']:10s} {r['algo']:14s} {r['s_per_update']:.3f} "
                                                    f"s/update  {r['env_steps_per_s']:.1f} env steps/s")


def bench_floor(args) -> int:
    from thick_agents.benchmarks.floor_bench import run

    result = run(args.presets or ["cpu-small"], args.algos or ["dreamer", "thick-dreamer"], args.device, args.updates,
                 args.env, overrides=parse_set(args.overrides))
    return emit(args, result, "results", lambda r: f"{r['preset']:10s} {r['algo']:14s} {r['gflop']:8.1f} GFLOP  "
                                                    f"{r['s_per_update']:.3f} s/update  x{r['x_floor']:.2f} the floor "
                                                    f"(peak {result['peak_gflops']:.0f} GFLOP/s) = kernels "
                                                    f"x{r['kernel_x_floor']:.2f} the floor at their shapes "
                                                    f"x {r['x_kernels']:.2f} for the rest")


def bench_contexts(args) -> int:
    from thick_agents.benchmarks.contexts_bench import run

    result = run(args.env, args.steps, args.updates, args.noise, args.preset, args.seed, args.device,
                 progress=not args.json, detour_fraction=args.detour_fraction, trace_every=args.trace_every,
                 values=args.values, policy_options=parse_pairs(args.policy_options, "--policy"),
                 **parse_set(args.overrides))
    print(json.dumps(result) if args.json else contexts_summary(result))
    return 0


def contexts_summary(result: dict) -> str:
    events = "; ".join(f"{kind}{' (Table 2)' if kind == result['table2_event'] else ''}: {e['change_pct']:.1f} % "
                       f"of {e['count']} with a context change within ±1 step (chance {e['chance_pct']:.1f} %)"
                       for kind, e in result["events"].items())
    d = result["dataset"]
    text = (f"{result['env']}: {events}; change rate {result['change_rate']:.3f} ({result['updates']} updates, "
            f"{result['dataset_steps']} steps, {d['solved_episodes']}/{d['episodes']} episodes solved, "
            f"{d['detour_episodes']} with the detour)")
    where = result.get("where")
    if where and where["changes"]:
        after = ", ".join(f"{a} {n}" for a, n in where["after_action"].items())
        offsets = ", ".join(f"{k} {n}" for k, n in where["steps_after_event"].items())
        text += (f"\n  where the {where['changes']} changes are: after action {after}; steps after the "
                 f"{result['table2_event']}: {offsets}")
    for row in result.get("trace", []):
        text += (f"\n  update {row['update']:5d}: change rate {row['change_rate']:.3f}, {result['table2_event']} "
                 f"{row['table2_pct']:.1f} % (chance {row['chance_pct']:.1f} %), beta {row['sparsity_scale']:.2f}")
    return text


def bench_plan(args) -> int:
    from thick_agents.benchmarks.plan_bench import bench

    models = {}
    for pair in args.models or []:
        if "=" not in pair:
            raise ValueError(f"--model expects ALGO=PATH, got {pair!r}")
        algo, path = pair.split("=", 1)
        models[algo] = path
    result = bench(args.algos, args.preset, args.env, args.steps, args.device, args.seed, models,
                   parse_set(args.overrides))
    return emit(args, result, "results", lambda r: f"{r['algo']:13s} {r['s_per_action']:.3f} s/action "
                                                    f"({r['episode_50_steps_s']:.0f} s per 50-step episode)")


def bench_zero_shot(args) -> int:
    from thick_agents.benchmarks.zero_shot_bench import bench

    kwargs = {"env_ids": args.env_ids} if args.env_ids else {}
    result = bench(steps=args.steps, updates=args.updates, episodes=args.episodes, preset=args.preset, seed=args.seed,
                   out=args.out, planner=parse_set(args.planner, "--planner"), overrides=parse_set(args.overrides),
                   device=args.device, progress=not args.json, explorer=args.explorer,
                   action_repeat=args.action_repeat, sticky_share=args.sticky_share,
                   cap_episodes=args.cap_episodes, **kwargs)
    return emit(args, result, "results", lambda r: f"{r['env']:24s} {r['algo']:15s} return {r['mean_return']:.3f} "
                                                    f"± {r['stderr']:.3f}, success {r['success_rate']:.2f}, "
                                                    f"{r['s_per_action']:.2f} s/action")


def bench_coverage(args) -> int:
    from thick_agents.benchmarks.coverage_bench import TASKS, bench

    result = bench(args.env_ids or list(TASKS), args.steps, args.seed, args.device, parse_set(args.overrides),
                   args.action_repeat)
    return emit(args, result, "rows", lambda r: f"{r['task']:24s} {r['explorer']:13s} "
                                                 + "  ".join(f"{k} {v}" for k, v in r.items()
                                                             if k not in ("task", "explorer")))


def bench_plan_diagnosis(args) -> int:
    from thick_agents.benchmarks.planning_diagnosis import run
    from thick_agents.benchmarks.zero_shot_bench import BENCH_PLANNER

    result = run(args.model, args.dataset, args.env, args.episodes, device=args.device,
                 planner={**BENCH_PLANNER, **parse_set(args.planner, "--planner")})
    if args.json:
        print(json.dumps(result))
        return 0
    for name, group in result.get("reward_head", {}).items():
        print(f"reward head, true {name:8s}: n={group['count']:5d}  predicted {group['pred_mean']} ± {group['pred_std']}")
    for ep in result["episodes"]:
        print(f"episode seed {ep['seed']}: success {ep['success']}, {ep['steps']} steps, return {ep['episode_return']}, "
              f"no-op fraction {ep['noop_fraction']}, plans {ep['plans']}, actions {ep['action_counts']}")
        st = ep["start"]
        print(f"  start: scripted solution imagined {st['scripted_solution']['imagined_return']} "
              f"vs CEM's best {st['cem_best']['imagined_return']} ({' '.join(st['cem_best']['actions'])})")
    return 0


def bench_director_goal(args) -> int:
    from thick_agents.benchmarks.director_goal_bench import run

    result = run(args.updates, args.seed, device=args.device, **parse_set(args.overrides))
    if args.json:
        print(json.dumps(result))
    else:
        print(f"worker reaches the shown goal in {result['worker_success']:.2f} of {result['pairs']} (start, goal) "
              f"pairs within {result['budget']} steps; a random walk {result['random_success']:.2f}")
    return 0


def bench_horizon(args) -> int:
    from thick_agents.benchmarks import horizon_bench as hb

    given = {"env_ids": args.env_ids, "algos": args.algos, "steps": args.steps, "out": args.out,
             "ppo_factor": args.ppo_factor}        # unset: the bench's defaults, or with --series the series'
    kwargs = {k: v for k, v in given.items() if v}
    run = hb.series if args.series else hb.bench
    result = run(seeds=args.seeds, dataset_steps=args.dataset_steps, eval_every=args.eval_every,
                 eval_episodes=args.eval_episodes, episodes=args.episodes, preset=args.preset,
                 overrides=parse_set(args.overrides), device=args.device, workers=args.workers,
                 progress=not args.json, recipe=not args.no_recipe, budget_threshold=args.budget_threshold,
                 wm_updates=args.wm_updates, wm_dataset=args.wm_dataset, subgoal_bonus=args.subgoal_bonus,
                 mcts_simulations=args.mcts_simulations, require_progress=args.require_progress,
                 subgoal_reward=args.subgoal_reward, **kwargs)

    def line(r: dict) -> str:
        budget = r.get("ppo_budget")
        limited = f" (limited by {'/'.join(budget['limited_by'])})" if budget and budget["factor"] > 1 else ""
        return (f"{r['env']:28s} {r['algo']:14s} success {r['success_mean']:.2f} ± {r['success_se']:.2f} over seeds "
                f"{r['seed_ids']}, return {r['return_mean']:.2f}, {r['env_steps']} env steps{limited}, "
                f"{r['train_s']:.0f} s")
    return emit(args, result, "results", line)
