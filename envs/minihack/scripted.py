"""Scripted (privileged) policies for the ``thick/`` MiniHack tasks.

For benchmarks (a reference success rate), dataset collection (expert / noisy-expert
trajectories) and tests. Each policy reads the ground truth of
``env.unwrapped.privileged_state()`` (never the observation) and re-plans from it at
every step, so it recovers from any deviation, e.g. the random actions injected by
``noise``::

    from ..minihack.scripted import make_scripted_policy

    env = gym.make("thick/EscapeRoom-v0")
    policy = make_scripted_policy("thick/EscapeRoom-v0", noise=0.1, seed=0)
    obs, info = env.reset(seed=0)
    policy.reset()
    while True:
        action = policy(obs, env)          # an int of env.action_space
        obs, r, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break

Supported ids (:data:`SUPPORTED_IDS`): ``thick/KeyRoom-Fixed-S5-v0``,
``thick/WaterCrossing-Ring-v0``, ``thick/WandOfDeath-Advanced-v0``,
``thick/EscapeRoom-v0`` and every ``thick/KeyCorridor-L{N}-v0`` (KeyRoom's script, any
``length=``). (``thick/River-v0`` is not supported.)

API
---
* :func:`make_scripted_policy` ``(env_id, noise=0.0, seed=None, **options)`` ->
  a :class:`ScriptedPolicy`; an unknown id raises ``ValueError`` listing the
  supported ones. ``options`` go to the task's policy (KeyRoom: ``prefer_diagonal``;
  each task's detour flag, see below).
* ``policy(obs, env) -> int``: with probability ``noise`` a uniformly random action of
  ``env.action_space`` (drawn from the policy's own ``numpy`` generator seeded with
  ``seed``), else the scripted one; ``policy.last_random`` tells which it was.
* ``policy.act(ps) -> int``: the scripted action for a privileged state (no noise).
* ``policy.reset()``: call at the start of an episode (clears per-episode state;
  the random generator is not reseeded).
* Detours (off by default; for datasets in which the task item visibly matters): each
  policy has one bool option, named by its class attribute ``DETOUR`` (described by
  ``DETOUR_TEXT``), that makes an episode first try the later use of the item without
  it. It may be set between episodes (``setattr(policy, policy.DETOUR, True)``):

  - KeyRoom ``door_first``: walk next to the closed door (exploring until it is seen)
    and APPLY there twice (no effect without the key), then fetch the key. Its option
    ``pass_key_first`` (a policy's ``DETOURS`` lists the detours it has; ``DetourMix(...,
    detour=...)`` switches another than ``DETOUR``): walk onto the key and off it without
    PICKUP, then the two APPLYs next to the door, then fetch the key.
  - KeyCorridor ``pass_key_first``, KeyRoom's (``door_first`` as an option).
  - EscapeRoom ``door_first``: the same at the locked door, before ring and key.
  - WaterCrossing ``water_first``: walk to the nearest shore cell and step into the river
    twice without the ring (the hero falls in and crawls out: no crossing), then fetch it.
  - WandOfDeath ``zap_first``: ZAP twice (no effect without the wand) from a cell in
    line with the minotaur (the start cell is one), then fetch the wand.

Scripts (each step, from the current privileged state):

* KeyRoom-Fixed-S5: take the key (explore until it is seen), go next to the locked
  door (any of its 8 neighbours; ``prefer_diagonal=True`` only diagonal ones), APPLY,
  go through the door to the staircase (exploring where needed).
* WaterCrossing-Ring: take the ring (it is worn at once), float over the river to the
  staircase. Without the ring and with the ring out of reach (noise can make the
  agent fall into the river and crawl out on the far bank) it walks into the water.
* WandOfDeath-Advanced: take the wand, go to a cell in line with the minotaur at
  least 3 cells away (the corridor row, x <= 7: far enough that the ray does not
  bounce back onto the agent), ZAP and answer the direction prompt towards it, then
  walk to the staircase. A direction prompt opened by a random ZAP is cancelled
  (PICKUP) unless the minotaur is in line; with ``answer_random_zaps`` it is answered
  by a random action instead (with the wand the ray mostly bounces back: death).
* EscapeRoom: with the door closed: with the key, go next to the door and APPLY; if
  the door cannot be reached, push a boulder into the water from a reachable cell
  (levitation off); without the key, take the key if reachable (with the current
  levitation; where it was last seen, or its start cell (5,1) while unseen), else
  take the ring. With the door open: go to the staircase.
  :data:`ESCAPE_ROOM_SOLUTION` is the fixed 28-action solution from ``reset``.

When no plan applies (e.g. an unsolvable state), the policies step through water
(falling in and crawling out somewhere near) or, at last, take a random move.

Helpers used by the scripts and tests: :func:`step_towards` (first move of a shortest
4-connected path on the privileged map), :func:`explore` (towards the nearest cell
next to unseen space) and :func:`push_cells` (the cells from which a push moves a
boulder into water). Moves are ``N, E, S, W = 0, 1, 2, 3`` in every task.
"""
from __future__ import annotations

