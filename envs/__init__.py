"""THICK task suite as Gymnasium environments under the ``thick/`` namespace.

Importing this package (or ``thick_agents``) registers every id. Entry points are
strings, so MiniHack and Meta-World are imported only when such an env is made.

Observation of every task: ``Box(0, 255, (S, S, 3), uint8)`` with S = ``image_size``
(default 64). ``info["success"]`` is always present, and ``info["is_success"]`` with
the same value (the key SB3's ``Monitor`` and ``EvalCallback`` read).
"""
from __future__ import annotations

import gymnasium as gym
from gymnasium.envs.registration import register, registry

from .common import set_headless_rendering_default

set_headless_rendering_default()

# id -> (entry point, max_episode_steps, fixed kwargs). Steps are agent steps
# (action repeat, where a task has one, happens inside the env).
TASKS: dict[str, tuple[str, int, dict]] = {
    "thick/EscapeRoom-v0": (f"{__name__}.minihack.escape_room:EscapeRoomEnv", 400, {}),
    "thick/WandOfDeath-Advanced-v0": (f"{__name__}.minihack.wand_of_death:WandOfDeathAdvancedEnv", 400, {}),
    "thick/WaterCrossing-Ring-v0": (f"{__name__}.minihack.water_crossing:WaterCrossingRingEnv", 200, {}),
    "thick/KeyRoom-Fixed-S5-v0": (f"{__name__}.minihack.benchmark_tasks:KeyRoomFixedS5Env", 200, {}),
    "thick/River-v0": (f"{__name__}.minihack.benchmark_tasks:RiverEnv", 400, {}),
    "thick/PinPadThree-v0": (f"{__name__}.pinpad:PinPadEnv", 2000, {"n_pads": 3}),
    "thick/PinPadFour-v0": (f"{__name__}.pinpad:PinPadEnv", 2000, {"n_pads": 4}),
    "thick/PinPadFive-v0": (f"{__name__}.pinpad:PinPadEnv", 2000, {"n_pads": 5}),
    "thick/Pusher-Dense-v0": (f"{__name__}.multiworld.pusher:SawyerPusherEnv", 50, {"reward_type": "dense"}),
    "thick/Pusher-Sparse-v0": (f"{__name__}.multiworld.pusher:SawyerPusherEnv", 50, {"reward_type": "sparse"}),
    "thick/Door-v0": (f"{__name__}.multiworld.door:SawyerDoorEnv", 50, {}),
    "thick/PickUp-v0": (f"{__name__}.multiworld.pickup:SawyerPickUpEnv", 50, {}),
}
# Not from the paper: small pixel tasks that agents learn within minutes on 2 CPU cores (the
# demo, the learning tests and the CPU learning comparison). ``length`` sets the horizon.
EXTRA_TASKS: dict[str, tuple[str, int, dict]] = {
    "thick/Corridor-v0": (f"{__name__}.corridor:TwoGoalCorridorEnv", 8, {"length": 5, "max_steps": 8}),
    "thick/Corridor-Long-v0": (f"{__name__}.corridor:TwoGoalCorridorEnv", 20, {"length": 13, "max_steps": 20}),
    # The authors' release (not the paper): KeyRoom's mechanics in a corridor of length N, whose
    # shortest solution (2N + 4 steps) grows with N; ``length=`` gives any N from 2 to 12.
    **{f"thick/KeyCorridor-L{n}-v0": (f"{__name__}.minihack.key_corridor:KeyCorridorEnv", 200, {"length": n})
       for n in (2, 4, 6, 8, 10, 12)},
}

ENV_IDS: tuple[str, ...] = tuple(TASKS)          # the paper's tasks
EXTRA_IDS: tuple[str, ...] = tuple(EXTRA_TASKS)
MINIHACK_IDS = tuple(i for i, (ep, _, _) in TASKS.items() if ep.startswith(f"{__name__}.minihack"))
PINPAD_IDS = tuple(i for i, (ep, _, _) in TASKS.items() if ep.startswith(f"{__name__}.pinpad"))
KEYCORRIDOR_IDS = tuple(i for i in EXTRA_TASKS if i.startswith("thick/KeyCorridor-"))
SAWYER_IDS = tuple(i for i, (ep, _, _) in TASKS.items() if ep.startswith(f"{__name__}.multiworld"))


def _register_all() -> None:
    for env_id, (entry_point, max_steps, kwargs) in {**TASKS, **EXTRA_TASKS}.items():
        if env_id not in registry:
            register(id=env_id, entry_point=entry_point, max_episode_steps=max_steps, kwargs=dict(kwargs))


def check_env_id(env_id: str):
    """The registered spec of ``env_id``, or a ValueError in one line that lists the toolkit's tasks."""
    try:
        return gym.spec(env_id)
    except gym.error.Error as exc:
        thick = sorted(k for k in registry if k.startswith("thick/"))
        raise ValueError(f"unknown env id {env_id!r} ({type(exc).__name__}); the toolkit's tasks are "
                         f"{', '.join(thick[:6])}, ... ({len(thick)} in all; thick_envs.ENV_IDS + thick_envs.EXTRA_IDS "
                         f"list them)") from None


def make_raw_backend(env_id: str, **kwargs):
    """The backend a registered task wraps (raw MiniHack / Meta-World env, or the bare
    PinPad env), for measuring wrapper overhead side by side (``thick bench env``)."""
    import importlib

    entry_point, _, fixed = {**TASKS, **EXTRA_TASKS}[env_id]
    module, cls_name = entry_point.split(":")
    cls = getattr(importlib.import_module(module), cls_name)
    return cls.raw_backend(**{**fixed, **kwargs})


_register_all()

__all__ = ["ENV_IDS", "EXTRA_IDS", "EXTRA_TASKS", "KEYCORRIDOR_IDS", "MINIHACK_IDS", "PINPAD_IDS", "SAWYER_IDS", "TASKS", "check_env_id",
           "make_raw_backend"]
