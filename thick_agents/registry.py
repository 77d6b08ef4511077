"""The one list of the toolkit's algorithms: the CLI, ``thick compare``, the benchmarks,
``load_agent`` and ``thick_agents.<Class>`` all read it.

Adding an algorithm: write its class under ``thick_agents/algorithms/`` and add one
``AlgoSpec`` here. Importing this module imports no torch.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass


@dataclass(frozen=True)
class AlgoSpec:
    name: str           # the CLI's --algo name
    class_name: str     # thick_agents.<class_name>
    module: str         # where the class lives
    kind: str           # "dreamer" (actor-critic in imagination) or "planner" (MPC; trains offline too)
    thick: bool         # a THICK world model (C-RSSM + high level) or the flat baseline
    summary: str


ALGORITHMS: dict[str, AlgoSpec] = {spec.name: spec for spec in (
    AlgoSpec("thick-dreamer", "ThickDreamer", "thick_agents.algorithms.dreamer", "dreamer", True,
             "THICK Dreamer (Sec. 2.3.1): V^lambda mixed with the long-horizon value"),
    AlgoSpec("dreamer", "DreamerV2", "thick_agents.algorithms.dreamer", "dreamer", False,
             "DreamerV2, the flat baseline"),
    AlgoSpec("thick-planet", "ThickPlaNet", "thick_agents.algorithms.planet", "planner", True,
             "THICK PlaNet (Sec. 2.3.2): MCTS subgoals + subgoal-guided CEM"),
    AlgoSpec("planet", "PlaNet", "thick_agents.algorithms.planet", "planner", False,
             "PlaNet (CEM), the flat baseline"),
    AlgoSpec("director", "Director", "thick_agents.algorithms.director", "dreamer", False,
             "Director (Hafner et al. 2022): manager goals every K = 8 steps, goal-conditioned worker"),
    AlgoSpec("plan2explore", "Plan2Explore", "thick_agents.algorithms.plan2explore", "dreamer", False,
             "Plan2Explore: DreamerV2 on an ensemble-disagreement reward (the explorer of Sec. 3.3)"),
)}


def algo_names(kind: str | None = None) -> tuple[str, ...]:
    """The algorithms' names (the CLI's ``--algo``), optionally of one kind (``dreamer`` / ``planner``)."""
    return tuple(n for n, s in ALGORITHMS.items() if kind is None or s.kind == kind)


def spec(name: str) -> AlgoSpec:
    if name not in ALGORITHMS:
        raise ValueError(f"unknown algo={name!r}; choose one of {', '.join(ALGORITHMS)}")
    return ALGORITHMS[name]


def algo_class(name: str) -> type:
    """The class behind an algorithm's name."""
    s = spec(name)
    return getattr(importlib.import_module(s.module), s.class_name)


def class_by_name(class_name: str) -> type:
    """The class named ``class_name`` (as a checkpoint records it)."""
    for s in ALGORITHMS.values():
        if s.class_name == class_name:
            return getattr(importlib.import_module(s.module), s.class_name)
    raise ValueError(f"not a THICK toolkit algorithm: {class_name!r}")


CLASS_NAMES = tuple(s.class_name for s in ALGORITHMS.values())
