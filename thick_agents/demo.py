"""``make demo`` / ``thick demo``: THICK Dreamer learns a task on CPU, in about ten minutes.

1. trains ``ThickDreamer`` (``cpu-small`` + ``config.CPU_RECIPE``) on ``thick/Corridor-v0`` for
   ``steps`` env steps, with SB3's EvalCallback / CheckpointCallback and TensorBoard logs
   (``thick train``'s run layout: ``model.zip``, ``replay/``, ``checkpoints/``,
   ``evaluations.npz``, ``learning_curve.png``, ``thick-dreamer_1/``);
2. evaluates it against a uniformly random policy on the same 50 episodes (``demo.json``);
3. trains a THICK world model on KeyCorridor-L2's scripted data (``thick bench contexts``'s data)
   and draws its contexts, context changes, the key pickup and the door opening and the
   high level's predictions on a solved episode (``contexts.png``, as ``thick viz contexts``;
   that model is ``world_model_contexts.pt``, the agent's own world model ``world_model.pt``);
4. plays KeyCorridor-L2 zero-shot with THICK PlaNet on that contexts model (MCTS subgoals + CEM,
   ``thick bench zero-shot``'s cheap planner) against uniform random actions, and draws one
   episode's subgoal strip: frame | decoded subgoal | the action taken (``planning.png``; each
   row's label wrapped to the strip's width). The corridor's shortest solution is 8 steps, inside
   PlaNet's horizon; this model, trained for the demo's budget, has not solved it (0 of 10 in
   docs/results/demo.md; ``thick bench zero-shot``'s models solve 8 to 17 of 20);
5. plays one random episode of every registered task (``contact_sheet.png``, ``step_rates.json``;
   skip with ``--no-tasks``).

Ctrl-C during training keeps the agent (``model.zip``) and its replay, as ``thick train`` does.
"""
from __future__ import annotations

import time
from pathlib import Path

import gymnasium as gym

import thick_envs
from thick_agents.atomic import write_json
from thick_agents.config import LINEAR_GATE
from thick_agents.viz import contact_sheet, pick_frames, save_png

DEMO_ENV = "thick/Corridor-v0"
DEMO_STEPS = 800
# a task whose contexts have events to mark (key pickup, door) and which a planner may solve
# zero-shot: the 2-cell key corridor, 8 steps from start to exit. On the 4-cell one this model's contexts
# did not change at all within the demo's 1000 updates (change rate 0.0); here they mark every key
# pickup (docs/results/demo.md).
CONTEXTS_ENV = "thick/KeyCorridor-L2-v0"
CONTEXTS_STEPS, CONTEXTS_UPDATES = 3000, 1000
# The contexts model has ~8 of the demo's ten minutes: the release's linear gate and the faster
# dual step, which placed KeyRoom's changes at the key pickup within 1000 updates (README, "make
# demo"; the corridor has KeyRoom's events). cpu-small's one-hidden-layer gate needs ~2000
# (``thick bench contexts``'s default).
CONTEXTS_OVERRIDES = LINEAR_GATE


def contexts_demo(out: str | Path = "runs/demo", env_id: str = CONTEXTS_ENV, steps: int = CONTEXTS_STEPS,
                  updates: int = CONTEXTS_UPDATES, seed: int = 0, progress: bool = True, **overrides) -> dict:
    """A THICK world model trained on the task's scripted data (``thick bench contexts``'s
    data and training; ``cpu-small`` with ``CONTEXTS_OVERRIDES``, then ``overrides``), saved as
    ``world_model_contexts.pt``, and ``contexts.png``: one solved episode with its context
    changes and the task events (key pickup, door) marked.
    Returns the paths and the model's Table-2 score on the whole dataset."""
    from thick_agents.benchmarks.contexts_bench import train_and_score
    from thick_agents.config import load_preset
    from thick_agents.viz.contexts import context_figure

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cfg = load_preset("cpu-small", **{**CONTEXTS_OVERRIDES, **overrides})
    model, data, score = train_and_score(env_id, cfg, steps, updates, seed=seed, progress=progress)
    wm_path = out / "world_model_contexts.pt"
    model.save(wm_path)
    # the episode drawn: the first solved one without the detour in which every event happened
    kinds = list(data.events)
    pick = next((i for i, ok in enumerate(data.solved) if ok and not data.detours[i]
                 and all(data.events[k][i].any() for k in kinds)), 0)
    episode = data.replay.episodes[pick]
    image, _ = context_figure(model, episode, 0, len(episode["image"]),
                              events={k: data.events[k][pick] for k in kinds})
    png = save_png(out / "contexts.png", image)
    return {"env": env_id, "updates": updates, "dataset_steps": len(data.replay), "episode": pick,
            "contexts_png": str(png), "world_model": str(wm_path),
            **{k: score[k] for k in ("table2_event", "table2_pct", "chance_pct", "change_rate")}}


