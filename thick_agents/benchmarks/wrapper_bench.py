"""``thick bench wrappers``: what ``VecThickFeatures`` / ``VecThickSubgoals`` cost per env step.

Three VecEnvs of ``n_envs`` copies of one task (SB3's ``DummyVecEnv``, the envs made at the world
model's image size) are stepped with the same random actions after a warm-up: the plain VecEnv,
the VecEnv under ``VecThickFeatures`` and under ``VecThickSubgoals``. They alternate in ``rounds``
rounds of ``steps`` VecEnv steps inside one process (these machines are noisy) and each kind's
best round is kept. Per kind: ``vec_steps_per_s``, ``env_steps_per_s`` (x n_envs),
``ms_per_vec_step``; for the wrappers also ``added_ms_per_vec_step`` (over the plain VecEnv: the
filter for all n envs, one batched call) and ``added_ms_per_env_step`` (that / n_envs), and for
subgoals ``replans_per_env_step`` (MCTS plans: the cost depends on how often the model's contexts
change, so time a trained model with ``model=PATH``; an untrained one is the default).

``subgoal_plans`` times what a replan costs, side by side in the same rounds: MCTS subgoal plans
for the ``n_envs`` filter states the subgoal VecEnv ends in, all in one batched search
(``SubgoalMPC.plan_subgoals``, what the wrapper runs when several envs replan at one step) and one
env after another (``plan_subgoal`` each): ms per plan for both and their ratio.
"""
from __future__ import annotations

import time

import numpy as np


def _rate(venv, n_steps: int, rng: np.random.Generator) -> tuple[float, float]:
    """(VecEnv steps per second, subgoal replans per env step) over ``n_steps`` random-action steps."""
    space, n = venv.action_space, venv.num_envs
    actions = [np.array([rng.integers(space.n) for _ in range(n)]) for _ in range(n_steps)]
    replans = 0
    start = time.perf_counter()
    for a in actions:
        _, _, _, infos = venv.step(a)
        replans += sum(bool(i.get("thick", {}).get("replanned")) for i in infos)
    return n_steps / (time.perf_counter() - start), replans / (n_steps * n)


def _plan_ms(planner, c, z, batched: bool) -> float:
    """ms per subgoal plan for the ``len(c)`` states ``c``, ``z``: one batched search or one each."""
    start = time.perf_counter()
    if batched:
        planner.plan_subgoals(c, z, noise=False)
    else:
        for i in range(len(c)):
            planner.plan_subgoal(c[i], z[i], noise=False)
    return 1000.0 * (time.perf_counter() - start) / len(c)


def bench(env_id: str = "thick/KeyRoom-Fixed-S5-v0", n_envs: int = 8, preset: str = "cpu-small", steps: int = 200,
          rounds: int = 3, warmup: int = 20, model: str | None = None, simulations: int | None = None,
          threads: int | None = 1, seed: int = 0) -> dict:
    """Time the three kinds (module docstring); ``threads``: torch threads (None: as set)."""
    import gymnasium as gym
    import torch
    from stable_baselines3.common.vec_env import DummyVecEnv

    import thick_envs  # noqa: F401
    from thick_agents.config import load_preset
    from thick_agents.data.collect import action_dim
    from thick_agents.sb3.wrappers import VecThickFeatures, VecThickSubgoals, load_world_model
    from thick_agents.world_model.thick_world_model import ThickWorldModel

    if threads:
        torch.set_num_threads(threads)
    probe = gym.make(env_id)
    if not isinstance(probe.action_space, gym.spaces.Discrete):
        probe.close()
        raise ValueError(f"thick bench wrappers steps Discrete tasks; {env_id} has {probe.action_space}")
    if model is None:
        torch.manual_seed(seed)
        wm = ThickWorldModel(load_preset(preset), action_dim(probe.action_space))
        source = f"untrained {preset}"
    else:
        wm, info = load_world_model(model)
        source, preset = info["path"], wm.cfg.name
    probe.close()
    S = wm.cfg.data.image_size

    def venv():
        v = DummyVecEnv([lambda: gym.make(env_id, image_size=S) for _ in range(n_envs)])
        v.seed(seed)
        v.reset()
        return v

    plain = venv()
    features = VecThickFeatures(venv(), wm)
    subgoals = VecThickSubgoals(venv(), wm, simulations=simulations)
    kinds = {"plain": plain, "features": features, "subgoals": subgoals}
    for v in (features, subgoals):
        v.reset()
    rng = np.random.default_rng(seed)
    for v in kinds.values():
        _rate(v, warmup, rng)
    rates = {k: [] for k in kinds}
    replans = []
    for _ in range(rounds):
        for name, v in kinds.items():
            rate, replan = _rate(v, steps, rng)
            rates[name].append(rate)
            if name == "subgoals":
                replans.append(replan)
    planner, state = subgoals.core.planner, subgoals.core.state
    c, z = torch.as_tensor(state.c), torch.as_tensor(state.z)
    plan_ms = {"batched": [], "one_by_one": []}
    for _ in range(rounds):
        for way in plan_ms:
            plan_ms[way].append(_plan_ms(planner, c, z, way == "batched"))
    for v in kinds.values():
        v.close()
    best = {k: max(r) for k, r in rates.items()}
    ms = {k: 1000.0 / r for k, r in best.items()}
    result = {"env": env_id, "n_envs": n_envs, "preset": preset, "model": source, "image_size": S,
              "torch_threads": torch.get_num_threads(), "steps": steps, "rounds": rounds,
              "mcts_simulations": subgoals.core.planner.simulations}
    for name in kinds:
        row = {"vec_steps_per_s": round(best[name], 1), "env_steps_per_s": round(best[name] * n_envs, 1),
               "ms_per_vec_step": round(ms[name], 3)}
        if name != "plain":
            added = ms[name] - ms["plain"]
            row.update(added_ms_per_vec_step=round(added, 3), added_ms_per_env_step=round(added / n_envs, 3))
        result[name] = row
    result["subgoals"]["replans_per_env_step"] = round(float(np.mean(replans)), 4)
    fastest = {way: min(t) for way, t in plan_ms.items()}
    result["subgoal_plans"] = {"plans": n_envs, "batched_ms_per_plan": round(fastest["batched"], 2),
                               "one_by_one_ms_per_plan": round(fastest["one_by_one"], 2),
                               "batch_speedup": round(fastest["one_by_one"] / fastest["batched"], 2)}
    return result
