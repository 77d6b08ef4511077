"""MiniHack benchmark levels with THICK's action subsets: KeyRoom-Fixed-S5 and River."""
from __future__ import annotations

import os
import warnings

from ..minihack.base import MiniHackTaskEnv, _import_minihack


class KeyRoomFixedS5Env(MiniHackTaskEnv):
    """MiniHack's KeyRoom-Fixed-S5 (``minihack/dat/key_and_door.des``, Fig. 9b).

    ## Description
    A lit 5x5 room with a 2x2 subroom behind a locked door at a fixed position; the
    agent, the key ("The Master Key of Thievery") and the staircase down (inside the
    subroom) are placed at random by NetHack's level RNG (reproducible with the seed).

    ## Action Space
    ``Discrete(6)`` = [N, E, S, W, PICKUP, APPLY]; autopickup off.
    * APPLY with the key from any cell adjacent to the door, diagonals included (paper E.1):
      unlocks and opens the door in one agent step; otherwise no effect.
    * PICKUP: takes the key (same one-item/exchange logic as the other tasks).

    ## Observation Space
    ``Box(0, 255, (S, S, 3), uint8)`` (5x5 ``pixel_crop`` resized).

    ## Rewards
    +1 on reaching the staircase down; -0.01 for a step that does not advance the game
    clock; 0 on death.

    ## Starting State
    The agent, the key and the exit at random cells (NetHack's level RNG); the door locked.

    ## Episode End
    Terminated: exit reached or agent dead. Truncated: TimeLimit at 200 steps.
    Info: ``success``, ``death``, ``item_picked_up``, ``noop`` (the step drew the penalty). ``is_success`` mirrors ``success``.

    ## Arguments
    ``image_size`` (S, default 64), ``render_mode`` (``"rgb_array"`` or None), ``character``
    (NetHack role-race-gender-alignment; default the task's).
    Character: chaotic human Rogue, as in MiniHack: the key is the Rogue's artifact, which
    blasts and evades a hero of another role/alignment. Its starting kit (incl. a lock pick
    and a sack) is never selected: APPLY only uses the key.
    """

    ACTIONS = ("N", "E", "S", "W", "PICKUP", "APPLY")
    CHARACTER = "rog-hum-cha-mal"
    MAX_EPISODE_STEPS = 200
    ORIGIN_FROM_BBOX = False

    @classmethod
    def _build_minihack(cls, **overrides):
        minihack = _import_minihack()
        from minihack.level_generator import PATH_DAT_DIR

        return minihack.MiniHackSkill(
            des_file=os.path.join(PATH_DAT_DIR, "key_and_door.des"), **cls._minihack_kwargs(**overrides)
        )


class RiverEnv(MiniHackTaskEnv):
    """MiniHack's River (``minihack.envs.river.MiniHackRiver``, Fig. 9d).

    ## Description
    The exit lies beyond a 3-wide river; at least two of the five randomly placed
    boulders must be pushed into the water to build a bridge.

    ## Action Space
    ``Discrete(4)`` = [N, E, S, W].

    ## Observation Space
    ``Box(0, 255, (S, S, 3), uint8)`` (5x5 ``pixel_crop`` resized).

    ## Rewards
    +1 on reaching the staircase down; -0.01 for a step that does not advance the game
    clock; 0 on death (e.g. drowning).

    ## Starting State
    MiniHack's River layout: the agent west of the river, five boulders at random, the exit
    beyond it.

    ## Episode End
    Terminated: exit reached or agent dead. Truncated: TimeLimit at 400 steps (MiniHack's
    own River limit is 350; ours never cuts first).
    Info: ``success``, ``death``, ``item_picked_up``, ``noop`` (the step drew the penalty). ``is_success`` mirrors ``success``.

    ## Arguments
    ``image_size`` (S, default 64), ``render_mode`` (``"rgb_array"`` or None), ``character``
    (NetHack role-race-gender-alignment; default the task's).
    Character: chaotic human Rogue, MiniHack's navigation default.
    """

    ACTIONS = ("N", "E", "S", "W")
    CHARACTER = "rog-hum-cha-mal"
    MAX_EPISODE_STEPS = 400
    ORIGIN_FROM_BBOX = False

    @classmethod
    def _build_minihack(cls, **overrides):
        _import_minihack()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            from minihack.envs.river import MiniHackRiver

        return MiniHackRiver(**cls._minihack_kwargs(**overrides))
