"""thick/WaterCrossing-Ring-v0 (paper Suppl. E.1, Fig. 9a)."""
from __future__ import annotations

from ..minihack.base import MiniHackTaskEnv


class WaterCrossingRingEnv(MiniHackTaskEnv):
    """WaterCrossing-Ring (level ``levels/water_crossing_ring.des``).

    ## Description
    An 11x5 room: left bank x 1-5, a two-cell-wide river of water at x 6-7, right bank
    x 8-11 (y 1-5). The agent and a blessed ring of levitation start at random cells of
    the left bank, the staircase down is at a random cell of the right bank (random per
    episode through NetHack's RNG, reproducible with ``reset(seed=...)``). The ring is
    worn as soon as it is picked up, so the agent floats over the river.

    ## Action Space
    ``Discrete(5)`` = [N, E, S, W, PICKUP].
    * Walking into the water without the ring: NetHack's rule (the agent falls in and crawls
      back out onto the bank; items get wet) — no early termination.

    ## Observation Space
    ``Box(0, 255, (S, S, 3), uint8)`` (5x5 ``pixel_crop`` resized).

    ## Rewards
    +1 on reaching the staircase down; -0.01 for a step that does not advance the game
    clock; 0 on death.

    ## Starting State
    The agent and the ring at random cells of the left bank, the exit on the right bank.

    ## Episode End
    Terminated: exit reached or agent dead. Truncated: TimeLimit at 200 steps.
    Info: ``success``, ``death``, ``item_picked_up``, ``noop`` (the step drew the penalty). ``is_success`` mirrors ``success``.

    ## Arguments
    ``image_size`` (S, default 64), ``render_mode`` (``"rgb_array"`` or None), ``character``
    (NetHack role-race-gender-alignment; default the task's).
    """

    ACTIONS = ("N", "E", "S", "W", "PICKUP")
    DES_FILE = "water_crossing_ring.des"
    MAX_EPISODE_STEPS = 200
