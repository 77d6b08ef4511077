"""Exploration coverage: Plan2Explore against ``sticky-random`` (and i.i.d. ``uniform-random``
actions, Plan2Explore's prefill) at the same env-step budget.

The table of docs/results/plan2explore.md. Each explorer steps the task for ``steps`` env steps (Plan2Explore learning
online from a fresh agent, ``cpu-small`` + ``overrides``; sticky-random with p = 0.8) and the
counts come from each step's reward and ``info``:

- every task: rewarded steps (reward > 0; on Door the reward is the opening angle, so any
  opening counts);
- PinPad: pad presses (a new pad appended to ``info["sequence"]``);
- Pusher: steps with the puck moved, i.e. its goal distance more than 1 cm off the initial one;
- Door: the largest door angle reached (radians; 1.0 is success).

``--action-repeat R``: Plan2Explore acts every R env steps for ``steps // R`` agent steps, so every
explorer gets the same env steps (PinPad: ``PinPadEnv(action_repeat=R)``; the Sawyer tasks, whose
env step is already the paper's 2 Meta-World steps: ``thick_envs.wrappers.ActionRepeat`` around
the registered env, its ``info["substeps"]`` counted one by one); sticky-random and uniform-random stay at one
env step per action (sticky-random is the reference), and a ``uniform-random-repeat`` row (i.i.d.
uniform actions, each repeated R times) shows how much the repeat alone gives. Counts are of
env steps.

Run: ``thick bench coverage [--steps 10000] [--env TASK ...] [--set k=v ...] --json`` (or
``python -m thick_agents.benchmarks.coverage_bench 10000 [TASK ...] [--set k=v ...]``); one JSON
object (``rows``: one per task and explorer).
"""
from __future__ import annotations

import json
import sys
import time

TASKS = ("thick/PinPadThree-v0", "thick/Pusher-Sparse-v0", "thick/Door-v0")


class Coverage:
    """Counts over a stream of ``(reward, info, episode_done)`` steps (module docstring)."""

    def __init__(self):
        self.steps = self.outer_steps = self.rewarded = self.presses = self.moved = 0
        self.max_angle = 0.0
        self._sequence: tuple = ()

    def __call__(self, reward: float, info: dict, done: bool) -> None:
        if "substeps" in info:                       # ActionRepeat: count its env steps one by one
            *inner, last = info["substeps"]
            for r, step_info in inner:
                self._count(r, step_info, False)
            self._count(last[0], info, done)
            self.outer_steps += 1
            return
        self.outer_steps += 1
        self._count(reward, info, done)

    def _count(self, reward: float, info: dict, done: bool) -> None:
        self.steps += 1
        self.rewarded += int(reward > 0)
        sequence = tuple(info.get("sequence", ()))
        self.presses += max(0, len(sequence) - len(self._sequence))   # an agent step may hold R moves
        self._sequence = () if done else sequence
        if "initial_distance" in info:
            self.moved += int(abs(info["distance"] - info["initial_distance"]) > 0.01)
        if "door_angle" in info:
            self.max_angle = max(self.max_angle, float(info["door_angle"]))

    def row(self, task: str, explorer: str, seconds: float, action_repeat: int = 1) -> dict:
        steps = self.steps if self.steps != self.outer_steps else self.steps * action_repeat   # PinPad's own repeat
        out = {"task": task, "explorer": explorer, "steps": steps, "rewarded_steps": self.rewarded,
               "seconds": round(seconds, 1)}
        if action_repeat != 1:
            out["action_repeat"] = action_repeat
        if "PinPad" in task:
            out["pad_presses"] = self.presses
        if "Pusher" in task:
            out["puck_moved_steps"] = self.moved
        if "Door" in task:
            out["max_door_angle"] = round(self.max_angle, 4)
        return out


def make_repeated(task: str, action_repeat: int = 1, **env_kwargs):
    """``gym.make(task)`` acting every ``action_repeat`` env steps (module docstring)."""
    import gymnasium as gym

    import thick_envs  # noqa: F401
    from thick_envs.wrappers import ActionRepeat

    if action_repeat == 1:
        return gym.make(task, **env_kwargs)
    if "PinPad" in task:
        return gym.make(task, action_repeat=action_repeat, **env_kwargs)
    return ActionRepeat(gym.make(task, **env_kwargs), action_repeat)