import inspect
from collections import deque
from collections.abc import Callable, Iterable
from typing import Any

import gymnasium as gym
import numpy as np

N, E, S, W = 0, 1, 2, 3  # the first four actions of every thick/ MiniHack task
MOVES: dict[int, tuple[int, int]] = {N: (0, -1), E: (1, 0), S: (0, 1), W: (-1, 0)}
_NEIGHBOURS8 = [(i, j) for i in (-1, 0, 1) for j in (-1, 0, 1) if (i, j) != (0, 0)]
# Map characters an agent can walk on (floor, stairs, fountain, corridor, the agent
# itself, objects other than boulders). '}' (water) is handled separately.
_FLOOR_CHARS = frozenset(".<>{#@=(/%)[?!*\"$")

# thick/EscapeRoom-v0 action indices: N, E, S, W, PICKUP, APPLY.
ESCAPE_ROOM_SOLUTION: tuple[int, ...] = tuple(
    [W] * 4 + [4]  # ring at (3,7), worn at once
    + [E] * 4 + [N] * 6  # float north over the water at x = 7
    + [W, W, 4]  # (5,1): ring -> key
    + [W, W, S]  # push the boulder (3,2) into the pool (3,3)
    + [S] * 4  # down to (3,6), next to the door (2,6)
    + [5, W, W]  # unlock + open, walk out onto the stairs (1,6)
)
"""Fixed action sequence solving ``thick/EscapeRoom-v0`` from ``reset`` (any seed, as
long as the boulder fills the pool — NetHack's 0.9 chance)."""


# ------------------------------------------------------------------ planning helpers
def walkable(
    ps: dict[str, Any], levitating: bool | None = None, water: bool = False
) -> Callable[[tuple[int, int]], bool]:
    """Predicate ``ok((x, y))``: can the agent step onto that cell of ``ps["map"]``?

    Monsters, boulders, walls, closed doors and unseen cells block; water is allowed
    when ``levitating`` (default: ``ps["levitating"]``) or ``water=True`` (walking in
    means falling in and crawling out onto a random neighbouring cell)."""
    if levitating is None:
        levitating = bool(ps["levitating"])
    grid = ps["map"]
    open_doors = set(ps["open_doors"])
    blocked = {p for _, p in ps["monsters"]} | {p for d, p in ps["items"] if "boulder" in d}
    water_ok = levitating or water

    def ok(p: tuple[int, int]) -> bool:
        x, y = p
        if y < 0 or y >= len(grid) or x < 0 or x >= len(grid[y]) or p in blocked:
            return False
        if p in open_doors:
            return True
        c = grid[y][x]
        if c == "}":
            return water_ok
        return c in _FLOOR_CHARS

    return ok


def _bfs_first_move(ps, targets, ok) -> int | None:
    targets = set(targets)
    start = tuple(ps["agent"])
    if not targets or start in targets:
        return None
    prev: dict[tuple[int, int], tuple[tuple[int, int], int] | None] = {start: None}
    q = deque([start])
    while q:
        p = q.popleft()
        for a, (dx, dy) in MOVES.items():
            n = (p[0] + dx, p[1] + dy)
            if n in prev or not ok(n):
                continue
            prev[n] = (p, a)
            if n in targets:
                while prev[n][0] != start:
                    n = prev[n][0]
                return prev[n][1]
            q.append(n)
    return None


def step_towards(ps: dict[str, Any], targets: Iterable[tuple[int, int]], levitating: bool | None = None,
                 water: bool = False) -> int | None:
    """First move (N/E/S/W index) of a shortest 4-connected path from ``ps["agent"]``
    to any of ``targets`` (walkable cells); None if the agent is on a target or none
    is reachable.
    ``levitating``/``water``: see :func:`walkable`."""
    return _bfs_first_move(ps, targets, walkable(ps, levitating, water))


