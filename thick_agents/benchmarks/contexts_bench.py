"""``thick bench contexts``: context quality as in the paper's Table 2 (Suppl. F.1).

1. Collect a dataset with the task's scripted policy plus epsilon-noise
   (``envs/minihack/scripted.py``). In a fraction ``detour_fraction`` of the episodes
   (drawn per episode at reset from a generator seeded with ``seed``) the policy first
   takes its task's detour, trying the later use of the item without it (KeyRoom and
   EscapeRoom: APPLY twice at the door; WandOfDeath: ZAP twice; WaterCrossing: step into
   the river), so that the pickup visibly matters in the data. The wrapper
   :class:`RecordEvents` marks, per episode and step, the events t* of the task
   (:data:`TASK_EVENTS`):

   * ``pickup`` (every task): the step at which a task item entered the inventory
     (``info["item_picked_up"]``: the key, ring or wand; in EscapeRoom ring and key);
   * ``door`` (KeyRoom and every KeyCorridor length, not a Table-2 event; shown for information): the step at which
     the door opened;
   * ``crossing`` (WaterCrossing, not a Table-2 event; shown for information): the first
     step of the episode on the far bank of the river. Out of sight of the river the two
     banks look alike in the 5x5 view, so the coarse pathway, which does not see h, needs
     c to carry which bank the hero is on;
   * ``kill`` (WandOfDeath, not a Table-2 event; shown for information): the step at which
     the minotaur died, the first step of the episode with its corpse in sight (the move
     answering the ZAP with the wand; the ray kills it out of the 5x5 view);
   * ``door`` (EscapeRoom too): the step at which the door opened;
   * ``boulder`` (EscapeRoom): the first step of a stay on a cell from which a push
     moves the boulder into the water (the agent not levitating, see
     ``scripted.push_cells``): "the agent stands in front of a movable boulder blocking
     the path to the exit"; the next step of the scripted solution pushes it.
   * ``bridge`` (EscapeRoom, not a Table-2 event; shown for information): the step the push
     leads to, the first frame of the episode without the boulder (it fills the pool). A
     gate reads z_{t-1} (Eq. 2), so a change that *sees* the filled pool comes one step
     after it, two after ``boulder``: outside Table 2's ±1 window, inside this event's.

2. Train a THICK world model on it for ``updates`` updates (both levels).
3. Filter every episode with the trained C-RSSM (deterministic gates): a context change
   at step t is Λ_t > 0 in any unit; step 0 of an episode (where the context is
   initialised) is not scorable. An event is hit when a change falls within ±1 step.

Result (one JSON object; the old keys first):

* ``env``, ``updates``, ``dataset_steps``, ``episodes``, ``noise``, ``preset``, ``seconds``;
* ``sparsity_scale``: β^sparse after the last update (the adapted one with ``sparsity_scale: auto``);
* ``pickup_change_pct`` / ``pickups``: % of pickups hit / their number;
  ``change_rate``: the fraction of scorable steps with a context change;
* ``pickup_chance_pct``: the hit rate of random changes placed independently at every
  scorable step with probability ``change_rate``: per event 1 - (1 - p)^w with w its
  window's scorable steps (fewer at episode ends), averaged over the events;
* EscapeRoom also ``boulder_change_pct``, ``boulders``, ``boulder_chance_pct``;
* ``table2_event``: the event of the task's Table-2 column (``boulder`` for EscapeRoom,
  ``pickup`` otherwise); ``table2_pct`` / ``chance_pct``: its hit % and chance %;
* ``events``: per kind ``{"what": description of t*, "count", "change_pct", "chance_pct"}``;
* ``dataset``: ``{"explorer": "scripted", "noise", "detour": "<option>: what it does",
  "detour_fraction", "policy_options", "detour_episodes", "episodes", "solved_episodes"}``;
* ``where``: where the changes are (see :func:`where_changes`): by the action before them,
  by steps after the Table-2 event (``steps_after_event``) and after every event kind
  (``steps_after``), and by the agent's cell (``at_cell``);
* with ``values`` (``--values``), ``values``: what each change is worth to the loss and what
  it costs (:func:`change_values.change_values`: ``sparsity_weight``, ``by_event`` with
  ``at_event`` / ``before`` / ``after`` the Table-2 event, ``at_cell``);
* with ``trace_every`` N > 0 (``--trace-every N``), ``trace``: the score every N updates and at
  the end, ``[{"update", "change_rate", "table2_pct", "chance_pct", "sparsity_scale"}]``, to see
  when the contexts form (or collapse) during training.

Percentages are of events (0.0 when there are none). The paper's fully trained models
(on-policy rollouts of trained agents, not scripted data) reach 97.1 % (WaterCrossing),
91.4 % (KeyRoom), 91.4 % (WandOfDeath) and 88.6 % (EscapeRoom).
"""
from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np
import torch

