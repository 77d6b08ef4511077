"""thick/WandOfDeath-Advanced-v0 (paper Suppl. E.1, Fig. 9c)."""
from __future__ import annotations

from ..minihack.base import MiniHackTaskEnv


class WandOfDeathAdvancedEnv(MiniHackTaskEnv):
    """WandOfDeath-Advanced (level ``levels/wand_of_death_advanced.des``).

    ## Description
    Map: a 5x4 room (x 1-5, y 1-4) whose top row continues east as a corridor to
    x = 13 (28 walkable cells). Start (1,1); staircase down (13,1); a sleeping minotaur
    at (10,1) blocks the corridor; a blessed wand of death lies at a random cell of
    x in [2,4], y in [2,4] (NetHack's level RNG, reproducible with the seed).

    ## Action Space
    ``Discrete(6)`` = [N, E, S, W, PICKUP, ZAP].
    * ZAP with the wand carried: selects the wand and leaves NetHack's own "In what
      direction?" prompt open; the next action answers it: a move action (N/E/S/W) is the
      direction; PICKUP or ZAP instead cancels, which NetHack punishes as usual ("The wand
      glows and fades": a charge and a turn are spent). The ZAP press itself advances no
      game time, so it gets the -0.01 penalty. ZAP without a wand: no effect.
    * The death ray follows NetHack: it kills the minotaur, and a ray that bounces off a
      wall back onto the agent kills the agent (NetHack's to-hit roll against the agent's AC
      applies, so a bounce very rarely "whizzes by").
    * Moving into the minotaur attacks it; it wakes and kills the agent (as in MiniHack's
      WandOfDeath tasks). The agent (a Valkyrie) is stealthy, so the minotaur stays asleep
      while it is not touched.
    * PICKUP: takes the wand (one task item at a time, as in all tasks).

    ## Observation Space
    ``Box(0, 255, (S, S, 3), uint8)`` (5x5 ``pixel_crop`` resized).

    ## Rewards
    +1 on reaching the staircase down; -0.01 for a step that does not advance the game
    clock; 0 on death (no reward for killing the minotaur).

    ## Starting State
    The agent at (1,1), the minotaur asleep at (10,1), the wand at a random cell of the
    room.

    ## Episode End
    Terminated: exit reached or agent dead. Truncated: TimeLimit at 400 steps.
    Info: ``success``, ``death``, ``item_picked_up``, ``noop`` (the step drew the penalty). ``is_success`` mirrors ``success``.

    ## Arguments
    ``image_size`` (S, default 64), ``render_mode`` (``"rgb_array"`` or None), ``character``
    (NetHack role-race-gender-alignment; default the task's).
    """

    ACTIONS = ("N", "E", "S", "W", "PICKUP", "ZAP")
    DES_FILE = "wand_of_death_advanced.des"
    MAX_EPISODE_STEPS = 400