def sticky_random(task: str, steps: int, seed: int = 0, image_size: int = 32, repeat_prob: float = 0.8,
                  action_repeat: int = 1) -> Coverage:
    """``steps`` env steps of the datasets' sticky-random explorer (``repeat_prob`` 0: i.i.d. uniform
    actions, which is what Plan2Explore's random prefill is), one action per ``action_repeat`` env
    steps (PinPad's own repeat)."""
    from thick_agents.data.datasets import StickyRandomPolicy

    env = make_repeated(task, action_repeat, image_size=image_size)
    policy, cov = StickyRandomPolicy(repeat_prob, seed), Coverage()
    env.action_space.seed(seed)
    obs, _ = env.reset(seed=seed)
    for _ in range(steps // action_repeat):
        obs, reward, terminated, truncated, info = env.step(policy(obs, env))
        cov(float(reward), info, terminated or truncated)
        if terminated or truncated:
            obs, _ = env.reset()
    env.close()
    return cov


def plan2explore(task: str, steps: int, seed: int = 0, overrides: dict | None = None, device: str = "cpu",
                 action_repeat: int = 1) -> Coverage:
    """Plan2Explore learning online for ``steps`` env steps, ``steps // action_repeat`` agent steps."""
    from stable_baselines3.common.callbacks import BaseCallback

    from thick_agents.algorithms.plan2explore import Plan2Explore

    cov = Coverage()

    class Count(BaseCallback):
        def _on_step(self) -> bool:
            for reward, info, done in zip(self.locals["rewards"], self.locals["infos"], self.locals["dones"]):
                cov(float(reward), info, bool(done))
            return True

    from thick_agents.config import load_preset

    image_size = load_preset("cpu-small", **(overrides or {})).data.image_size
    env = make_repeated(task, action_repeat, image_size=image_size)
    env.reset(seed=seed)
    agent = Plan2Explore(env, preset="cpu-small", seed=seed, device=device, **(overrides or {}))
    agent.learn(steps // action_repeat, callback=Count())
    return cov


def main(argv: list[str] | None = None) -> dict:
    from thick_agents.config import parse_overrides

    args = list(sys.argv[1:] if argv is None else argv)
    steps = int(args.pop(0)) if args else 10_000
    sets = [args[i + 1] for i, a in enumerate(args) if a == "--set"]
    tasks = [a for i, a in enumerate(args) if a != "--set" and (i == 0 or args[i - 1] != "--set")] or list(TASKS)
    return bench(tasks, steps, overrides=parse_overrides(sets))


def bench(tasks: list[str], steps: int, seed: int = 0, device: str = "cpu", overrides: dict | None = None,
          action_repeat: int = 1) -> dict:
    """Both explorers on every task: ``{"benchmark", "steps", "seed", "overrides", "action_repeat", "rows"}``."""
    overrides = overrides or {}
    if action_repeat < 1:
        raise ValueError(f"action_repeat must be >= 1, got {action_repeat}")
    rows = []
    explorers = [("sticky-random", 1, lambda t: sticky_random(t, steps, seed)),
                 ("uniform-random", 1, lambda t: sticky_random(t, steps, seed, repeat_prob=0.0))]
    if action_repeat != 1:   # the ablation: how much of Plan2Explore's coverage the repeat alone gives
        explorers.append(("uniform-random-repeat", action_repeat,
                          lambda t: sticky_random(t, steps, seed, repeat_prob=0.0, action_repeat=action_repeat)))
    explorers.append(("plan2explore", action_repeat, lambda t: plan2explore(t, steps, seed, overrides, device,
                                                                             action_repeat)))
    for task in tasks:
        for name, repeat, run in explorers:
            start = time.time()
            rows.append(run(task).row(task, name, time.time() - start, repeat))
    return {"benchmark": "coverage", "steps": steps, "seed": seed, "overrides": overrides,
            "action_repeat": action_repeat, "rows": rows}


if __name__ == "__main__":
    print(json.dumps(main()))