from thick_agents.config import load_preset
from thick_envs.minihack.scripted import DetourMix
from stable_baselines3.common.utils import get_device


# ------------------------------------------------------------------ events
@dataclass(frozen=True)
class EventKind:
    """A kind of t*: ``state(env, info)`` is its per-step condition; with ``onset`` only
    the first step of each run of consecutive True steps is an event, with ``once`` only the
    first True step of an episode."""

    what: str
    state: Callable[[gym.Env, dict], bool]
    onset: bool = False
    once: bool = False


def picked_up(env: gym.Env, info: dict) -> bool:
    return bool(info.get("item_picked_up", False))


def in_front_of_boulder(env: gym.Env, info: dict) -> bool:
    """The agent, not levitating, stands where a push moves a boulder into water."""
    from thick_envs.minihack.scripted import push_cells

    ps = env.unwrapped.privileged_state()
    return not ps["levitating"] and tuple(ps["agent"]) in push_cells(ps)


def boulder_gone(env: gym.Env, info: dict) -> bool:
    """No boulder is left on the (premapped) level: EscapeRoom's boulder has filled the pool."""
    return not any("boulder" in d for d, _ in env.unwrapped.privileged_state()["items"])


def door_opened(env: gym.Env, info: dict) -> bool:
    return bool(env.unwrapped.privileged_state()["open_doors"])


def on_far_bank(env: gym.Env, info: dict) -> bool:
    """The agent stands on land east of every water cell seen so far: WaterCrossing's far bank."""
    ps = env.unwrapped.privileged_state()
    water = {tuple(w) for w in ps["water"] or ()}
    agent = tuple(ps["agent"])
    return bool(water) and agent not in water and agent[0] > max(x for x, _ in water)


def minotaur_killed(env: gym.Env, info: dict) -> bool:
    """A minotaur corpse is in sight (WandOfDeath: the death ray has hit the minotaur)."""
    return any("minotaur corpse" in d for d, _ in env.unwrapped.privileged_state()["items"])


def _pickup(item: str) -> EventKind:
    return EventKind(f"step at which the {item} was picked up", picked_up)


BOULDER = EventKind("first step of a stay in front of the boulder (not levitating, on the cell from which "
                    "a push moves it into the water)", in_front_of_boulder, onset=True)
BRIDGE = EventKind("step at which the boulder filled the pool (the first frame of the episode without it: the "
                   "step the push leads to; it forms the land bridge)", boulder_gone, once=True)
DOOR = EventKind("step at which the door opened (the first step of the episode an open door is seen)",
                 door_opened, once=True)
CROSSING = EventKind("step at which the river was crossed (the first step of the episode on the far bank)",
                     on_far_bank, once=True)
KILL = EventKind("step at which the minotaur died (the first step of the episode with its corpse in sight: "
                 "the move answering the ZAP)", minotaur_killed, once=True)
TASK_EVENTS: dict[str, dict[str, EventKind]] = {
    "thick/KeyRoom-Fixed-S5-v0": {"pickup": _pickup("key"), "door": DOOR},
    "thick/WaterCrossing-Ring-v0": {"pickup": _pickup("ring"), "crossing": CROSSING},
    "thick/WandOfDeath-Advanced-v0": {"pickup": _pickup("wand"), "kill": KILL},
    "thick/EscapeRoom-v0": {"pickup": _pickup("ring or the key"), "boulder": BOULDER, "bridge": BRIDGE,
                            "door": DOOR},
    # every length of the release's key corridor: KeyRoom's two events
    **{f"thick/KeyCorridor-L{n}-v0": {"pickup": _pickup("key"), "door": DOOR} for n in (2, 4, 6, 8, 10, 12)},
}
TABLE2_EVENT: dict[str, str] = {"thick/EscapeRoom-v0": "boulder"}  # "pickup" otherwise
# per-task defaults of the scripted policy's options for the benchmark's data (see
# scripted.make_scripted_policy); ``policy_options`` (``--policy KEY=VALUE``) override them
POLICY_OPTIONS: dict[str, dict] = {}