def explore(ps: dict[str, Any]) -> int | None:
    """First move towards the nearest known walkable cell next to unseen space
    (' ' in the map); None if there is none reachable."""
    ok, grid = walkable(ps), ps["map"]

    def unseen(x, y):
        return 0 <= y < len(grid) and 0 <= x < len(grid[y]) and grid[y][x] == " "

    frontier = [
        (x, y) for y, row in enumerate(grid) for x in range(len(row))
        if ok((x, y)) and (x, y) != tuple(ps["agent"])
        and any(unseen(x + i, y + j) for i, j in _NEIGHBOURS8)
    ]
    return step_towards(ps, frontier) if frontier else None


def _cells_with(ps, word: str) -> list[tuple[int, int]]:
    return [tuple(p) for d, p in ps["items"] if word in d]


def _carries(ps, word: str) -> bool:
    return any(word in s for s in ps["inventory"])


def _go(ps, targets, water_fallback: bool = True) -> int | None:
    """Move towards targets with the current levitation; if unreachable and not
    levitating, through water (fall in, crawl out)."""
    a = step_towards(ps, targets)
    if a is None and water_fallback and not ps["levitating"] and tuple(ps["agent"]) not in set(targets):
        a = step_towards(ps, targets, water=True)
    return a


def push_cells(ps: dict[str, Any]) -> dict[tuple[int, int], int]:
    """Cells "behind" a boulder from which a push moves it into adjacent water:
    ``{cell: move}`` with the move (N/E/S/W) that pushes. Walkability without
    levitation (a levitating hero has no leverage to push boulders)."""
    water = set(map(tuple, ps["water"]))
    ok = walkable(ps, levitating=False)
    behind: dict[tuple[int, int], int] = {}
    for bx, by in _cells_with(ps, "boulder"):
        for a, (dx, dy) in MOVES.items():
            if (bx + dx, by + dy) in water and ok((bx - dx, by - dy)):
                behind[(bx - dx, by - dy)] = a
    return behind


def _door_cells(ps) -> list[tuple[int, int]]:
    """The 8 neighbours of the first closed door."""
    dx, dy = ps["closed_doors"][0]
    return [(dx + i, dy + j) for i, j in _NEIGHBOURS8]


# ------------------------------------------------------------------ policies
class ScriptedPolicy:
    """Base class: ``policy(obs, env)`` with epsilon-random noise around :meth:`act`."""

    ENV_ID: str = ""
    ACTIONS: tuple[str, ...] = ("N", "E", "S", "W")
    DETOUR: str = ""  # name of the bool attribute that switches the task's detour on
    DETOUR_TEXT: str = ""  # what the detour does
    DETOURS: dict[str, str] = {}  # every detour option -> what it does, where a policy has more than DETOUR

    @classmethod
    def detour_texts(cls) -> dict[str, str]:
        """Every detour option of the policy -> what it does (``DETOURS``, else ``DETOUR``'s alone)."""
        return dict(cls.DETOURS) or ({cls.DETOUR: cls.DETOUR_TEXT} if cls.DETOUR else {})

    def __init__(self, noise: float = 0.0, seed: int | None = None):
        noise = float(noise)
        if not 0.0 <= noise <= 1.0:
            raise ValueError(f"noise must be a probability in [0, 1], got {noise}")
        self.noise = noise
        self.rng = np.random.default_rng(seed)
        self.last_random = False
        self.reset()

    def __repr__(self) -> str:
        return f"{type(self).__name__}(env_id={self.ENV_ID!r}, noise={self.noise})"

    def reset(self) -> None:
        """Start of a new episode (the scripts are stateless re-planners; subclasses
        with per-episode state override this)."""
        self.last_random = False
        self._detour_done = 0  # detour actions taken this episode

    def __call__(self, obs: Any, env: Any) -> int:
        u = env.unwrapped
        acts = tuple(getattr(u, "ACTIONS", self.ACTIONS))
        if acts != self.ACTIONS:
            raise ValueError(f"{self!r} expects actions {self.ACTIONS}, env has {acts}")
        if self.noise > 0.0 and self.rng.random() < self.noise:
            self.last_random = True
            return int(self.rng.integers(env.action_space.n))
        self.last_random = False
        return int(self.act(u.privileged_state()))

    def act(self, ps: dict[str, Any]) -> int:
        """The scripted action for privileged state ``ps`` (no noise)."""
        a = self._act(ps)
        if a is None:  # nothing planned applies: a random move
            a = int(self.rng.integers(4))
        return int(a)

    def _act(self, ps: dict[str, Any]) -> int | None:
        raise NotImplementedError

    def _index(self, name: str) -> int:
        return self.ACTIONS.index(name)


