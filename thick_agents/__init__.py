"""THICK toolkit: hierarchical world models (Gumbsch et al., ICLR 2024) for Gymnasium.

Importing ``thick_agents`` registers the ``thick/*`` environments.
"""
from __future__ import annotations

import thick_envs as _envs  # noqa: F401  (registers thick/* ids)

__version__ = "0.1.0"
__all__ = ["__version__", "DreamerV2", "ThickDreamer", "PlaNet", "ThickPlaNet", "Plan2Explore", "ThickPolicy", "PlannerPolicy",
           "ThickFeatures", "ThickSubgoals"]
WRAPPERS = ("ThickFeatures", "ThickSubgoals", "VecThickFeatures", "VecThickSubgoals")


def __getattr__(name):  # lazy: `import thick_agents` only registers envs, torch loads on use
    from thick_agents.registry import CLASS_NAMES, class_by_name

    if name in CLASS_NAMES:
        return class_by_name(name)
    if name == "ThickPolicy":
        from thick_agents.sb3 import ThickPolicy

        return ThickPolicy
    if name in WRAPPERS:
        from thick_agents.sb3 import wrappers

        return getattr(wrappers, name)
    if name == "PlannerPolicy":
        from thick_agents.sb3.planner_policy import PlannerPolicy

        return PlannerPolicy
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
