"""thick/EscapeRoom-v0 (paper Suppl. E.1, Fig. 13a)."""
from __future__ import annotations

from ..minihack.base import MiniHackTaskEnv


class EscapeRoomEnv(MiniHackTaskEnv):
    """EscapeRoom: unlock the door and escape (fixed level ``levels/escape_room.des``).

    ## Description
    Map (x = column, y = row from the level's top-left)::

          -------
          |.....|      key at (5,1)
          |`---}|      boulder at (3,2), water at (7,2), (7,3), (3,3)
          |}| |}|
          |.---.|
        --|.....|
        |>+.....|      exit (staircase down) at (1,6), locked door at (2,6)
        --|=...<|      ring of levitation at (3,7), start at (7,7)
          -------

    Intended solution: take the ring (worn at once), float north over the water at
    x = 7, exchange the ring for the key at (5,1), push the boulder at (3,2) south into
    the water (NetHack: a levitating hero has no leverage to push boulders), walk
    down, APPLY the key next to the door (any of the 8 neighbours), walk out.

    Deviation / caveat: NetHack's own rule fills the pool with the boulder with
    probability 0.9; with probability 0.1 the boulder sinks and the episode can no
    longer be solved (it then runs to the time limit). We keep NetHack's rule.

    ## Action Space
    ``Discrete(6)`` = [N, E, S, W, PICKUP, APPLY].
    * PICKUP: takes the task item (ring/key) on the agent's cell; one carried task item is
      given up in the same step (a worn ring is taken off first, which ends levitation); a
      ring is put on (right hand) in the same step. No item here: no effect.
    * APPLY: with the key, next to the closed door (diagonals included): unlocks and opens
      it, repeating NetHack's chance-based unlock/open attempts inside the one agent step
      (NetHack turns pass); afterwards the door is open. Otherwise no effect.

    ## Observation Space
    ``Box(0, 255, (S, S, 3), uint8)``, MiniHack's 5x5 ``pixel_crop`` (80x80 px) around the
    agent resized with INTER_AREA; S = ``image_size``.

    ## Rewards
    +1 on reaching the staircase down; -0.01 for a step that does not advance the game clock
    (MiniHack's default penalty); 0 on death.

    ## Starting State
    Fixed level: the agent at (7,7), the ring at (3,7), the key at (5,1), the door locked.

    ## Episode End
    Terminated: exit reached or agent dead (e.g. drowning without a cell to crawl to).
    Truncated: gym's TimeLimit at 400 steps (registered).
    Info: ``success`` (True only on the step the exit is reached), ``death``,
    ``item_picked_up`` (a task item entered the inventory this step). ``is_success`` mirrors
    ``success``.

    ## Arguments
    ``image_size`` (S, default 64), ``render_mode`` (``"rgb_array"`` or None), ``character``
    (NetHack role-race-gender-alignment; default the task's).
    Character: neutral human Valkyrie (no intrinsic speed, so every move is one game turn;
    starting kit: sword, dagger, shield, food ration — never selected by APPLY/PICKUP, which
    only act on task items).
    """

    ACTIONS = ("N", "E", "S", "W", "PICKUP", "APPLY")
    DES_FILE = "escape_room.des"
    MAX_EPISODE_STEPS = 400