class KeyRoomPolicy(ScriptedPolicy):
    """thick/KeyRoom-Fixed-S5-v0: key -> APPLY next to the door -> staircase.
    ``door_first`` (the task's :attr:`DETOUR`): first APPLY twice next to the door without the key.
    ``pass_key_first``: first walk onto the key and off it again without PICKUP, APPLY twice next to
    the door (no effect without the key), then fetch the key. Standing on the key hides it under the
    hero exactly as having taken it does, so only data in which the key is passed over and the door
    stays shut show a world model that the PICKUP, not the visit, opens the door
    (docs/results/zero-shot.md: models trained without it predict the exit's reward for walking onto
    the key and back). A :class:`DetourMix` may switch either (its ``detour``)."""

    ENV_ID = "thick/KeyRoom-Fixed-S5-v0"
    ACTIONS = ("N", "E", "S", "W", "PICKUP", "APPLY")
    DETOUR = "door_first"
    DETOUR_TEXT = "walk next to the closed door and APPLY there twice (no effect without the key), then fetch the key"
    DETOURS = {"door_first": DETOUR_TEXT,
               "pass_key_first": ("walk onto the key and off it without PICKUP, APPLY twice next to the door (no "
                                  "effect without the key), then fetch the key")}
    DOOR_APPLIES = 2

    def __init__(self, noise: float = 0.0, seed: int | None = None, prefer_diagonal: bool = False,
                 door_first: bool = False, pass_key_first: bool = False):
        self.prefer_diagonal, self.door_first = bool(prefer_diagonal), bool(door_first)
        self.pass_key_first = bool(pass_key_first)
        super().__init__(noise, seed)

    def reset(self) -> None:
        super().reset()
        self._key_passed = False           # pass_key_first: the hero has stood on the key this episode

    def _door(self, ps) -> int | None:
        """APPLY next to the closed door (only diagonally with ``prefer_diagonal``, while
        such a neighbour is reachable), else a move towards it; None if no door is known
        or none of its neighbours is reachable."""
        if not ps["closed_doors"]:
            return None
        (ax, ay), (dx, dy) = ps["agent"], ps["closed_doors"][0]
        adjacent = max(abs(ax - dx), abs(ay - dy)) == 1
        diagonal = adjacent and ax != dx and ay != dy
        if adjacent and (diagonal or not self.prefer_diagonal):
            return self._index("APPLY")
        cells = _door_cells(ps)
        if self.prefer_diagonal:
            cells = [c for c in cells if c[0] != dx and c[1] != dy]
        a = step_towards(ps, cells)
        if a is None and adjacent:  # no diagonal neighbour reachable: any neighbour will do
            a = self._index("APPLY")
        return a

    def _detour(self, ps) -> int | None:
        """door_first: explore until the door is seen, then go there and APPLY; pass_key_first:
        the same once the hero has stood on the key (walking there first)."""
        if not (self.door_first or self.pass_key_first) or self._detour_done >= self.DOOR_APPLIES:
            return None
        if self.pass_key_first:
            self._key_passed = self._key_passed or "key" in ps["here"]
            if not self._key_passed:
                keys = _cells_with(ps, "key")
                return step_towards(ps, keys) if keys else explore(ps)
        return self._apply_at_door(ps)

    def _apply_at_door(self, ps) -> int | None:
        """One step of a detour's APPLYs next to the shut door (exploring until it is seen), counted."""
        a = self._door(ps) if ps["closed_doors"] else explore(ps)
        self._detour_done += a == self._index("APPLY")
        return a

    def _act(self, ps):
        if not _carries(ps, "key"):
            a = self._detour(ps)
            if a is not None:
                return a
            if "key" in ps["here"]:
                return self._index("PICKUP")
            keys = _cells_with(ps, "key")
            a = step_towards(ps, keys) if keys else None
            return a if a is not None else explore(ps)
        a = self._door(ps)
        if a is not None:
            return a
        if ps["stairs_down"]:
            a = step_towards(ps, ps["stairs_down"])
            if a is not None:
                return a
        a = explore(ps)
        if a is None and ps["open_doors"]:
            a = step_towards(ps, ps["open_doors"])
        return a