def task_events(env_id: str) -> dict[str, EventKind]:
    if env_id not in TASK_EVENTS:
        raise ValueError(f"no Table-2 events for {env_id!r}; supported: {', '.join(TASK_EVENTS)}")
    return TASK_EVENTS[env_id]


class RecordEvents(DetourMix):
    """Marks, per episode and step, which of ``kinds`` happened (``events[episode][kind]``:
    a list of bools, step 0 = the reset, always False) and whether the episode was solved
    (``solved``, ``info["success"]``). At reset it resets the policy and switches the
    policy's detour on with probability ``detour_fraction`` (:class:`DetourMix`)."""

    def __init__(self, env: gym.Env, policy, kinds: dict[str, EventKind], detour_fraction: float = 0.0,
                 seed: int = 0):
        super().__init__(env, policy, detour_fraction, seed)
        self.kinds = kinds
        self.events: list[dict[str, list[bool]]] = []
        self.cells: list[list] = []   # per episode and step: the agent's (x, y), None without privileged_state
        self.solved: list[bool] = []
        self._state: dict[str, bool] = {}

    def reset(self, **kwargs):
        self.events.append({k: [False] for k in self.kinds})
        self.solved.append(False)
        self._state = {k: False for k in self.kinds}
        out = super().reset(**kwargs)
        self.cells.append([self._cell()])
        return out

    def _cell(self) -> tuple[int, int] | None:
        """The agent's (x, y) where the task tells it (``privileged_state``), else None."""
        state = getattr(self.env.unwrapped, "privileged_state", None)
        return tuple(int(v) for v in state()["agent"]) if state else None

    def step(self, action):
        out = self.env.step(action)
        for name, kind in self.kinds.items():
            now, before = bool(kind.state(self.env, out[4])), self._state[name]
            self._state[name] = now or (kind.once and before)
            self.events[-1][name].append(now and not ((kind.onset or kind.once) and before))
        self.cells[-1].append(self._cell())
        self.solved[-1] = self.solved[-1] or bool(out[4].get("success", False))
        return out


@dataclass
class ScriptedData:
    """A scripted dataset: ``replay`` and, per finished episode (replay order), its event
    marks (``events[kind][i]``: bool array over the episode's steps), success, detour and the
    agent's cell at every step (``cells[i]``: ``(T, 2)`` ints, x and y); ``policy_options``:
    the options the scripted policy was built with."""

    replay: object
    events: dict[str, list[np.ndarray]]
    solved: list[bool]
    detours: list[bool]
    detour: str | None  # "<option>: what it does", None if the task has none
    cells: list[np.ndarray] | None = None
    policy_options: dict = field(default_factory=dict)


def collect_scripted(env_id: str, steps: int, noise: float, seed: int, image_size: int,
                     detour_fraction: float = 0.5, policy_options: dict | None = None) -> ScriptedData:
    """``steps`` env steps of the task's scripted policy with ``noise``; the detour in a
    ``detour_fraction`` of the episodes (see :class:`RecordEvents`); ``policy_options``: the
    policy's task-specific options (over :data:`POLICY_OPTIONS`)."""
    from thick_envs.minihack.scripted import make_scripted_policy
    from thick_agents.data.collect import collect

    kinds = task_events(env_id)
    options = {**POLICY_OPTIONS.get(env_id, {}), **(policy_options or {})}
    policy = make_scripted_policy(env_id, noise=noise, seed=seed, **options)
    env = RecordEvents(gym.make(env_id, image_size=image_size), policy, kinds, detour_fraction, seed)
    replay = collect(env, steps, policy=policy, seed=seed)
    env.close()
    n = replay.num_episodes
    events = {k: [np.array(ep[k], bool) for ep in env.events[:n]] for k in kinds}
    cells = [np.array(c, np.int64).reshape(-1, 2) for c in env.cells[:n]] if n and None not in env.cells[0] else None
    return ScriptedData(replay, events, env.solved[:n], env.detours[:n], env.detour_text, cells, options)


