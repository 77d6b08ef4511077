"""thick/KeyCorridor-L{N}-v0: the release's key corridors of length N (not from the paper).

The level is generated from N by :func:`corridor_des` (one generator for every length; the
layout follows the authors' ``thick/des_envs/keycorridorN.des``, the text is our own).
"""
from __future__ import annotations

from typing import ClassVar

from ..minihack.base import MiniHackTaskEnv, _import_minihack

LENGTHS: tuple[int, ...] = (2, 4, 6, 8, 10, 12)   # the registered ids
MIN_LENGTH, MAX_LENGTH = 2, 12                     # what ``length=`` accepts


def check_length(length) -> int:
    """``length`` as an int in [MIN_LENGTH, MAX_LENGTH], else a ValueError."""
    if isinstance(length, bool) or int(length) != length or not MIN_LENGTH <= int(length) <= MAX_LENGTH:
        raise ValueError(f"length must be an integer from {MIN_LENGTH} to {MAX_LENGTH}, got {length!r}")
    return int(length)


def shortest_solution(length: int) -> int:
    """Steps of the shortest solution: N moves to the key, PICKUP, N moves back (or N - 1 to the
    door's diagonal neighbour and 1 more after the door opened), APPLY, 2 moves north."""
    return 2 * check_length(length) + 4


def corridor_des(length: int) -> str:
    """The des text of the corridor of ``length`` N (x = column, y = row of the MAP), here N = 4::

        |.|            y = 0: the staircase down at (1, 0)
        |+----         y = 1: the locked door at (1, 1)
        |....|         y = 2: the hero starts at (1, 2), below the door
        |....|         y = 3: the key at (N, 3), the far east end of the lower row
        ------

    The corridor is two rows high and N cells long (x = 1 … N); everything is lit and premapped
    (the key is in sight from every cell)."""
    n = check_length(length)
    rows = ["|.|", "|+" + "-" * n, "|" + "." * n + "|", "|" + "." * n + "|", "-" * (n + 2)]
    return "\n".join([
        "MAZE: \"mylevel\", ' '",   # MiniHack loads the level named mylevel
        "FLAGS:premapped,hardfloor",
        "INIT_MAP: solidfill,' '",
        "GEOMETRY:center,center",
        "MAP", *rows, "ENDMAP",
        f"REGION:(0,0,{n + 1},4),lit,\"ordinary\"",
        "BRANCH:(1,2,1,2),(0,0,0,0)",
        "STAIR:(1,0),down",
        "DOOR:locked,(1,1)",
        f"OBJECT:('(',\"skeleton key\"),({n},3),blessed,0,name:\"The Master Key of Thievery\"",
        "",
    ])


class KeyCorridorEnv(MiniHackTaskEnv):
    """KeyCorridor-L{N}: fetch the key at the corridor's far end, unlock the door, take the staircase down.

    ## Description
    A lit corridor two rows high and ``length`` (N) cells long (:func:`corridor_des`); a locked
    door above its west end with the staircase down behind it; the hero starts below the door,
    the key ("The Master Key of Thievery", as in KeyRoom) lies at the east end of the lower row,
    (N, 3). The shortest solution takes :func:`shortest_solution` = 2N + 4 steps: N moves to the
    key, PICKUP, N moves back, APPLY, 2 moves north. Nothing is random: every seed gives the
    same level.

    ## Action Space
    ``Discrete(6)`` = [N, E, S, W, PICKUP, APPLY], as KeyRoom's; autopickup off. APPLY with the
    key from any cell adjacent to the door, diagonals included, unlocks and opens it in one agent
    step; otherwise no effect.

    ## Observation Space
    ``Box(0, 255, (S, S, 3), uint8)`` (5x5 ``pixel_crop`` resized), as KeyRoom's.

    ## Rewards
    +1 on reaching the staircase down; -0.01 for a step that does not advance the game clock
    (a failed PICKUP or APPLY, a move into a wall); 0 on death.

    ## Starting State
    The hero at (1, 2) below the locked door, the key at (N, 3), the staircase at (1, 0): the same
    on every seed (NetHack's RNG only decides the chance-based door opening inside one APPLY).

    ## Episode End
    Terminated: exit reached or agent dead. Truncated: TimeLimit at 200 steps (the release's).
    Info: ``success``, ``death``, ``item_picked_up``, ``noop``; ``is_success`` mirrors ``success``.

    ## Arguments
    ``length`` (N, 2–12; the registered ids fix 2, 4, …, 12), ``image_size`` (S, default 64),
    ``render_mode`` (``"rgb_array"`` or None), ``character`` (default KeyRoom's chaotic human
    Rogue, whose artifact the key is).
    """

    ACTIONS = ("N", "E", "S", "W", "PICKUP", "APPLY")
    CHARACTER = "rog-hum-cha-mal"
    MAX_EPISODE_STEPS = 200
    ORIGIN_FROM_BBOX = True
    START: ClassVar[tuple[int, int]] = (1, 2)
    DOOR: ClassVar[tuple[int, int]] = (1, 1)
    STAIRS: ClassVar[tuple[int, int]] = (1, 0)

    def __init__(self, length: int = 4, image_size: int = 64, render_mode: str | None = None,
                 character: str | None = None):
        self.length = check_length(length)
        super().__init__(image_size=image_size, render_mode=render_mode, character=character)

    @property
    def key_cell(self) -> tuple[int, int]:
        return (self.length, 3)

    @property
    def shortest_solution(self) -> int:
        return shortest_solution(self.length)

    @classmethod
    def _build_level(cls, length: int, **overrides):
        minihack = _import_minihack()
        return minihack.MiniHackSkill(des_file=corridor_des(length), **cls._minihack_kwargs(**overrides))

    def _build_minihack(self, **overrides):  # an instance's: the level depends on its length
        return self._build_level(self.length, **overrides)

    @classmethod
    def raw_backend(cls, length: int = 4, **kwargs):
        """The raw MiniHack env of the corridor of ``length`` (see the base class)."""
        kwargs.pop("image_size", None)
        kwargs.pop("render_mode", None)
        return cls._build_level(check_length(length), **kwargs)