class KeyCorridorPolicy(KeyRoomPolicy):
    """thick/KeyCorridor-L{N}-v0 (every length): KeyRoom's script, which on the corridor walks the
    N moves to the key, takes it, walks N - 1 moves back to the door's diagonal neighbour (2, 2),
    APPLYs there and walks W, N, N onto the staircase: 2N + 4 steps. Its :attr:`DETOUR` is
    KeyRoom's ``pass_key_first`` (onto the key and off it without PICKUP, two APPLYs next to the
    door, then the key); ``door_first`` as KeyRoom's (the door is in sight from the start: two
    APPLYs below it first)."""

    ENV_ID = "thick/KeyCorridor-L{N}-v0"
    ENV_IDS = tuple(f"thick/KeyCorridor-L{n}-v0" for n in (2, 4, 6, 8, 10, 12))
    DETOUR = "pass_key_first"
    DETOUR_TEXT = KeyRoomPolicy.DETOURS["pass_key_first"]


class WaterCrossingPolicy(ScriptedPolicy):
    """thick/WaterCrossing-Ring-v0: ring (worn at once) -> float to the staircase."""

    ENV_ID = "thick/WaterCrossing-Ring-v0"
    ACTIONS = ("N", "E", "S", "W", "PICKUP")
    DETOUR = "water_first"
    DETOUR_TEXT = ("walk to the nearest shore cell and step into the river twice without the ring (the hero "
                   "falls in and crawls out, no crossing), then fetch the ring")
    WATER_STEPS = 2

    def __init__(self, noise: float = 0.0, seed: int | None = None, water_first: bool = False):
        self.water_first = bool(water_first)
        super().__init__(noise, seed)

    def _detour(self, ps) -> int | None:
        """water_first: to the nearest land cell next to water, then a move into the water;
        ``WATER_STEPS`` times."""
        if not self.water_first or self._detour_done >= self.WATER_STEPS:
            return None
        ok, water = walkable(ps, levitating=False), set(map(tuple, ps["water"]))
        ax, ay = ps["agent"]
        into = [a for a, (dx, dy) in MOVES.items() if (ax + dx, ay + dy) in water]
        if into and (ax, ay) not in water:
            self._detour_done += 1
            return into[0]
        shore = {(x + dx, y + dy) for x, y in water for dx, dy in MOVES.values()}
        shore = {c for c in shore - water if ok(c)}
        return step_towards(ps, shore, levitating=False)

    def _act(self, ps):
        if not _carries(ps, "ring"):
            a = self._detour(ps)
            if a is not None:
                return a
            if "ring" in ps["here"]:
                return self._index("PICKUP")
            rings = _cells_with(ps, "ring")
            if rings:
                return _go(ps, rings)
        return _go(ps, ps["stairs_down"])