def dataset_info(data: ScriptedData, noise: float, detour_fraction: float) -> dict:
    return {"explorer": "scripted", "noise": noise, "detour": data.detour, "detour_fraction": detour_fraction,
            "policy_options": dict(data.policy_options),
            "detour_episodes": int(sum(data.detours)), "episodes": len(data.solved),
            "solved_episodes": int(sum(data.solved))}


# ------------------------------------------------------------------ scoring
def context_changes(model, episode: dict) -> np.ndarray:
    """Bool ``(T,)``: Λ_t > 0 in any unit, deterministic gates, for one whole episode."""
    from thick_agents.world_model.gatel0rd import context_changed

    model.eval()
    batch = {k: v[None] for k, v in episode.items()}
    with torch.no_grad():
        posts, _ = model.observe(batch, sample=False, noise=False)
    return context_changed(posts["gate"])[0].cpu().numpy()


def _scorable(ch) -> np.ndarray:
    ch = np.array(ch, bool)
    ch[:1] = False  # the context is initialised at the first step, not changed
    return ch


def change_rate(changes: list[np.ndarray]) -> float:
    """Fraction of scorable steps (all but each episode's step 0) with a context change."""
    n_changes = sum(int(_scorable(ch).sum()) for ch in changes)
    n_steps = sum(max(len(ch) - 1, 0) for ch in changes)
    return n_changes / max(n_steps, 1)


def event_windows(marks: np.ndarray, window: int = 1):
    """Per event t in ``marks``: the slice bounds ``(lo, hi)`` of its scorable window
    ``[max(t - window, 1), min(t + window, T - 1)]``."""
    for t in np.flatnonzero(marks):
        yield max(t - window, 1), min(t + window + 1, len(marks))


def _pct(x: float, n: int) -> float:
    return round(100.0 * x / max(n, 1), 1)


def score(changes: list[np.ndarray], marks: list[np.ndarray], window: int = 1, kind: str = "pickup") -> dict:
    """``{kind}_change_pct`` (% of events with a change in their window), ``{kind}s`` (the
    number of events), ``{kind}_chance_pct`` (the same for random changes at rate
    ``change_rate``, exact per event) and ``change_rate`` (rounded to 4 digits)."""
    p = change_rate(changes)
    hits, chance, total = 0, 0.0, 0
    for ch, mk in zip(changes, marks, strict=True):
        if len(ch) != len(mk):
            raise ValueError(f"changes ({len(ch)} steps) and events ({len(mk)} steps) of an episode differ")
        ch = _scorable(ch)
        for lo, hi in event_windows(mk, window):
            total += 1
            hits += bool(ch[lo:hi].any())
            chance += 1.0 - (1.0 - p) ** (hi - lo)
    return {f"{kind}_change_pct": _pct(hits, total), f"{kind}s": total,
            f"{kind}_chance_pct": _pct(chance, total), "change_rate": round(p, 4)}


def score_events(changes: list[np.ndarray], events: dict[str, list[np.ndarray]], table2_event: str = "pickup",
                 window: int = 1) -> dict:
    """:func:`score` for every kind of ``events``, plus ``table2_event``, ``table2_pct``
    and ``chance_pct`` (those of ``table2_event``)."""
    out: dict = {}
    for kind, marks in events.items():
        out.update(score(changes, marks, window, kind))
    out.update(table2_event=table2_event, table2_pct=out[f"{table2_event}_change_pct"],
               chance_pct=out[f"{table2_event}_chance_pct"])
    return out


OFFSET_BINS = ((0, 0, "0"), (1, 1, "1"), (2, 4, "2-4"), (5, 9, "5-9"), (10, None, "10+"))


