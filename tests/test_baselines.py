"""Learning claims against baselines computed in the test.

- Director's manager: on abstract trajectories whose reward follows one skill class, its policy
  moves to that class; with a reward that ignores the skill (the control) it does not.
- Director's worker: shown a goal, it reaches the goal's cell more often than the exact random walk
  and than a fixed direction do, on a budget that fits the default run (``director_goal_bench.run``
  at 200 updates; the slow test in test_director runs 300).
- Plan2Explore: against the same agent with ``expl_intr_scale=0``, uniform random and a policy that
  always takes one direction (slow; see its docstring for what the fixed direction shows).

Each margin is stated with the values it was measured at (seeds as in the test, CPU, one thread).
"""
from __future__ import annotations

import numpy as np
import pytest
import torch

from test_director import tiny_director


# ------------------------------------------------------------------------- Director's manager
def _manager_preference(follow: bool, seed: int, updates: int = 30) -> tuple[float, float]:
    """P(first skill categorical = class 0) under the manager, before and after ``updates`` manager
    updates on imagined abstract trajectories (Hierarchy.manager_traj) whose extrinsic reward is 1
    on the steps of every segment whose skill has class 0 in its first categorical (``follow``),
    or 1 on every step (the control: the reward says nothing about the skill)."""
    agent = tiny_director(manager_expl_weight=0.0, actor_lr=1e-2)
    hier, wm = agent.hierarchy, agent.world_model
    K, H = hier.cfg.skill_duration, hier.cfg.director_horizon
    J, (G, C), gamma = H // K, hier.manager.actor.shape, hier.gamma
    torch.manual_seed(seed)
    N, F, D = 64, wm.rssm.feat_dim, wm.rssm.H
    feat = torch.randn(N, F)

    def preference() -> float:
        with torch.no_grad():
            return hier.manager.actor.net(feat).unflatten(-1, (G, C)).softmax(-1)[:, 0, 0].mean().item()

    before = preference()
    for _ in range(updates):
        with torch.no_grad():
            skills = torch.stack([hier.manager.actor(feat).sample() for _ in range(J)], 1)   # (N, J, G*C)
        hit = skills[:, :, 0] if follow else torch.ones(N, J)
        reward = torch.cat([torch.zeros(N, 1), hit.repeat_interleave(K, 1)], 1)              # (N, H+1)
        traj = {"feat": feat[:, None].expand(N, H + 1, F), "h": torch.zeros(N, H + 1, D), "skill": skills,
                "reward": reward, "discount": torch.full((N, H + 1), gamma), "weight": torch.ones(N, H + 1)}
        hier.manager.train_step(wm, None, traj=hier.manager_traj(traj))
    return before, preference()


@pytest.mark.parametrize("seed", [0, 1])
def test_director_manager_learns_the_skill_its_reward_follows(seed):
    """Measured (30 updates, actor_lr 1e-2): 0.107 -> 0.672 (seed 0), 0.099 -> 0.672 (seed 1);
    the control 0.107 -> 0.109. Asked: a rise of 0.3 over the computed start (1/8 at uniform
    logits), and a control that moves less than 0.05."""
    before, after = _manager_preference(follow=True, seed=seed)
    assert after >= before + 0.3, (before, after)
    before_c, after_c = _manager_preference(follow=False, seed=seed)
    assert abs(after_c - before_c) < 0.05, (before_c, after_c)


# -------------------------------------------------------------------------- Director's worker
def _fixed_direction_success(pairs) -> float:
    """The better of always-left and always-right over the (start, target) pairs: a fixed direction
    reaches exactly the targets on its side (every pair is within the budget of 8 steps)."""
    return max(np.mean([g < s for s, g in pairs]), np.mean([g > s for s, g in pairs]))