class WandOfDeathPolicy(ScriptedPolicy):
    """thick/WandOfDeath-Advanced-v0: wand -> zap the minotaur from afar -> staircase."""

    ENV_ID = "thick/WandOfDeath-Advanced-v0"
    ACTIONS = ("N", "E", "S", "W", "PICKUP", "ZAP")
    MIN_ZAP_DIST = 3  # from the sleeping minotaur at (10,1): zap from x <= 7
    DETOUR = "zap_first"
    DETOUR_TEXT = ("ZAP twice (no effect without the wand) from a cell in line with the minotaur "
                   "(the start cell is one), then fetch the wand")
    DETOUR_ZAPS = 2

    def __init__(self, noise: float = 0.0, seed: int | None = None, zap_first: bool = False,
                 answer_random_zaps: bool = False):
        """``answer_random_zaps``: a direction prompt opened by a random ZAP is answered by a
        random action, as by the noise that opened it (carrying the wand, the ray then mostly
        bounces back and kills the hero: what an exploring agent's data show of the wand),
        instead of being cancelled with PICKUP."""
        self.zap_first = bool(zap_first)
        self.answer_random_zaps = bool(answer_random_zaps)
        super().__init__(noise, seed)

    def _in_line(self, ps, target) -> int | None:
        """Move index d such that ``target`` lies MIN_ZAP_DIST+ cells from the agent in
        direction d with only walkable cells in between; else None."""
        ok = walkable(ps, levitating=True)
        ax, ay = ps["agent"]
        for a, (dx, dy) in MOVES.items():
            x, y, k = ax + dx, ay + dy, 1
            while (x, y) != tuple(target) and ok((x, y)):
                x, y, k = x + dx, y + dy, k + 1
            if (x, y) == tuple(target) and k >= self.MIN_ZAP_DIST:
                return a
        return None

    def _act(self, ps):
        minotaurs = [tuple(p) for m, p in ps["monsters"] if "minotaur" in m]
        if ps["zap_pending"]:
            for m in minotaurs:
                d = self._in_line(ps, m)
                if d is not None:
                    return d
            if self.answer_random_zaps:
                return int(self.rng.integers(len(self.ACTIONS)))
            return self._index("PICKUP")  # cancels the zap (costs a charge, no harm)
        if not _carries(ps, "wand"):
            a = self._detour(ps, minotaurs)
            if a is not None:
                return a
            if "wand" in ps["here"]:
                return self._index("PICKUP")
            return step_towards(ps, _cells_with(ps, "wand"))
        if minotaurs:
            return self._zap(ps, minotaurs)
        return step_towards(ps, ps["stairs_down"])

    def _zap(self, ps, minotaurs) -> int | None:
        """ZAP when in line with a minotaur, else a move towards the nearest such cell."""
        if any(self._in_line(ps, m) is not None for m in minotaurs):
            return self._index("ZAP")
        ok = walkable(ps)
        grid = ps["map"]
        cells = [(x, y) for y in range(len(grid)) for x in range(len(grid[y])) if ok((x, y))]
        spots = [c for c in cells if any(self._in_line(dict(ps, agent=c), m) is not None for m in minotaurs)]
        return step_towards(ps, spots)

    def _detour(self, ps, minotaurs) -> int | None:
        """zap_first: ZAP (without the wand) from a cell in line with the minotaur."""
        if not self.zap_first or self._detour_done >= self.DETOUR_ZAPS or not minotaurs:
            return None
        a = self._zap(ps, minotaurs)
        self._detour_done += a == self._index("ZAP")
        return a


class EscapeRoomPolicy(ScriptedPolicy):
    """thick/EscapeRoom-v0: ring -> float to the key (exchange) -> push the boulder
    into the pool -> APPLY the key at the door -> staircase; re-planned every step."""

    ENV_ID = "thick/EscapeRoom-v0"
    ACTIONS = ("N", "E", "S", "W", "PICKUP", "APPLY")
    DETOUR = "door_first"
    DETOUR_TEXT = ("walk next to the locked door and APPLY there twice (no effect without the key), "
                   "then fetch ring and key")
    DOOR_APPLIES = 2
    # The key's cell in levels/escape_room.des. Premapping shows terrain and boulders
    # but no objects: the key is unseen until the agent is in the top corridor. Once
    # seen, NetHack's map memory (hence ``ps["items"]``) tracks it.
    KEY_START = (5, 1)

    def __init__(self, noise: float = 0.0, seed: int | None = None, door_first: bool = False):
        self.door_first = bool(door_first)
        super().__init__(noise, seed)

    def _detour(self, ps) -> int | None:
        """door_first: go next to the door and APPLY (without the key)."""
        if not self.door_first or self._detour_done >= self.DOOR_APPLIES:
            return None
        if tuple(ps["agent"]) in _door_cells(ps):
            self._detour_done += 1
            return self._index("APPLY")
        return step_towards(ps, _door_cells(ps))

    def _push_plan(self, ps) -> int | None:
        """Push a boulder into adjacent water: go to the cell behind it, then move."""
        agent = tuple(ps["agent"])
        behind = push_cells(ps)
        if agent in behind:
            return behind[agent]
        return step_towards(ps, behind, levitating=False) if behind else None

    def _act(self, ps):
        agent = tuple(ps["agent"])
        if not ps["closed_doors"]:
            return _go(ps, ps["stairs_down"])
        if _carries(ps, "key"):
            cells = _door_cells(ps)
            if agent in cells:
                return self._index("APPLY")
            a = step_towards(ps, cells)
            if a is None and not ps["levitating"]:
                a = self._push_plan(ps)
            return a if a is not None else _go(ps, cells)
        a = self._detour(ps)
        if a is not None:
            return a
        if "key" in ps["here"]:
            return self._index("PICKUP")
        keys = _cells_with(ps, "key")
        if not keys and agent != self.KEY_START:
            keys = [self.KEY_START]
        a = step_towards(ps, keys) if keys else None
        if a is not None:
            return a
        if not _carries(ps, "ring"):
            if "ring" in ps["here"]:
                return self._index("PICKUP")
            a = _go(ps, _cells_with(ps, "ring"))
        return a if a is not None else _go(ps, keys)