def _offsets(changes: list[np.ndarray], marks: list[np.ndarray]) -> dict[str, int]:
    """The scorable changes counted by how many steps after the latest event (``marks``) of
    their episode they come, binned as :data:`OFFSET_BINS` (``"before"``: no event yet)."""
    offsets = {label: 0 for *_, label in OFFSET_BINS}
    offsets["before"] = 0
    for ch, mk in zip(changes, marks, strict=True):
        events = np.flatnonzero(mk)
        for t in np.flatnonzero(_scorable(ch)):
            past = events[events <= t]
            if not len(past):
                offsets["before"] += 1
                continue
            d = int(t - past[-1])
            offsets[next(label for lo, hi, label in OFFSET_BINS if d >= lo and (hi is None or d <= hi))] += 1
    return offsets


def _at_cells(changes: list[np.ndarray], cells: list[np.ndarray], top: int) -> dict[str, dict[str, int]]:
    """The ``top`` agent cells with the most changes: ``{"x,y": {"changes", "steps"}}`` (the
    cell at the changed step t; ``steps``: all scorable steps there)."""
    counts: dict[tuple[int, int], list[int]] = {}
    for ch, cl in zip(changes, cells, strict=True):
        ch = _scorable(ch)
        for t in range(1, len(ch)):
            c = counts.setdefault((int(cl[t][0]), int(cl[t][1])), [0, 0])
            c[0] += int(ch[t])
            c[1] += 1
    ranked = sorted(((n, m, xy) for xy, (n, m) in counts.items() if n), key=lambda v: (-v[0], v[2]))[:top]
    return {f"{x},{y}": {"changes": n, "steps": m} for n, m, (x, y) in ranked}


def where_changes(changes: list[np.ndarray], actions: list[np.ndarray], marks: list[np.ndarray],
                  action_names: tuple[str, ...] | None = None, events: dict[str, list[np.ndarray]] | None = None,
                  cells: list[np.ndarray] | None = None, top_cells: int = 8) -> dict:
    """Where the (scorable) changes are: ``after_action`` counts them by the action a_{t-1} that
    led to the changed step t (``actions``: an episode's ``(T, A)`` one-hot replay actions, row t =
    a_{t-1}); ``steps_after_event`` by how many steps after the latest event (``marks``) of their
    episode they come (``"before"``: no event yet); ``changes``: how many there are. With
    ``events`` (kind -> marks), ``steps_after`` gives the same count for every kind; with
    ``cells`` (per episode ``(T, 2)`` agent cells), ``at_cell`` the ``top_cells`` cells with the
    most changes and how many steps were spent there (a change's share of its cell's steps)."""
    names = list(action_names) if action_names else None
    after: dict[str, int] = {}
    total = 0
    for ch, act in zip(changes, actions, strict=True):
        for t in np.flatnonzero(_scorable(ch)):
            total += 1
            a = int(np.argmax(act[t]))
            key = names[a] if names and a < len(names) else str(a)
            after[key] = after.get(key, 0) + 1
    out = {"changes": total, "after_action": dict(sorted(after.items(), key=lambda kv: -kv[1])),
           "steps_after_event": _offsets(changes, marks)}
    if events:
        out["steps_after"] = {kind: _offsets(changes, mk) for kind, mk in events.items()}
    if cells is not None:
        out["at_cell"] = _at_cells(changes, cells, top_cells)
    return out


def events_info(result: dict, kinds: dict[str, EventKind]) -> dict:
    return {k: {"what": kind.what, "count": result[f"{k}s"], "change_pct": result[f"{k}_change_pct"],
                "chance_pct": result[f"{k}_chance_pct"]} for k, kind in kinds.items()}


# ------------------------------------------------------------------ benchmark
def train_world_model(cfg, replay, updates: int, device: str, progress: bool,
                      every: int = 0, at_every: Callable[[int, object], None] | None = None):
    """``updates`` world-model updates on ``replay``; with ``every`` > 0, ``at_every(u, model)``
    is called after 0, ``every``, 2·``every``, ... updates, below ``updates`` (it must not draw
    from torch's random stream: scoring with deterministic gates and mode z does not)."""
    from tqdm import tqdm

    from thick_agents.world_model.thick_world_model import ThickWorldModel

    data_cfg = cfg.data
    replay.seq_len, replay.batch_size, replay.prioritize_ends = data_cfg.seq_len, data_cfg.batch_size, data_cfg.prioritize_ends
    n_actions = replay.episodes[0]["action"].shape[-1]
    model = ThickWorldModel(cfg, n_actions, True, get_device(device))
    for u in tqdm(range(updates), desc="world model", disable=not progress):
        if every and at_every and u % every == 0:
            at_every(u, model)
        model.train_step(replay.sample())
    return model


