"""THICK for every SB3 agent: wrappers that hand a trained world model's latent state (and its
high level's subgoals) to PPO, DQN or any policy as observations.

``ThickFeatures(env, model)`` runs the world model's posterior filter online (Eqs. 2-4), one step
per env step, reset at each episode's start, deterministic (no gate noise, the mode of z): the
observation is the precise features s_t = [c_t, h_t, z_t] (Eq. 1), a ``Box(float32)`` of width
``C + H + n_cat * n_cls`` (``C = 0`` for a flat RSSM, e.g. a DreamerV2 save: the contexts-off
ablation). ``keep_image=True`` gives a ``Dict`` ``{"image", "features"}`` keeping the env's frames.

``ThickSubgoals(env, model)`` adds the high level's current subgoal: the mode of ẑ_{τ-1} (one-hot,
``n_cat * n_cls``) and its predicted time Δτ̂ (clipped to [0, seq_len]), planned with THICK PlaNet's rule and MCTS
(``SubgoalMPC.update_subgoals``: at the episode's start, at a context change once the subgoal is
``replan_inhibit`` steps old, and when it is reached). The subgoal is *reached* when Eq. 24's
similarity sim(s_t, ẑ_{τ-1}) of the posterior to the subgoal (the preset's
``subgoal_similarity``) is at least ``reach_threshold``, one step or more after it was set; then a
new one is planned at once. With ``subgoal_bonus=b`` the reward of that step is the env's reward
plus ``b * sim(s_t, ẑ_{τ-1})``, paid once per subgoal. That bonus can be farmed where the model's
contexts change at consecutive steps (e.g. at every bump into a wall): each new subgoal is then the
state the agent stands in, "reached" at the next step. ``require_progress=True`` rules that out: a
subgoal that already holds where it is set (similarity at least ``reach_threshold`` to the state it
is planned from) is never reached, so it pays nothing and is replaced only by THICK PlaNet's other
rules. ``subgoal_reward="potential"`` pays no bonus for reaching: it shapes every step with
``b * (γ Φ(o_t) − Φ(o_{t-1}))``, Φ(o) = sim(s, ẑ) of the observation's state and the subgoal shown
with it (0 after a termination; γ = ``shaping_gamma``, the agent's discount: then, the subgoal being
part of the observation, the shaping leaves the optimal policies as they were, Ng et al. 1999). Its
sum over an episode telescopes, so neither a wall bump nor any loop can farm it; stepping toward
the subgoal pays, a replan (a new subgoal, Φ lower) costs what was paid. The Box observation is
``[c, h, z, ẑ_{τ-1}, Δτ̂]``; with ``keep_image``, ``{"image", "features", "subgoal"}``.

Both pass the env's ``info`` through with one key added, ``info["thick"]``: ``context_changed``
(the gate opened at this step), and for subgoals ``subgoal_age`` (steps since it was set),
``subgoal_reached``, ``subgoal_similarity``, ``replanned``, ``bonus`` and ``extrinsic_reward``
(the env's own reward, also when a bonus is added).

``model``: a ``ThickWorldModel``, a ``thick train-world-model`` checkpoint (``world_model.pt``, or
its logdir), a saved agent zip (``ThickDreamer``, ``ThickPlaNet``, ``DreamerV2``, ...), or an agent
or ``ThickPolicy`` object. The env's frames must have the model's image size
(``gym.make(id, image_size=S)``) unless ``resize=True``, and its action space must be the model's.

VecEnv forms, ``VecThickFeatures(venv, model)`` and ``VecThickSubgoals(venv, model)`` (also what
``ThickFeatures(venv, model)`` returns for a ``VecEnv``): one batched filter call per step for all
``n_envs``; at an episode's end the terminal observation (``info["terminal_observation"]``) and the
new episode's first frame go through the same call. They give the same observations, rewards and
infos as ``DummyVecEnv`` of one wrapper per env. Put SB3's ``Monitor`` inside (under the wrapper),
so that logged returns are the env's own; ``VecNormalize`` and ``VecFrameStack`` go outside.

A model trained on wrapped observations records what it needs: ``record_world_model(model)``
stores the wrapper and its world model (path and sha256) in the SB3 model (``model.thick_wrapper``,
saved in the zip's JSON data); ``wrap_like(saved, env)`` wraps a new env the same way.
"""
from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

