"""Shared base of the ``thick/`` MiniHack tasks (paper Suppl. E.1).

One class, :class:`MiniHackTaskEnv`, does everything the five tasks have in common:

* builds the MiniHack env of a task (``_build_minihack``; the same object is what
  :meth:`MiniHackTaskEnv.raw_backend` returns for speed comparisons),
* maps the agent's small Discrete action set to NetHack keys and answers every
  multi-key prompt internally, so one agent action is one env step
  (PICKUP = exchange + auto-wear, APPLY = unlock + open, ZAP = select the wand),
* the observation: MiniHack's 5x5 egocentric ``pixel_crop`` (80x80 px, computed from
  the glyphs exactly as MiniHack does, but with one vectorised tile lookup) resized
  to ``image_size`` with OpenCV INTER_AREA,
* MiniHack's default staircase reward (+1 on the staircase down, -0.01 when the
  step did not advance the game clock), termination and ``info["success"]``,
* ``info["item_picked_up"]``: whether the step took a task item into the inventory,
* seeding through NLE's ``seed(core, disp, reseed=False)`` drawn from gymnasium's
  ``np_random``.

The agent's own step loop drives ``minihack_env.nethack`` directly (MiniHack's
``step`` would compute all its observation keys for every NetHack key press); the
reward rule is the one of ``nle.env.tasks.NetHackStaircase`` with MiniHack's
defaults (``penalty_mode="constant"``, ``penalty_step=-0.01``), applied to the whole
agent step.
"""
from __future__ import annotations

import os
import re
import warnings
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ..common import image_space, require, resize_frame, validate_action

LEVEL_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)), "levels")

CROP = 5  # 5x5 egocentric crop
TILE = 16  # MiniHack tiles are 16x16 px

# Agent action name -> NetHack key.
ACTION_KEYS: dict[str, int] = {
    "N": ord("k"),
    "E": ord("l"),
    "S": ord("j"),
    "W": ord("h"),
    "PICKUP": ord(","),
    "APPLY": ord("a"),
    "ZAP": ord("z"),
}
MOVES = {"N": (0, -1), "E": (1, 0), "S": (0, 1), "W": (-1, 0)}
# (dx, dy) -> NetHack direction key (diagonals included).
DIR_KEYS: dict[tuple[int, int], int] = {
    (0, -1): ord("k"), (1, 0): ord("l"), (0, 1): ord("j"), (-1, 0): ord("h"),
    (-1, -1): ord("y"), (1, -1): ord("u"), (-1, 1): ord("b"), (1, 1): ord("n"),
}
ESC = 27
# NetHack 3.6 cmap indices (glyph - GLYPH_CMAP_OFF).
S_VODOOR, S_HODOOR, S_VCDOOR, S_HCDOOR = 13, 14, 15, 16
S_DNSTAIR = 24
S_POOL, S_WATER = 32, 41
_TASK_ITEM_RE = re.compile(r"\b(ring|wand|key)\b")
_HERE_RE = re.compile(r"You see here (.*?)\.(?:\s|$)")

_TILE_TABLE: np.ndarray | None = None


def _tile_table() -> np.ndarray:
    """(MAX_GLYPH, 16, 16, 3) uint8: the tile MiniHack's GlyphMapper draws per glyph."""
    global _TILE_TABLE
    if _TILE_TABLE is None:
        from minihack.tiles import glyph2tile
        from minihack.tiles.glyph_mapper import GlyphMapper
        from nle.nethack import MAX_GLYPH

        tiles = GlyphMapper().tiles
        _TILE_TABLE = np.ascontiguousarray(
            np.stack([np.asarray(tiles[glyph2tile[g]], dtype=np.uint8) for g in range(MAX_GLYPH)])
        )
    return _TILE_TABLE


def _import_minihack():
    with warnings.catch_warnings():  # minihack 1.0.2 imports the deprecated pkg_resources
        warnings.simplefilter("ignore")
        return require("minihack", "minihack")