PLANNING_EPISODES, PLANNING_MAX_STEPS = 3, 60   # ~1 minute of the demo (≈ 0.3 s per planned action)


def planning_demo(out: str | Path, world_model_path: str | Path, env_id: str = CONTEXTS_ENV,
                  episodes: int = PLANNING_EPISODES, max_steps: int = PLANNING_MAX_STEPS, seed: int = 0,
                  progress: bool = True) -> dict:
    """THICK PlaNet with the contexts model's world model on ``episodes`` episodes of ``env_id``
    (at most ``max_steps`` steps each) and a uniformly random policy on the same episodes;
    ``planning.png`` is the first episode's subgoal strip. Returns both success rates and returns,
    THICK PlaNet's no-op fraction and plans per episode. (PlaNet needs a flat world model, which the
    demo does not train: ``thick bench zero-shot`` compares the two.)"""
    import shutil

    from thick_agents.algorithms.planet import ThickPlaNet
    from thick_agents.benchmarks.zero_shot_bench import BENCH_PLANNER
    from thick_agents.evaluate import evaluate_agent
    from thick_agents.world_model import ThickWorldModel

    out = Path(out)
    wm = ThickWorldModel.load(world_model_path)
    agent = ThickPlaNet(env_id, preset="cpu-small", seed=seed, **CONTEXTS_OVERRIDES)
    agent.world_model.load_state_dict(wm.state_dict())
    agent.set_planner(**BENCH_PLANNER)
    first = 10_000 + seed
    planned = evaluate_agent(agent, env_id, episodes, first, out / "planning", max_steps=max_steps, progress=progress)
    rand = evaluate_agent(_RandomAgent(agent.action_space.n, seed), env_id, episodes, first, None, max_steps=max_steps)
    png = out / "planning.png"
    if planned["subgoal_pngs"]:
        shutil.copyfile(planned["subgoal_pngs"][0], png)
    keys = ("success_rate", "mean_return")
    return {"env": env_id, "episodes": episodes, "max_steps": max_steps, "planner": BENCH_PLANNER,
            "planning_png": str(png) if png.exists() else None,
            "thick_planet": {**{k: planned[k] for k in keys}, "noop_fraction": planned["noop_fraction"],
                             "high_level_plans_per_episode": planned["high_level_plans_per_episode"]},
            "random": {k: rand[k] for k in keys}}


class _RandomAgent:
    """Uniformly random actions with SB3's ``predict`` (for ``evaluate_agent``)."""

    def __init__(self, n_actions: int, seed: int = 0):
        import numpy as np

        self.n, self.rng, self.env_id = int(n_actions), np.random.default_rng(seed), None

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        return self.rng.integers(self.n, size=len(obs)), None


def play_random_episode(env_id: str, seed: int = 0, max_steps: int | None = None) -> dict:
    """One random episode: its frames, return, length, success and steps/s."""
    env = gym.make(env_id)
    env.action_space.seed(seed)
    obs, _ = env.reset(seed=seed)
    frames, ret, success = [obs], 0.0, False
    limit = max_steps or env.spec.max_episode_steps
    start = time.perf_counter()
    for _ in range(limit):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        frames.append(obs)
        ret += float(reward)
        success = success or bool(info["success"])
        if terminated or truncated:
            break
    elapsed = time.perf_counter() - start
    env.close()
    steps = len(frames) - 1
    return {"id": env_id, "frames": frames, "return": ret, "length": steps, "success": success,
            "steps_per_s": steps / elapsed}


def play_tasks(out: str | Path = "runs/demo", env_ids=None, seed: int = 0, frames_per_row: int = 10,
               max_steps: int | None = None, console=None) -> dict:
    """One random episode of every task: a contact sheet (one row per task) and step rates."""
    from rich.console import Console
    from rich.table import Table
    from tqdm import tqdm

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    ids = list(env_ids or thick_envs.ENV_IDS)
    episodes = []
    for env_id in tqdm(ids, desc="random episodes"):
        episodes.append(play_random_episode(env_id, seed=seed, max_steps=max_steps))
    rows = [(f"{e['id']}  return {e['return']:+.2f}  {e['length']} steps", pick_frames(e["frames"], frames_per_row))
            for e in episodes]
    sheet = save_png(out / "contact_sheet.png", contact_sheet(rows))
    summary = [{k: (round(v, 3) if isinstance(v, float) else v) for k, v in e.items() if k != "frames"}
               for e in episodes]
    table_path = out / "step_rates.json"
    write_json(table_path, {"random_episodes": summary})

    table = Table(title="Random policy, one episode per task")
    for col in ("id", "steps", "return", "success", "steps/s"):
        table.add_column(col, justify="right" if col != "id" else "left")
    for e in summary:
        table.add_row(e["id"], str(e["length"]), f"{e['return']:+.2f}", str(e["success"]), f"{e['steps_per_s']:.0f}")
    console = console or Console()
    console.print(table)
    console.print(f"contact sheet: {sheet}\nstep rates:    {table_path}", soft_wrap=True)  # paths unbroken
    return {"contact_sheet": str(sheet), "table": str(table_path), "episodes": summary}