from thick_agents.atomic import file_sha256
from thick_agents.data.collect import action_dim, encode_action
from thick_agents.planning.mpc import SubgoalMPC, SubgoalState
from thick_agents.planning.objectives import goal_similarity
from thick_agents.sb3.policy import filter_step, model_images
from thick_agents.sb3.states import AgentState
from thick_agents.world_model.gatel0rd import context_changed
from thick_agents.world_model.thick_world_model import ThickWorldModel

WRAPPER_FORMAT = "thick-wrapper"
WRAPPER_VERSION = 1
SUBGOAL_REWARDS = ("reach", "potential")   # ThickSubgoals(subgoal_reward=...): module docstring

__all__ = ["ThickFeatures", "ThickSubgoals", "VecThickFeatures", "VecThickSubgoals", "find_wrapper",
           "load_world_model", "record_world_model", "wrap_like"]


# ----------------------------------------------------------------------------- the world model
def _agent_class(path: Path) -> str | None:
    """The toolkit class that saved the SB3 zip ``path`` (its ``_thick_format``), or None for any
    other file (torch's own files are zips too, without a ``data`` entry)."""
    try:
        with zipfile.ZipFile(path) as archive:
            if "data" not in archive.namelist():
                return None
            fmt = json.loads(archive.read("data")).get("_thick_format") or {}
    except (zipfile.BadZipFile, OSError, json.JSONDecodeError) as exc:
        if zipfile.is_zipfile(path):
            raise ValueError(f"{path} is not a readable agent checkpoint: {exc}") from exc
        return None
    name = fmt.get("algo") if isinstance(fmt, dict) else None
    if not name:
        raise ValueError(f"{path} is an SB3 zip but not a THICK toolkit agent: give a world model or a THICK agent")
    return name


def load_world_model(model: Any, device: str = "cpu") -> tuple[ThickWorldModel, dict]:
    """``(world model, source)`` for whatever ``model`` is (module docstring); ``source`` is
    ``{"kind", "path", "sha256"}`` (path and hash None for an object in memory)."""
    if isinstance(model, ThickWorldModel):
        return model, {"kind": "module", "path": None, "sha256": None}
    inner = getattr(model, "world_model", None)
    if isinstance(inner, ThickWorldModel):                      # an agent or a ThickPolicy
        return inner, {"kind": type(model).__name__, "path": None, "sha256": None}
    if not isinstance(model, (str, Path)):
        raise TypeError(f"model must be a ThickWorldModel, an agent, or the path of a world-model checkpoint or "
                        f"agent zip; got {type(model).__name__}")
    path = Path(model)
    if path.is_dir():
        found = [p for p in (path / "world_model.pt", path / "model.zip") if p.is_file()]
        if not found:
            raise FileNotFoundError(f"{path} holds neither world_model.pt (thick train-world-model) nor model.zip "
                                    "(thick train)")
        path = found[0]
    if not path.is_file():
        raise FileNotFoundError(f"no world model at {path} (give a world_model.pt, a logdir holding one, or an "
                                "agent zip)")
    source = {"path": str(path.resolve()), "sha256": file_sha256(path)}
    name = _agent_class(path)
    if name is not None:
        from thick_agents.registry import class_by_name

        agent = class_by_name(name).load(path, device=device)
        return agent.world_model, {"kind": name, **source}
    return ThickWorldModel.load(path, device), {"kind": "world-model checkpoint", **source}


def _check_action_space(space: spaces.Space, wm: ThickWorldModel, what: str) -> None:
    try:
        width = action_dim(space)
    except ValueError as exc:
        raise ValueError(f"{what}: {exc}") from None
    discrete = isinstance(space, spaces.Discrete)
    if width != wm.action_dim or discrete != wm.discrete:
        kind = "discrete" if wm.discrete else "continuous"
        raise ValueError(f"{what}'s action space {space} does not fit the world model, which was trained on "
                         f"{wm.action_dim} {kind} actions: wrap the task the model was trained on")