class MiniHackTaskEnv(gym.Env):
    """Base class; subclasses set the class attributes below and, for a level that is
    not one of our des files, override :meth:`_build_minihack`.

    Actions: ``Discrete(len(ACTIONS))`` over the names in ``ACTIONS``
    (``N, E, S, W, PICKUP, APPLY, ZAP``).
    Observation: ``Box(0, 255, (S, S, 3), uint8)``, the 5x5 pixel crop around the agent.
    Reward: +1 on the step the agent reaches the staircase down; -0.01 added when the
    step did not advance NetHack's clock (MiniHack's default "no effect" penalty, e.g.
    walking into a wall, PICKUP with nothing to pick up, APPLY without key/door, or
    the ZAP key press that only opens the direction prompt); 0 on death.
    Terminated: staircase reached or agent dead. Truncated: only gym's TimeLimit (the
    registered ``max_episode_steps``); NLE's own step limit is never consulted.
    Info: ``success`` (bool, True only on the step the exit is reached),
    ``death`` (bool) and ``item_picked_up`` (bool, True exactly on the steps where a
    task item — ring, wand, key; not the starting kit — entered the inventory, derived
    from the inventory before/after the step; an exchange step counts as a pickup) and
    ``noop`` (bool, the step did not advance the game clock: the one that drew the penalty).
    ``reset()`` returns the same keys, all False.
    After termination by death the NetHack game is over: call ``reset()`` (``step``
    raises RuntimeError); the last frame before death is returned as observation.
    ``privileged_state()`` exposes ground truth for scripted policies and tests.
    """

    metadata: ClassVar[dict] = {"render_modes": ["rgb_array"], "render_fps": 8}

    ACTIONS: ClassVar[tuple[str, ...]] = ("N", "E", "S", "W")
    DES_FILE: ClassVar[str | None] = None  # file name in levels/
    CHARACTER: ClassVar[str] = "val-hum-neu-fem"  # no intrinsic speed, harmless kit
    MAX_EPISODE_STEPS: ClassVar[int] = 400  # the registered limit; raw backend uses it
    # privileged_state() coordinates: relative to the bounding box of what is shown at
    # reset (= the des MAP origin of our premapped levels), else absolute NetHack ones.
    ORIGIN_FROM_BBOX: ClassVar[bool] = True
    _MAX_MACRO_KEYS = 200  # safety bound on NetHack keys sent for one agent action

    def __init__(self, image_size: int = 64, render_mode: str | None = None, character: str | None = None):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        _import_minihack()
        self.image_size = int(image_size)
        self.observation_space = image_space(image_size)
        self.action_space = spaces.Discrete(len(self.ACTIONS))
        self.render_mode = render_mode
        self.character = character or self.CHARACTER
        # The internal MiniHack env: its NetHack instance is what we drive.
        self._mh = self._build_minihack(
            character=self.character,
            max_episode_steps=10**9,  # never cuts first: gym's TimeLimit truncates
            observation_keys=("blstats",),  # keeps MiniHack's reset() cheap
        )
        self._nh = self._mh.nethack
        keys = self._mh._observation_keys
        self._i_glyphs = keys.index("glyphs")
        self._i_chars = keys.index("chars")
        self._i_blstats = keys.index("blstats")
        self._i_message = keys.index("message")
        self._i_internal = keys.index("internal")
        self._i_program_state = keys.index("program_state")
        self._i_inv_letters = keys.index("inv_letters")
        self._i_inv_strs = keys.index("inv_strs")
        self._i_screen_descr = keys.index("screen_descriptions")
        from nle.nethack import DUNGEON_SHAPE, NLE_BL_TIME, OBSERVATION_DESC

        self._bl_time = NLE_BL_TIME
        self._tiles = _tile_table()
        # Zero-padded copy of the glyph map for the crop (MiniHack pads with
        # obs_crop_pad = 0 too; see MiniHack._crop_observation).
        h, w = DUNGEON_SHAPE
        half = self._half = CROP // 2
        gdtype = OBSERVATION_DESC["glyphs"]["dtype"]
        self._pad = np.full((h + 2 * half, w + 2 * half), self._mh.obs_crop_pad, dtype=gdtype)
        self._done = True
        self._zap_pending = False
        self._start_letters: frozenset[int] = frozenset()
        self._frame80 = np.zeros((CROP * TILE, CROP * TILE, 3), np.uint8)
        self._origin = (0, 0)
        self._messages: list[str] = []

    # ------------------------------------------------------------------ building
    @classmethod
    def _minihack_kwargs(cls, **overrides) -> dict:
        kw = dict(
            actions=tuple(ACTION_KEYS[a] for a in cls.ACTIONS),
            character=cls.CHARACTER,
            obs_crop_h=CROP,
            obs_crop_w=CROP,
            autopickup=False,
            pet=False,
            fix_moon_phase=True,  # moon phase / night from the seed, not the clock
            max_episode_steps=cls.MAX_EPISODE_STEPS,
            observation_keys=("pixel_crop",),
        )
        kw.update({k: v for k, v in overrides.items() if v is not None})
        return kw

    @classmethod
    def _build_minihack(cls, **overrides):
        """The MiniHack gym env of this task (our des file, MiniHackSkill defaults)."""
        minihack = _import_minihack()
        if cls.DES_FILE is None:
            raise NotImplementedError(f"{cls.__name__} sets neither DES_FILE nor _build_minihack")
        return minihack.MiniHackSkill(des_file=os.path.join(LEVEL_DIR, cls.DES_FILE), **cls._minihack_kwargs(**overrides))

    @classmethod
    def raw_backend(cls, **kwargs):
        """The raw MiniHack gym env of this task: same level, same NetHack key set
        (``Discrete`` over our actions, no prompt answering, no item logic, no
        resizing), ``pixel_crop`` (5x5, 80x80 px) observations, MiniHack's own reward
        and its step limit at the registered episode length.
        ``image_size``/``render_mode`` are accepted and ignored."""
        kwargs.pop("image_size", None)
        kwargs.pop("render_mode", None)
        return cls._build_minihack(**kwargs)

    # ------------------------------------------------------------------ NetHack I/O
    def _o(self, i: int) -> np.ndarray:
        return self._mh.last_observation[i]

    def _message(self) -> str:
        return bytes(self._o(self._i_message)).split(b"\0", 1)[0].decode("latin-1")

    def _key(self, key: int) -> str:
        """Send one key, click through --More-- / text input / the end of the game.
        Returns the messages shown on the way (joined)."""
        if self._done:
            return ""
        obs, done = self._nh.step(key)
        msgs = [self._message()]
        for _ in range(self._MAX_MACRO_KEYS):
            if done:
                break
            internal = obs[self._i_internal]
            game_over = obs[self._i_program_state][0] == 1
            if internal[3]:  # xwaitforspace (--More--)
                obs, done = self._nh.step(ord(" "))
                msgs.append(self._message())
            elif internal[2]:  # getlin: we never type text
                obs, done = self._nh.step(ESC)
            elif game_over:
                obs, done = self._nh.step(ESC if internal[1] else ord(" "))
            else:
                break
        self._done = bool(done)
        text = " ".join(m for m in msgs if m)
        self._messages.append(text)
        return text

    def _in_prompt(self) -> bool:
        return (not self._done) and bool(self._o(self._i_internal)[1])

    def _settle(self) -> None:
        """Decline any prompt still open (the only one left open on purpose is ZAP's
        direction prompt, handled by the caller)."""
        for _ in range(10):
            if not self._in_prompt():
                return
            self._key(ESC)

    def _pos(self) -> tuple[int, int]:
        b = self._o(self._i_blstats)
        return int(b[0]), int(b[1])

    def _time(self) -> int:
        return int(self._o(self._i_blstats)[self._bl_time])

    def _on_stairs(self) -> bool:
        return bool(self._o(self._i_internal)[4])

    def _levitating(self) -> bool:
        from nle.nethack import BL_MASK_LEV, NLE_BL_CONDITION

        return bool(int(self._o(self._i_blstats)[NLE_BL_CONDITION]) & BL_MASK_LEV)

    def _inventory(self) -> list[tuple[int, str]]:
        letters = self._o(self._i_inv_letters)
        strs = self._o(self._i_inv_strs)
        out = []
        for letter, line in zip(letters, strs):
            if letter == 0:
                break
            out.append((int(letter), bytes(line).split(b"\0", 1)[0].decode("latin-1")))
        return out

    def _task_letters(self) -> frozenset[int]:
        """Inventory letters of the carried task items (cheap: no string decoding)."""
        letters = self._o(self._i_inv_letters).tobytes().split(b"\0", 1)[0]  # as _inventory
        return frozenset(letters) - self._start_letters

    def _task_items(self) -> list[tuple[int, str]]:
        """Inventory entries that are task items (anything not in the starting kit)."""
        return [(l, s) for l, s in self._inventory() if l not in self._start_letters]

    def _glyph(self, x: int, y: int) -> int:
        g = self._o(self._i_glyphs)
        if 0 <= y < g.shape[0] and 0 <= x < g.shape[1]:
            return int(g[y, x])
        return 0

    def _cmap_at(self, x: int, y: int) -> int:
        from nle.nethack import GLYPH_CMAP_OFF, glyph_is_cmap

        g = self._glyph(x, y)
        return g - GLYPH_CMAP_OFF if glyph_is_cmap(g) else -1

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        core, disp = (int(v) for v in self.np_random.integers(1, 2**62, size=2))
        self._mh.seed(core, disp, reseed=False)
        self._mh.reset()
        self._done = False
        self._zap_pending = False
        self._messages = []
        self._start_letters = frozenset(l for l, _ in self._inventory())
        chars = self._o(self._i_chars)
        ys, xs = np.nonzero(chars != ord(" "))
        self._origin = (int(xs.min()), int(ys.min())) if (len(xs) and self.ORIGIN_FROM_BBOX) else (0, 0)
        self._on_reset()
        return self._observe(), {"success": False, "is_success": False, "death": False, "item_picked_up": False,
                                 "noop": False}

    def _on_reset(self) -> None:
        """Hook for subclasses (per-episode state)."""

    def step(self, action):
        a = validate_action(self.action_space, action)
        if self._done:
            raise RuntimeError("step() called on a finished game; call reset() first")
        name = self.ACTIONS[a]
        t0 = self._time()
        items0 = self._task_letters()
        self._messages = []
        if self._zap_pending:
            self._zap_pending = False
            if name in MOVES:
                self._key(DIR_KEYS[MOVES[name]])  # answers "In what direction?"
            else:
                self._key(ESC)  # NetHack cancels the zap ("The wand glows and fades")
        elif name in MOVES:
            self._key(ACTION_KEYS[name])
        elif name == "PICKUP":
            self._do_pickup()
        elif name == "APPLY":
            self._do_apply()
        elif name == "ZAP":
            self._do_zap()
        if not self._zap_pending:
            self._settle()
        dead = self._done
        # A new task-item letter = an item taken (an exchange takes the new item before
        # dropping the old one, so its letter is always new). After death NetHack's
        # buffers are cleared: no pickup then.
        picked = (not dead) and bool(self._task_letters() - items0)
        success = (not dead) and self._on_stairs()
        reward = 1.0 if success else 0.0
        noop = not dead and self._time() == t0
        if noop:
            reward += -0.01  # NetHackStaircase/MiniHack default constant penalty
        obs = self._observe()
        info = {"success": bool(success), "is_success": bool(success), "death": bool(dead), "item_picked_up": picked,
                "noop": bool(noop)}
        return obs, reward, bool(dead or success), False, info

    def render(self):
        if self.render_mode == "rgb_array":
            return self._frame80.copy()
        return None

    def close(self):
        mh = getattr(self, "_mh", None)
        if mh is not None:
            mh.close()
            self._mh = None
        super().close()

    # ------------------------------------------------------------------ observation
    def _observe(self) -> np.ndarray:
        if not self._done:  # after death NetHack's buffers are cleared: keep the last frame
            x, y = self._pos()
            hf = self._half
            self._pad[hf:-hf, hf:-hf] = self._o(self._i_glyphs)
            crop = self._pad[y : y + CROP, x : x + CROP]  # == MiniHack._crop_observation
            t = self._tiles[crop]  # (5, 5, 16, 16, 3)
            self._frame80 = t.transpose(0, 2, 1, 3, 4).reshape(CROP * TILE, CROP * TILE, 3)
        return resize_frame(self._frame80, self.image_size)

    # ------------------------------------------------------------------ item logic
    def _answer_item_prompt(self, letter: int) -> None:
        """If NetHack asks "What do you want to ...? [..]", answer with ``letter``."""
        if self._in_prompt() and "What do you want to" in self._message():
            self._key(letter)

    def _look_here(self) -> str:
        """The objects on the agent's cell, from NetHack's zero-time ``:`` look."""
        text = self._key(ord(":"))
        self._settle()
        m = _HERE_RE.search(text)
        if m:
            return m.group(1)
        if "Things that are here" in text or "There are several objects here" in text:
            return text
        return ""

    def _do_pickup(self) -> None:
        """Take the task item here; drop (taking off first, if it is a worn ring) the
        one carried; wear a ring right away. All in one agent step."""
        here = self._look_here()
        if not _TASK_ITEM_RE.search(here):
            return  # nothing we can take: no effect
        old = self._task_items()
        for letter, desc in old:  # a worn ring must come off first (also ends levitation)
            if "hand)" in desc:
                self._key(ord("R"))
                self._answer_item_prompt(letter)
                self._settle()
        before = {l for l, _ in self._inventory()}
        self._key(ord(","))
        if self._in_prompt():  # e.g. "Pick up what?" menu or a lifting question
            self._key(ord("y")) if "[yn" in self._message() else self._settle()
        self._settle()
        new = [(l, s) for l, s in self._task_items() if l not in before]
        if not new:
            # Could not take it: put a ring we took off back on (the state before the PICKUP).
            for letter, desc in old:
                if "hand)" in desc:
                    self._put_on(letter)
            return
        for letter, _ in old:
            self._key(ord("d"))
            self._answer_item_prompt(letter)
            self._settle()
        for letter, desc in new:
            if re.search(r"\bring\b", desc):
                self._put_on(letter)

    def _put_on(self, letter: int) -> None:
        self._key(ord("P"))
        self._answer_item_prompt(letter)
        if self._in_prompt() and "ring-finger" in self._message():
            self._key(ord("r"))
        self._settle()

    def _key_letter(self) -> int | None:
        for letter, desc in self._task_items():
            if re.search(r"\bkey\b", desc):
                return letter
        return None

    def _adjacent_door(self) -> tuple[int, int] | None:
        """(dx, dy) of an adjacent closed door (diagonals included), or None."""
        x, y = self._pos()
        for (dx, dy) in DIR_KEYS:
            if self._cmap_at(x + dx, y + dy) in (S_VCDOOR, S_HCDOOR):
                return dx, dy
        return None

    def _do_apply(self) -> None:
        """With the key next to a closed door: unlock it and open it (repeating
        NetHack's chance-based attempts within this one agent step). Otherwise no effect."""
        letter = self._key_letter()
        d = self._adjacent_door()
        if letter is None or d is None:
            return
        x, y = self._pos()
        tx, ty = x + d[0], y + d[1]
        dkey = DIR_KEYS[d]
        for _ in range(30):
            if self._done or self._cmap_at(tx, ty) not in (S_VCDOOR, S_HCDOOR):
                break
            # Open: "The door opens." / "The door is stuck." / "This door is locked."
            text = self._key(ord("o"))
            if self._in_prompt():
                text = self._key(dkey)
            self._settle()
            if "locked" in text:
                self._key(ord("a"))
                self._answer_item_prompt(letter)
                if self._in_prompt() and "direction" in self._message():
                    self._key(dkey)
                if self._in_prompt() and "Unlock it?" in self._message():
                    self._key(ord("y"))
                self._settle()

    def _do_zap(self) -> None:
        """Select the carried wand; NetHack then asks "In what direction?", which the
        next move action answers. Without a wand: no effect."""
        wand = next((l for l, s in self._task_items() if re.search(r"\bwand\b", s)), None)
        if wand is None:
            return
        self._key(ord("z"))
        self._answer_item_prompt(wand)
        if self._in_prompt() and "direction" in self._message():
            self._zap_pending = True
        else:
            self._settle()

    # ------------------------------------------------------------------ privileged state
    def privileged_state(self) -> dict[str, Any]:
        """Ground truth for scripted policies and tests (not part of the observation).

        Coordinates are ``(x, y)`` relative to ``origin``: for our own (premapped) levels
        the level's top-left corner, i.e. the des file's MAP coordinates; for MiniHack's
        KeyRoom and River (not premapped, parts out of sight at reset) absolute NetHack
        map coordinates (``origin == (0, 0)``). Keys:

        * ``agent``: agent position; ``levitating``: bool; ``zap_pending``: bool
        * ``inventory``: descriptions of the carried task items (starting kit excluded)
        * ``here``: description of the object(s) on the agent's cell ("" if none;
          read with NetHack's zero-time ``:`` look, which uses no game randomness)
        * ``items``: ``[(description, (x, y))]`` of visible objects (boulders included)
        * ``monsters``: ``[(name, (x, y))]`` of visible monsters other than the agent
        * ``stairs_down``, ``closed_doors``, ``open_doors``, ``water``: lists of (x, y)
        * ``map``: list of strings, the NetHack map characters (``map[y][x]``; ' ' is
          rock or not yet seen)
        * ``origin``: absolute NetHack coordinates of the level's (0, 0)
        """
        from nle import nethack

        ox, oy = self._origin
        glyphs = self._o(self._i_glyphs)
        descr = self._o(self._i_screen_descr)
        chars = self._o(self._i_chars)
        ax, ay = self._pos()

        def text(y, x):
            return bytes(descr[y, x]).split(b"\0", 1)[0].decode("latin-1")

        items, monsters, stairs, cdoors, odoors, water = [], [], [], [], [], []
        for y, x in zip(*np.nonzero(chars != ord(" "))):
            g = int(glyphs[y, x])
            p = (int(x) - ox, int(y) - oy)
            if nethack.glyph_is_object(g):
                items.append((text(y, x), p))
            elif nethack.glyph_is_monster(g) and (x, y) != (ax, ay):
                monsters.append((text(y, x), p))
            elif nethack.glyph_is_cmap(g):
                c = g - nethack.GLYPH_CMAP_OFF
                if c == S_DNSTAIR:
                    stairs.append(p)
                elif c in (S_VCDOOR, S_HCDOOR):
                    cdoors.append(p)
                elif c in (S_VODOOR, S_HODOOR):
                    odoors.append(p)
                elif c in (S_POOL, S_WATER):
                    water.append(p)
        ys, xs = np.nonzero(chars != ord(" "))
        rows = []
        if len(xs):
            for y in range(oy, int(ys.max()) + 1):
                rows.append(bytes(chars[y, ox : int(xs.max()) + 1]).decode("latin-1"))
        here = "" if (self._done or self._zap_pending) else self._look_here()
        return {
            "agent": (ax - ox, ay - oy),
            "levitating": self._levitating(),
            "zap_pending": self._zap_pending,
            "inventory": [s for _, s in self._task_items()],
            "here": here,
            "items": items,
            "monsters": monsters,
            "stairs_down": stairs,
            "closed_doors": cdoors,
            "open_doors": odoors,
            "water": water,
            "map": rows,
            "origin": (ox, oy),
        }