def test_director_worker_reaches_shown_goals_on_the_default_runs_budget():
    """200 updates (~35 s on one core; the slow test in test_director runs 300). Measured worker
    success over the 20 pairs: 0.8 (seed 0, the seed here), 1.0 (seed 1); the exact random walk
    0.223, a fixed direction 0.5. At 20-150 updates the worker scores 0.3-0.5, no better than a
    fixed direction: the budget is the smallest measured one that clears it. Asked: 0.2 over the
    fixed direction and 0.4 over the random walk."""
    from thick_agents.benchmarks.director_goal_bench import LENGTH, MIN_DISTANCE, run

    pairs = [(s, g) for s in range(LENGTH) for g in range(LENGTH) if abs(s - g) >= MIN_DISTANCE]
    fixed = _fixed_direction_success(pairs)
    assert fixed == 0.5
    result = run(updates=200, seed=0)
    assert result["worker_success"] >= fixed + 0.2, result
    assert result["worker_success"] >= result["random_success"] + 0.4, result


# ------------------------------------------------------------------------------ Plan2Explore
def _fixed_direction_cells(steps: int) -> int:
    from test_plan2explore import DriftChain

    env, seen = DriftChain(), set()
    env.reset(seed=0)
    for _ in range(steps):
        _, _, _, truncated, info = env.step(2)                  # always right
        seen.add(info["cell"])
        if truncated:
            env.reset()
    return len(seen)


def _p2e_cells(steps: int, seed: int, overrides: dict) -> int:
    """Cells of DriftChain that a Plan2Explore agent visits while it learns for ``steps``."""
    from stable_baselines3.common.callbacks import BaseCallback
    from test_plan2explore import DriftChain

    from thick_agents import Plan2Explore

    seen: set[int] = set()

    class Cells(BaseCallback):
        def _on_step(self) -> bool:
            seen.update(info["cell"] for info in self.locals["infos"])
            return True

    Plan2Explore(DriftChain(), preset="cpu-small", seed=seed, device="cpu", **overrides).learn(steps, callback=Cells())
    return len(seen)


@pytest.mark.slow
def test_plan2explore_beats_its_own_ablation_and_random_on_the_drift_chain():
    """~2-4 min on 2 cores (4 agents of 1000 env steps), hence slow. test_plan2explore's chain at its
    budget, with the actor entropy and the intrinsic-reward normalisation of the CPU recipe
    (actor_ent 0.1, expl_reward_norm 0.99), so that an actor without intrinsic reward stays near
    uniform: measured cells visited, seeds 0 / 1: Plan2Explore 11 / 14; the same agent with
    expl_intr_scale=0: 8 / 7; uniform random: 7 / 7. Asked: 2 cells over the ablation and 3 over
    random on each seed.

    With the default actor entropy (2e-3) the ablation reaches 16 / 8 cells (an actor without any
    reward drifts off uniform), as many as Plan2Explore's 16 / 16 on seed 0, so coverage there
    does not show that disagreement explores. And a policy that always steps right visits every
    cell but the start, 15 (asserted below; cells are counted after each step, for every explorer
    here): coverage on this chain cannot rank Plan2Explore above a fixed direction; on a chain that starts in the middle (two of four actions back to the start) a
    fixed direction covers 7 of 15 cells and Plan2Explore 12 / 11, but uniform random 11 / 12."""
    from test_plan2explore import EXPLORE, _random_cells

    steps, seeds = 1000, (0, 1)
    recipe = {**EXPLORE, "actor_ent": 0.1, "expl_reward_norm": 0.99}
    p2e = [_p2e_cells(steps, s, recipe) for s in seeds]
    ablation = [_p2e_cells(steps, s, {**recipe, "expl_intr_scale": 0.0}) for s in seeds]
    rand = [_random_cells(steps, s) for s in seeds]
    assert all(p >= a + 2 for p, a in zip(p2e, ablation)), (p2e, ablation)
    assert all(p >= r + 3 for p, r in zip(p2e, rand)), (p2e, rand)
    assert _fixed_direction_cells(steps) == 15                 # the limitation stated above