def _check_image_space(space: spaces.Space, size: int, resize: bool, what: str) -> None:
    if not (isinstance(space, spaces.Box) and space.dtype == np.uint8 and len(space.shape) == 3
            and space.shape[-1] == 3):
        raise ValueError(f"{what} must give (H, W, 3) uint8 image observations, as the thick/* tasks do; "
                         f"got {space}")
    if space.shape[:2] != (size, size) and not resize:
        raise ValueError(f"{what} gives {space.shape[0]}x{space.shape[1]} images but the world model reads "
                         f"{size}x{size}: make the env with gym.make(env_id, image_size={size}), or pass resize=True")


def _feature_bounds(wm: ThickWorldModel) -> tuple[np.ndarray, np.ndarray]:
    rssm = wm.rssm
    # c in [-1, 1] (a convex mix of tanh proposals), h in [-1, 1] (GRU), z one-hot
    low = np.concatenate([np.full(rssm.C + rssm.H, -1.0), np.zeros(rssm.Z)]).astype(np.float32)
    return low, np.ones(rssm.feat_dim, np.float32)


# --------------------------------------------------------------------------- the shared core
class _Core:
    """The filter (and subgoal) state of n envs and the one batched step that both the single-env
    wrappers (n = 1) and the VecEnv forms run."""

    def __init__(self, wm: ThickWorldModel, n: int, action_space: spaces.Space, *, subgoals: bool = False,
                 subgoal_bonus: float = 0.0, reach_threshold: float = 0.9, simulations: int | None = None,
                 require_progress: bool = False, subgoal_reward: str = "reach", shaping_gamma: float = 0.99):
        self.wm, self.n, self.action_space = wm.eval(), n, action_space
        rssm = wm.rssm
        self.state = AgentState(h=np.zeros((n, rssm.H), np.float32), c=np.zeros((n, rssm.C), np.float32),
                                z=np.zeros((n, rssm.n_cat, rssm.n_cls), np.float32),
                                action=np.zeros((n, wm.action_dim), np.float32))
        self.subgoals = subgoals
        if subgoals:
            if wm.high_level is None:
                raise ValueError("ThickSubgoals needs a THICK world model with a high level; this one is a flat RSSM "
                                 "(use ThickFeatures for it)")
            if not reach_threshold > 0:
                raise ValueError(f"reach_threshold must be > 0, got {reach_threshold}")
            pc = wm.cfg.planner
            self.planner = SubgoalMPC.from_config(wm, pc, rng=np.random.default_rng(0), gate_noise=False)
            if simulations is not None:
                self.planner.simulations = int(simulations)
            self.similarity = goal_similarity(pc.subgoal_similarity)
            self.memory = SubgoalState.empty(n, rssm.n_cat, rssm.n_cls, wm.action_dim)
            self.dt = np.zeros(n, np.float32)
            # Δτ̂ as observed: clipped to [0, seq_len], the longest segment the high level learnt from
            self.dt_max = float(wm.cfg.data.seq_len)
            self.bonus_scale, self.reach_threshold = float(subgoal_bonus), float(reach_threshold)
            self.require_progress = bool(require_progress)
            self.held_at_start = np.zeros(n, bool)    # the subgoal already held where it was planned
            if subgoal_reward not in SUBGOAL_REWARDS:
                raise ValueError(f"subgoal_reward must be one of {SUBGOAL_REWARDS}, got {subgoal_reward!r}")
            if not 0 < shaping_gamma <= 1:
                raise ValueError(f"shaping_gamma must be in (0, 1], got {shaping_gamma}")
            self.subgoal_reward, self.shaping_gamma = subgoal_reward, float(shaping_gamma)
            self.potential = np.zeros(n, np.float32)  # Φ of each env's last observation ("potential")

    def planned_similarity(self, logits: torch.Tensor, goal_logits: np.ndarray) -> np.ndarray:
        """``(k,)`` sim of each new subgoal ``goal_logits (k, n_cat, n_cls)`` to the state it was
        planned from (posterior ``logits``); at least ``reach_threshold``: it already holds there."""
        return self.similarity(logits, torch.as_tensor(goal_logits, device=logits.device)).cpu().numpy()

    @property
    def width(self) -> int:
        rssm = self.wm.rssm
        return rssm.feat_dim + (rssm.Z + 1 if self.subgoals else 0)

    def take(self, actions) -> None:
        """The env actions just taken (one per env): a_{t-1} of the next filter step."""
        if isinstance(self.action_space, spaces.Discrete):      # one-hot rows in one go
            acts = np.eye(self.action_space.n, dtype=np.float32)[np.asarray(actions, np.int64).reshape(-1)
                                                                 - int(self.action_space.start)]
        else:
            acts = np.stack([encode_action(self.action_space, a) for a in actions]).astype(np.float32)
        self.state = self.state._replace(action=acts)

    @torch.inference_mode()
    def observe(self, images: np.ndarray, starts: np.ndarray, rows: np.ndarray | None = None,
                keep: np.ndarray | None = None, terminated: np.ndarray | None = None) -> tuple[np.ndarray, list[dict]]:
        """One batched step: image row j (``images (m, S, S, 3)`` at the model's size) is a frame of
        env ``rows[j]`` (default: row j of env j), ``starts (m,)`` marks a frame that begins an
        episode. ``keep[j]`` (default all): row j's posterior becomes that env's state and its
        subgoal may be replanned; a row not kept is an episode's last frame (after it, the env
        resets): it is scored against the current subgoal and leaves the state as it was.
        ``terminated[j]`` (default: every row not kept): that last frame ends its episode by
        termination, not truncation (``subgoal_reward="potential"`` gives it Φ = 0).
        Returns the observations ``(m, width)`` and each row's ``info["thick"]``."""
        m = len(images)
        plain = rows is None and keep is None and m == self.n      # one frame per env, all kept: no copies
        rows = np.arange(m) if rows is None else np.asarray(rows, np.int64)
        keep = np.ones(m, bool) if keep is None else np.asarray(keep, bool)
        starts = np.asarray(starts, bool).reshape(m)
        state = self.state if plain else AgentState(*(x[rows] for x in self.state))
        post = filter_step(self.wm, images, state, starts, deterministic=True)
        feats = self.wm.rssm.features(post).cpu().numpy()                       # [c, h, z] (Eq. 1), float32
        changed = (context_changed(post["gate"]).cpu().numpy() if "gate" in post else np.zeros(m, bool)) & ~starts
        infos = [{"context_changed": bool(x)} for x in changed]
        rssm = self.wm.rssm
        C, H = rssm.C, rssm.H
        # copies: the observations handed out may be changed in place by whoever receives them
        c, h, z = feats[:, :C].copy(), feats[:, C:C + H].copy(), feats[:, C + H:].reshape(m, rssm.n_cat, rssm.n_cls).copy()
        if plain:
            self.state = AgentState(h=h, c=c, z=z, action=self.state.action)
        else:
            kept, envs = np.flatnonzero(keep), rows[keep]
            fields = self.state._asdict()
            for k, v in (("h", h), ("c", c), ("z", z)):
                fields[k] = fields[k].copy()
                fields[k][envs] = v[kept]
            self.state = AgentState(**fields)
        if not self.subgoals:
            return feats, infos
        kept, envs = np.flatnonzero(keep), rows[keep]
        old = self.memory
        age = np.where(starts, 0, old.age[rows] + 1)
        goal_logits = torch.as_tensor(old.goal_logits[rows], device=post["logits"].device)
        sim = self.similarity(post["logits"], goal_logits).cpu().numpy()
        reached = old.has_goal[rows] & ~starts & (age >= 1) & (sim >= self.reach_threshold)
        if self.require_progress:
            reached &= ~self.held_at_start[rows]
        held = self.held_at_start.copy()
        memory, dt = SubgoalState(*(x.copy() for x in (old.goal_logits, old.age, old.has_goal, old.goal_action,
                                                        old.passed))), self.dt.copy()
        replan = np.zeros(m, bool)
        sim_shown = sim.copy()                # sim(s_t, the subgoal handed out with s_t)
        if len(kept):                         # THICK PlaNet's rule for the kept rows (one row per env)
            new, planned, events = self.planner.update_subgoals(
                {k: v[kept] for k, v in post.items()},
                SubgoalState(old.goal_logits[envs], age[kept], old.has_goal[envs], old.goal_action[envs],
                             reached[kept]), starts[kept], deterministic=True)
            for field, value in zip(("goal_logits", "age", "has_goal", "goal_action", "passed"),
                                    (new.goal_logits, new.age, new.has_goal, new.goal_action, new.passed)):
                getattr(memory, field)[envs] = value
            for e in events:
                dt[envs[e["env"]]] = min(max(e["subgoal_dt"], 0.0), self.dt_max)
            replan[kept] = planned
            if planned.any() and (self.require_progress or self.subgoal_reward == "potential"):
                new_sim = self.planned_similarity(post["logits"][torch.as_tensor(kept[planned])],
                                                  new.goal_logits[planned])
                held[envs[planned]] = new_sim >= self.reach_threshold
                sim_shown[kept[planned]] = new_sim
        shown = np.where(keep[:, None, None], memory.goal_logits[rows], old.goal_logits[rows])
        shown_dt = np.where(keep, dt[rows], self.dt[rows])
        onehot = np.eye(self.wm.rssm.n_cls, dtype=np.float32)[shown.argmax(-1)].reshape(m, -1)
        obs = np.concatenate([feats, onehot, shown_dt[:, None].astype(np.float32)], 1)
        potential = None
        if self.subgoal_reward == "reach":
            bonus = self.bonus_scale * sim * reached
        else:
            shaping, potential = self.shaping(rows, keep, starts, terminated, sim_shown, memory, old)
            bonus = self.bonus_scale * shaping
        for j in range(m):
            infos[j].update(subgoal_age=0 if replan[j] else int(age[j]), subgoal_reached=bool(reached[j]),
                            subgoal_similarity=float(sim[j]), replanned=bool(replan[j]), bonus=float(bonus[j]))
            if potential is not None:
                infos[j]["potential"] = float(potential[j])
        self.memory, self.dt, self.held_at_start = memory, dt, held
        return obs, infos

    def shaping(self, rows, keep, starts, terminated, sim_shown, memory, old) -> tuple[np.ndarray, np.ndarray]:
        """``(m,)`` each row's potential-based shaping F = γ Φ(o_t) − Φ(o_{t-1}) (Ng, Harada & Russell 1999)
        with Φ(o) = sim(s, ẑ) of the observation's state and the subgoal handed out with it (0
        without one; 0 for a frame that ends its episode by termination). ``ẑ`` is part of the
        observation, so F is a potential of what the policy sees: over an episode it sums to
        γ^T Φ(o_T) − Φ(o_0) (discounted), whatever the path, so no loop pays. 0 at a start.
        Returns F and Φ(o_t) (``info["thick"]["potential"]``); updates each kept env's Φ."""
        m = len(rows)
        has = np.where(keep, memory.has_goal[rows], old.has_goal[rows])
        phi = np.where(has, sim_shown, 0.0).astype(np.float32)
        ended = ~keep if terminated is None else (~keep & np.asarray(terminated, bool).reshape(m))
        phi[ended] = 0.0
        f = np.where(starts, 0.0, self.shaping_gamma * phi - self.potential[rows]).astype(np.float32)
        potential = self.potential.copy()
        potential[rows[keep]] = phi[keep]
        self.potential = potential
        return f, phi