def run_demo(out: str | Path = "runs/demo", steps: int = DEMO_STEPS, seed: int = 0, env_id: str = DEMO_ENV,
             eval_episodes: int = 50, tasks: bool = True, env_ids=None, max_steps: int | None = None,
             progress_bar: bool = True, contexts_steps: int = CONTEXTS_STEPS,
             contexts_updates: int = CONTEXTS_UPDATES, planning_episodes: int = PLANNING_EPISODES) -> dict:
    """The main job (see the module docstring). Returns the paths and the evaluation figures."""
    from rich.console import Console
    from rich.table import Table

    from thick_agents.config import CPU_RECIPE
    from thick_agents.train import train_agent
    from thick_agents.trials import evaluate_model

    out = Path(out)
    console = Console()
    console.print(f"[bold]THICK Dreamer[/bold] on {env_id}: {steps} env steps, preset cpu-small + CPU recipe "
                  f"{CPU_RECIPE}")
    start = time.perf_counter()
    run = train_agent("thick-dreamer", env_id, "cpu-small", steps, seed, str(out), "auto", CPU_RECIPE,
                      eval_every=max(steps // 6, 1), eval_episodes=20, checkpoint_every=max(steps // 2, 1),
                      progress_bar=progress_bar, verbose=0, overwrite=True)  # the demo always starts afresh
    train_s = time.perf_counter() - start
    agent = run.pop("agent")
    trained = evaluate_model(agent, env_id, eval_episodes, agent.cfg.data.image_size, seed)
    random = evaluate_model(None, env_id, eval_episodes, None, seed)
    wm_path = out / "world_model.pt"
    agent.world_model.save(wm_path)
    console.print(f"[bold]Contexts[/bold]: a THICK world model on {CONTEXTS_ENV}'s scripted data "
                  f"({contexts_steps} env steps, {contexts_updates} updates)")
    contexts = contexts_demo(out, steps=contexts_steps, updates=contexts_updates, seed=seed, progress=progress_bar)
    console.print(f"[bold]Planning[/bold]: THICK PlaNet on {CONTEXTS_ENV} with that world model, zero-shot "
                  f"({planning_episodes} episodes of at most {PLANNING_MAX_STEPS} steps)")
    planning = planning_demo(out, contexts["world_model"], episodes=planning_episodes, seed=seed,
                             progress=progress_bar)
    result = {"env": env_id, "steps": run["steps"], "updates": run["updates"], "train_s": round(train_s, 1),
              "interrupted": run["interrupted"], "eval_episodes": eval_episodes,
              "thick_dreamer": {k: trained[k] for k in ("mean_return", "success_rate")},
              "random": {k: random[k] for k in ("mean_return", "success_rate")},
              "model": run["model"], "learning_curve": run["learning_curve"], "contexts_png": contexts["contexts_png"],
              "contexts": {k: v for k, v in contexts.items() if k != "contexts_png"},
              "planning_png": planning["planning_png"], "planning": planning,
              "world_model": str(wm_path), "tensorboard": str(out)}
    if tasks:
        result["tasks"] = {k: v for k, v in play_tasks(out, env_ids, seed, max_steps=max_steps,
                                                       console=console).items() if k != "episodes"}
    write_json(out / "demo.json", result)

    table = Table(title=f"{env_id}: {eval_episodes} evaluation episodes after {run['steps']} env steps "
                        f"({train_s / 60:.1f} min)")
    for col in ("policy", "success rate", "mean return"):
        table.add_column(col)
    for name, r in (("THICK Dreamer (deterministic)", trained), ("uniform random", random)):
        table.add_row(name, f"{r['success_rate']:.2f}", f"{r['mean_return']:.2f}")
    console.print(table)
    plan_table = Table(title=f"{CONTEXTS_ENV} zero-shot: {planning['episodes']} episodes of at most "
                             f"{planning['max_steps']} steps")
    for col in ("policy", "success rate", "mean return"):
        plan_table.add_column(col)
    for name, key in (("THICK PlaNet (contexts model)", "thick_planet"), ("uniform random", "random")):
        plan_table.add_row(name, f"{planning[key]['success_rate']:.2f}", f"{planning[key]['mean_return']:.2f}")
    console.print(plan_table)
    console.print(f"outputs in {out}/:\n  agent checkpoint  {run['model']}\n  learning curve    {run['learning_curve']}"
                  f"\n  contexts figure   {contexts['contexts_png']} (Table-2 score {contexts['table2_pct']:.0f} % of "
                  f"key pickups, chance {contexts['chance_pct']:.0f} %)\n  planning strip    {planning['planning_png']}\n  world model       {wm_path}\n  summary           {out / 'demo.json'}"
                  f"\n  TensorBoard       tensorboard --logdir {out}", soft_wrap=True)  # paths stay copyable
    return result