def score_model(model, data: ScriptedData, env_id: str) -> tuple[list[np.ndarray], dict]:
    """Step 3 of the module docstring: ``(changes, score)``, the change masks of ``model`` on
    every episode of ``data`` and their :func:`score_events`."""
    changes = [context_changes(model, ep) for ep in data.replay.episodes]
    return changes, score_events(changes, data.events, TABLE2_EVENT.get(env_id, "pickup"))


def train_and_score(env_id: str, cfg, steps: int, updates: int, noise: float = 0.2, seed: int = 0,
                    device: str = "auto", progress: bool = False, detour_fraction: float = 0.5,
                    trace_every: int = 0, policy_options: dict | None = None):
    """Steps 1-3 of the module docstring: ``(model, data, score)`` with ``score`` as
    :func:`score_events` returns it (used by :func:`run` and by ``thick demo``). With
    ``trace_every`` > 0, ``score["trace"]`` lists the score every ``trace_every`` updates (the
    training itself is unchanged: the scoring draws no random numbers)."""
    torch.manual_seed(seed)
    data = collect_scripted(env_id, steps, noise, seed, cfg.data.image_size, detour_fraction, policy_options)
    if not data.replay.num_episodes:
        raise ValueError(f"no episode finished within {steps} steps; collect more steps")
    trace: list[dict] = []

    def record(u: int, model, res: dict | None = None) -> None:
        res = res if res is not None else score_model(model, data, env_id)[1]
        trace.append({"update": u, "change_rate": res["change_rate"], "table2_pct": res["table2_pct"],
                      "chance_pct": res["chance_pct"], "sparsity_scale": round(float(model.sparsity_scale()), 4)})

    model = train_world_model(cfg, data.replay, updates, device, progress, trace_every, record)
    changes, result = score_model(model, data, env_id)
    if trace_every:
        record(updates, model, result)   # the final row is the final score, not a second scoring
    actions = [ep["action"] for ep in data.replay.episodes]
    event = result["table2_event"]
    result["where"] = where_changes(changes, actions, data.events[event], getattr(_env_class(env_id), "ACTIONS", None),
                                    events=data.events, cells=data.cells)
    if trace_every:
        result["trace"] = trace
    return model, data, result


def _env_class(env_id: str):
    """The class behind a registered ``env_id`` (its ``ACTIONS`` names the discrete actions)."""
    from gymnasium.envs.registration import load_env_creator

    return load_env_creator(gym.spec(env_id).entry_point)


def run(env_id: str = "thick/KeyRoom-Fixed-S5-v0", steps: int = 3000, updates: int = 2000, noise: float = 0.2,
        preset: str = "cpu-small", seed: int = 0, device: str = "auto", progress: bool = False,
        detour_fraction: float = 0.5, trace_every: int = 0, values: bool = False,
        policy_options: dict | None = None, **overrides) -> dict:
    """The benchmark (see the module docstring); ``overrides``: preset fields. ``values``: also
    what each change is worth and costs (``values`` key, see :mod:`change_values`);
    ``policy_options``: the scripted policy's options (e.g. WandOfDeath's ``answer_random_zaps``)."""
    kinds = task_events(env_id)
    cfg = load_preset(preset, **overrides)
    start = time.perf_counter()
    model, data, result = train_and_score(env_id, cfg, steps, updates, noise, seed, device, progress,
                                          detour_fraction, trace_every, policy_options)
    if values:
        from thick_agents.benchmarks.change_values import change_values

        result["values"] = change_values(model, data.replay.episodes, data.events[result["table2_event"]], data.cells)
    return {"env": env_id, **result, "events": events_info(result, kinds), "updates": updates,
            "sparsity_scale": round(float(model.sparsity_scale()), 4),
            "dataset_steps": len(data.replay), "episodes": data.replay.num_episodes, "noise": noise,
            "preset": preset, "dataset": dataset_info(data, noise, detour_fraction),
            "seconds": round(time.perf_counter() - start, 1)}