def _observation_space(core: _Core, image_space: spaces.Space | None) -> spaces.Space:
    low, high = _feature_bounds(core.wm)
    features = spaces.Box(low, high, dtype=np.float32)
    if core.subgoals:
        Z = core.wm.rssm.Z
        sub_low = np.zeros(Z + 1, np.float32)
        sub_high = np.concatenate([np.ones(Z), [core.dt_max]]).astype(np.float32)
        if image_space is None:
            return spaces.Box(np.concatenate([low, sub_low]), np.concatenate([high, sub_high]), dtype=np.float32)
        return spaces.Dict({"image": image_space, "features": features,
                            "subgoal": spaces.Box(sub_low, sub_high, dtype=np.float32)})
    return features if image_space is None else spaces.Dict({"image": image_space, "features": features})


def _split(core: _Core, flat: np.ndarray, images: np.ndarray | None):
    """The observations of ``flat`` ``(k, width)`` rows as the observation space wants them."""
    if images is None:
        return flat
    F = core.wm.rssm.feat_dim
    out = {"image": images, "features": flat[:, :F]}
    if core.subgoals:
        out["subgoal"] = flat[:, F:]
    return out


def _row(obs, i: int):
    return {k: v[i] for k, v in obs.items()} if isinstance(obs, dict) else obs[i]