_POLICIES: dict[str, type[ScriptedPolicy]] = {
    **{cls.ENV_ID: cls for cls in (KeyRoomPolicy, WaterCrossingPolicy, WandOfDeathPolicy, EscapeRoomPolicy)},
    **{env_id: KeyCorridorPolicy for env_id in KeyCorridorPolicy.ENV_IDS},
}
SUPPORTED_IDS: tuple[str, ...] = tuple(_POLICIES)


def make_scripted_policy(env_id: str, noise: float = 0.0, seed: int | None = None, **options) -> ScriptedPolicy:
    """The scripted policy of ``env_id`` (see the module docstring).

    ``noise``: probability of a uniformly random action instead of the scripted one at
    each call; ``seed``: seed of the policy's random generator (noise and tie-breaking
    fallbacks); ``options``: task-specific (KeyRoom: ``prefer_diagonal``; the detour
    flag named by the class's ``DETOUR``: ``door_first``, ``water_first``, ``zap_first``).
    Raises ValueError for an id without a scripted policy."""
    cls = _POLICIES.get(env_id)
    if cls is None:
        raise ValueError(f"no scripted policy for {env_id!r}; supported: {', '.join(SUPPORTED_IDS)}")
    known = [p for p in inspect.signature(cls.__init__).parameters if p not in ("self", "noise", "seed")]
    unknown = sorted(set(options) - set(known))
    if unknown:
        raise ValueError(f"the scripted policy of {env_id} has no option {', '.join(map(repr, unknown))}; "
                         f"its options: {', '.join(known) or 'none'}")
    return cls(noise=noise, seed=seed, **options)


class DetourMix(gym.Wrapper):
    """Resets a scripted ``policy`` at every env reset and switches its detour (the bool
    option named ``detour``, default the policy's ``DETOUR``) on with probability
    ``detour_fraction``, drawn from a generator of its own seeded with ``seed`` (``detours``: one
    draw per episode, False for a task without a detour). Data that try the item's use without
    the item show that the pickup matters (the contexts benchmark's and the scripted datasets'
    mix). ``detour_name``: the option switched (None without one)."""

    def __init__(self, env: gym.Env, policy: ScriptedPolicy, detour_fraction: float = 0.0, seed: int = 0,
                 detour: str | None = None):
        super().__init__(env)
        if not 0.0 <= detour_fraction <= 1.0:
            raise ValueError(f"detour_fraction must be in [0, 1], got {detour_fraction}")
        if detour is not None and detour not in policy.detour_texts():
            raise ValueError(f"the scripted policy of {policy.ENV_ID} has no detour {detour!r}; its detours: "
                             f"{', '.join(policy.detour_texts()) or 'none'}")
        self.policy, self.detour_fraction = policy, float(detour_fraction)
        self.detour_name = detour or policy.DETOUR or None
        self.rng = np.random.default_rng([seed, 1])
        self.detours: list[bool] = []

    @property
    def detour_text(self) -> str | None:
        """``"<option>: what it does"`` of the detour switched, None without one."""
        if not self.detour_name:
            return None
        return f"{self.detour_name}: {self.policy.detour_texts()[self.detour_name]}"

    def reset(self, **kwargs):
        detour = bool(self.rng.random() < self.detour_fraction)
        if self.detour_name:
            setattr(self.policy, self.detour_name, detour)
        self.policy.reset()
        self.detours.append(detour and bool(self.detour_name))
        return self.env.reset(**kwargs)


__all__ = [
    "DetourMix", "ESCAPE_ROOM_SOLUTION", "MOVES", "N", "E", "S", "W", "SUPPORTED_IDS", "EscapeRoomPolicy", "KeyCorridorPolicy",
    "KeyRoomPolicy",
    "ScriptedPolicy", "WandOfDeathPolicy", "WaterCrossingPolicy", "explore", "make_scripted_policy",
    "push_cells", "step_towards", "walkable",
]