# ------------------------------------------------------------------------- single-env wrappers
class ThickFeatures(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """Observations [c, h, z] of a trained world model's filter (module docstring). For a VecEnv
    ``ThickFeatures(venv, model)`` returns ``VecThickFeatures(venv, model)``."""

    SUBGOALS = False

    def __new__(cls, env, *args, **kwargs):
        if isinstance(env, VecEnv):
            vec = VecThickSubgoals if cls.SUBGOALS else VecThickFeatures
            return vec(env, *args, **kwargs)
        return super().__new__(cls)

    def __init__(self, env: gym.Env, model: Any, keep_image: bool = False, resize: bool = False,
                 device: str = "cpu", **subgoal_kwargs):
        gym.utils.RecordConstructorArgs.__init__(self, model=model, keep_image=keep_image, resize=resize,
                                                 device=device, **subgoal_kwargs)   # env.spec can remake it
        gym.ObservationWrapper.__init__(self, env)
        wm, self.source = load_world_model(model, device)
        what = f"{type(self).__name__}: the env"
        _check_image_space(env.observation_space, wm.cfg.data.image_size, resize, what)
        _check_action_space(env.action_space, wm, what)
        self.keep_image, self.resize, self.options = bool(keep_image), bool(resize), dict(subgoal_kwargs)
        self.core = _Core(wm, 1, env.action_space, subgoals=self.SUBGOALS, **subgoal_kwargs)
        self.observation_space = _observation_space(self.core, env.observation_space if keep_image else None)
        self._start, self._last_info = True, {}

    @property
    def world_model(self) -> ThickWorldModel:
        return self.core.wm

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        self._start = True
        obs, info = super().reset(seed=seed, options=options)
        return obs, {**info, "thick": self._last_info}

    def step(self, action):
        self.core.take([action])
        obs, reward, terminated, truncated, info = super().step(action)
        return obs, reward, terminated, truncated, {**info, "thick": self._last_info}

    def observation(self, observation):
        frames = model_images(np.asarray(observation)[None], self.core.wm.cfg.data.image_size)
        flat, infos = self.core.observe(frames, np.array([self._start]))
        self._start, self._last_info = False, infos[0]
        obs = _split(self.core, flat, np.asarray(observation)[None] if self.keep_image else None)
        return _row(obs, 0)

    def record(self) -> dict:
        """What a model trained on this wrapper's observations needs (``record_world_model``)."""
        return _record(self)


class ThickSubgoals(ThickFeatures):
    """``ThickFeatures`` plus the high level's subgoal ẑ_{τ-1} and its Δτ̂, and an optional bonus
    for reaching it (module docstring). Keywords: ``subgoal_bonus`` (default 0: rewards unchanged),
    ``reach_threshold`` (0.9), ``simulations`` (MCTS simulations per plan; the preset's
    ``mcts_simulations`` by default), ``require_progress`` (False: a subgoal that holds where it
    is set is reached at the next step; True: never), ``subgoal_reward`` (``"reach"``: the bonus
    once per reached subgoal; ``"potential"``: potential-based shaping toward the subgoal) and
    ``shaping_gamma`` (its γ, 0.99: SB3's default discount; set the agent's)."""

    SUBGOALS = True

    def __init__(self, env: gym.Env, model: Any, keep_image: bool = False, resize: bool = False,
                 device: str = "cpu", subgoal_bonus: float = 0.0, reach_threshold: float = 0.9,
                 simulations: int | None = None, require_progress: bool = False,
                 subgoal_reward: str = "reach", shaping_gamma: float = 0.99):
        super().__init__(env, model, keep_image, resize, device, subgoal_bonus=subgoal_bonus,
                         reach_threshold=reach_threshold, simulations=simulations,
                         require_progress=require_progress,
                         subgoal_reward=subgoal_reward, shaping_gamma=shaping_gamma)

    def step(self, action):
        self.core.take([action])
        obs, reward, terminated, truncated, info = self.env.step(action)
        frames = model_images(np.asarray(obs)[None], self.core.wm.cfg.data.image_size)
        # the episode's last frame is scored against the subgoal but plans none (the reset will)
        flat, infos = self.core.observe(frames, np.array([False]), keep=np.array([not (terminated or truncated)]),
                                        terminated=np.array([bool(terminated)]))
        thick = {**infos[0], "extrinsic_reward": float(reward)}
        out = _row(_split(self.core, flat, np.asarray(obs)[None] if self.keep_image else None), 0)
        return out, float(reward) + thick["bonus"], terminated, truncated, {**info, "thick": thick}


# ----------------------------------------------------------------------------- VecEnv forms
class VecThickFeatures(VecEnvWrapper):
    """``ThickFeatures`` for a whole VecEnv: one batched filter call per step (module docstring)."""

    SUBGOALS = False

    def __init__(self, venv: VecEnv, model: Any, keep_image: bool = False, resize: bool = False,
                 device: str = "cpu", **subgoal_kwargs):
        wm, self.source = load_world_model(model, device)
        name = type(self).__name__
        _check_image_space(venv.observation_space, wm.cfg.data.image_size, resize, f"{name}: the VecEnv")
        _check_action_space(venv.action_space, wm, f"{name}: the VecEnv")
        self.keep_image, self.resize, self.options = bool(keep_image), bool(resize), dict(subgoal_kwargs)
        self.core = _Core(wm, venv.num_envs, venv.action_space, subgoals=self.SUBGOALS, **subgoal_kwargs)
        super().__init__(venv, observation_space=_observation_space(
            self.core, venv.observation_space if keep_image else None))

    @property
    def world_model(self) -> ThickWorldModel:
        return self.core.wm

    def _frames(self, obs: np.ndarray) -> np.ndarray:
        return model_images(obs, self.core.wm.cfg.data.image_size)

    def reset(self):
        obs = self.venv.reset()
        flat, _ = self.core.observe(self._frames(obs), np.ones(self.num_envs, bool))
        return _split(self.core, flat, obs if self.keep_image else None)

    def step_async(self, actions: np.ndarray) -> None:
        self.core.take(list(actions))
        self.venv.step_async(actions)

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        dones = np.asarray(dones, bool)
        idx = np.flatnonzero(dones)
        finals = [infos[i]["terminal_observation"] for i in idx]
        n = self.num_envs
        frames = self._frames(np.concatenate([obs, np.stack(finals)]) if len(idx) else obs)
        # one batched call: every env's frame now (a new episode's first where done) and the
        # ended episodes' last frames
        if len(idx):
            ended = np.array([not infos[i].get("TimeLimit.truncated", False) for i in idx], bool)
            everything, thick_all = self.core.observe(frames, np.concatenate([dones, np.zeros(len(idx), bool)]),
                                                      np.concatenate([np.arange(n), idx]),
                                                      np.concatenate([np.ones(n, bool), np.zeros(len(idx), bool)]),
                                                      np.concatenate([np.zeros(n, bool), ended]))
        else:                                     # no episode ended: one frame per env
            everything, thick_all = self.core.observe(frames, dones)
        flat, thick, final_flat, final_thick = everything[:n], thick_all[:n], everything[n:], thick_all[n:]
        rewards = np.array(rewards, copy=True)            # the VecEnv's dtype (float32 for SB3's)
        infos = [dict(info) for info in infos]
        for i in range(self.num_envs):
            infos[i]["thick"] = thick[i]
        for j, i in enumerate(idx):              # a done env's step is its episode's last
            infos[i]["thick"] = final_thick[j]
            infos[i]["terminal_observation"] = _row(_split(self.core, final_flat[j:j + 1],
                                                           finals[j][None] if self.keep_image else None), 0)
        if self.SUBGOALS:
            for i in range(self.num_envs):
                infos[i]["thick"]["extrinsic_reward"] = float(rewards[i])
                rewards[i] += infos[i]["thick"]["bonus"]
        return _split(self.core, flat, obs if self.keep_image else None), rewards, dones, infos

    def record(self) -> dict:
        """What a model trained on this wrapper's observations needs (``record_world_model``)."""
        return _record(self)


class VecThickSubgoals(VecThickFeatures):
    """``ThickSubgoals`` for a whole VecEnv (module docstring); keywords as ``ThickSubgoals``'."""

    SUBGOALS = True

    def __init__(self, venv: VecEnv, model: Any, keep_image: bool = False, resize: bool = False,
                 device: str = "cpu", subgoal_bonus: float = 0.0, reach_threshold: float = 0.9,
                 simulations: int | None = None, require_progress: bool = False,
                 subgoal_reward: str = "reach", shaping_gamma: float = 0.99):
        super().__init__(venv, model, keep_image, resize, device, subgoal_bonus=subgoal_bonus,
                         reach_threshold=reach_threshold, simulations=simulations,
                         require_progress=require_progress,
                         subgoal_reward=subgoal_reward, shaping_gamma=shaping_gamma)


# ------------------------------------------------------------------- saved models' requirements
def _record(wrapper) -> dict:
    return {"format": WRAPPER_FORMAT, "version": WRAPPER_VERSION,
            "wrapper": "ThickSubgoals" if wrapper.SUBGOALS else "ThickFeatures",
            "world_model": dict(wrapper.source), "image_size": wrapper.core.wm.cfg.data.image_size,
            "keep_image": wrapper.keep_image, "resize": wrapper.resize, "options": dict(wrapper.options),
            "width": wrapper.core.width}


def find_wrapper(env) -> ThickFeatures | VecThickFeatures | None:
    """The THICK wrapper inside ``env`` (a VecEnv chain, or a gym wrapper chain; for a VecEnv of
    single-env wrappers, the first env's), or None."""
    while env is not None:
        if isinstance(env, (ThickFeatures, VecThickFeatures)):
            return env
        if isinstance(env, VecEnv) and not isinstance(env, VecEnvWrapper):
            inner = getattr(env, "envs", None)             # DummyVecEnv
            return find_wrapper(inner[0]) if inner else None
        env = getattr(env, "venv", None) if isinstance(env, VecEnvWrapper) else getattr(env, "env", None)
    return None


def record_world_model(model, env=None) -> dict:
    """Store in the SB3 ``model`` (its attribute ``thick_wrapper``, which ``model.save`` writes into
    the zip's JSON data) which THICK wrapper and world model its observations come from: the
    wrapper found in ``env`` (default: the model's own env). Returns the record."""
    wrapper = find_wrapper(env if env is not None else model.get_env())
    if wrapper is None:
        raise ValueError("no ThickFeatures / ThickSubgoals wrapper in the env: nothing to record")
    model.thick_wrapper = wrapper.record()
    return model.thick_wrapper


def wrap_like(saved, env, model: Any = None, check_hash: bool = True, device: str = "cpu"):
    """``env`` (a gym env or a VecEnv) wrapped as the one a model was trained on: ``saved`` is the
    SB3 model (loaded with ``PPO.load`` etc.) or its ``thick_wrapper`` record. ``model``: the world
    model to use instead of the recorded path; with ``check_hash`` a recorded file whose sha256
    differs (retrained since) raises a ValueError."""
    record = saved if isinstance(saved, dict) else getattr(saved, "thick_wrapper", None)
    if not isinstance(record, dict) or record.get("format") != WRAPPER_FORMAT:
        raise ValueError("this model records no THICK wrapper (it was not trained on ThickFeatures / ThickSubgoals "
                         "observations, or record_world_model was not called before saving)")
    if record.get("version") != WRAPPER_VERSION:
        raise ValueError(f"THICK wrapper record version {record.get('version')} unsupported "
                         f"(this code reads version {WRAPPER_VERSION})")
    source = record["world_model"]
    if model is None:
        if not source.get("path"):
            raise ValueError("the model was trained on a world model held in memory (no path recorded): "
                             "pass model=... to wrap_like")
        model = source["path"]
        if check_hash and source.get("sha256") and Path(model).is_file() and file_sha256(Path(model)) != source["sha256"]:
            raise ValueError(f"{model} changed since the model was trained on it (sha256 differs); pass "
                             "check_hash=False to use it anyway")
    cls = {"ThickFeatures": ThickFeatures, "ThickSubgoals": ThickSubgoals}[record["wrapper"]]
    wrapped = cls(env, model, record["keep_image"], record["resize"], device, **record.get("options", {}))
    if wrapped.core.width != record["width"]:
        raise ValueError(f"the world model gives {wrapped.core.width}-wide observations; the model was trained on "
                         f"{record['width']}")
    return wrapped
