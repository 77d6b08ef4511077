"""Shared base of the Multiworld-style Sawyer tasks (Suppl. E.2), rebuilt on Meta-World v3.

The paper used the mujoco-py Multiworld suite, which no longer installs; these tasks
rebuild Pusher, Door and PickUp on Meta-World v3 (MuJoCo 3). One base class does the
common work, the task modules (``pusher``, ``door``, ``pickup``) only declare

- which Meta-World env they wrap (``mw_env_name``) and its fixed task vector
  (``task_vector``: Meta-World's ``rand_vec``, i.e. object start [+ goal]; frozen, so
  there is no task randomisation),
- the hand start (``hand_init``), action repeat, action size and the mapping of the
  agent's action onto Meta-World's 4-D action ``[dx, dy, dz, gripper]`` (``_mw_action``),
- the camera (``camera``) and the reward (``_reward_and_info``).

Stepping. One agent step = ``action_repeat`` Meta-World steps; each Meta-World step
moves the mocap target by ``action * 0.01`` m and runs ``frame_skip = 5`` MuJoCo steps
(exactly what ``SawyerXYZEnv.step`` does, minus its own reward computation), so the
physics is bit-identical to the raw backend fed the mapped 4-D action
``action_repeat`` times (checked in ``tests/test_sawyer_mechanics.py``).

Reset. The first ``reset`` runs Meta-World's own reset (hand moved to ``hand_init``,
object and goal placed from the frozen task vector) and snapshots the full MuJoCo
integration state; later resets restore that snapshot (same state, ~50x cheaper).
There is nothing random in the task; ``reset(seed=s)`` seeds ``self.np_random`` as
Gymnasium requires, and the same seed and actions give the same observations and
rewards (indeed any seed does).

Rendering. A ``mujoco.Renderer`` at the target size (``render_size``, default
``image_size``) with shadows, reflections, skybox and multisampling off, a small
offscreen buffer, a fixed free camera per task, and robot parts that the camera never
sees (pedestal, head, base links, table legs) moved to a hidden geom group. It renders
once per agent step, not per MuJoCo step. Default Meta-World rendering: ~9 frames/s at
64x64 on a CPU (Mesa llvmpipe); with these settings the registered tasks run at
roughly 180-300 agent steps/s (physics included) on one core.
The goal site is drawn as a yellow sphere (Fig. 10); all other sites are hidden.

Privileged state. ``privileged_state()`` returns the true simulator state the reward is
computed from (for scripted controllers and tests, never part of the observation).
"""
from __future__ import annotations

import atexit
import weakref
from dataclasses import dataclass
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ..common import image_space, require, resize_frame, validate_action

# Meta-World's physics: timestep 0.0025 s x frame_skip 5 = 12.5 ms per Meta-World step.
_MW_STEP_SECONDS = 0.0125

# Geoms (by body name) that no task camera sees: hidden from rendering only (their
# group is moved to a disabled one; contacts are unaffected). Saves most vertex work.
_OFFSCREEN_BODIES = (
    "controller_box", "pedestal_feet", "torso", "pedestal", "right_arm_base_link",
    "right_l0", "head", "screen",
)
_HIDDEN_GROUP = 5

_LIVE_ENVS: "weakref.WeakSet[SawyerMultiworldEnv]" = weakref.WeakSet()
_EXIT_HOOK_REGISTERED = False


def _close_renderers_at_exit() -> None:
    # Free GL contexts before EGL's display is terminated (otherwise
    # mujoco.Renderer.__del__ prints EGL errors at interpreter shutdown).
    for env in list(_LIVE_ENVS):
        try:
            env._close_renderer()
        except Exception:  # pragma: no cover - best effort at exit
            pass


def _register_exit_hook() -> None:
    # Registered after MuJoCo's EGL module registers eglTerminate (on the first context),
    # so that (atexit being LIFO) it runs first.
    global _EXIT_HOOK_REGISTERED
    if not _EXIT_HOOK_REGISTERED:
        atexit.register(_close_renderers_at_exit)
        _EXIT_HOOK_REGISTERED = True


@dataclass(frozen=True)
class CameraSpec:
    """A MuJoCo free camera: looks at ``lookat`` from ``distance`` metres, turned by
    ``azimuth`` degrees about the world z axis and tilted by ``elevation`` (negative:
    looking down). Meta-World's named cameras render upside down with mujoco.Renderer
    and frame the scene loosely, so each task defines its own."""

    lookat: tuple[float, float, float]
    distance: float
    azimuth: float
    elevation: float
    fovy: float | None = None  # None keeps the model's default (45 degrees)


def _make_metaworld_env(env_name: str, task_vector, hand_init, max_path_length: int):
    """Construct the Meta-World v3 env ``env_name`` with a frozen task (no randomisation)."""
    require("metaworld", "metaworld")
    from metaworld.env_dict import ALL_V3_ENVIRONMENTS

    # width/height only size Meta-World's own (unused) renderer buffer.
    mw = ALL_V3_ENVIRONMENTS[env_name](render_mode=None, width=64, height=64)
    mw._partially_observable = False  # Meta-World's 39-D state includes the goal (raw backend)
    del mw.sawyer_observation_space  # cached_property: recompute for the new observability
    mw.observation_space = mw.sawyer_observation_space
    mw._last_rand_vec = np.asarray(task_vector, dtype=np.float64).copy()
    mw._freeze_rand_vec = True
    mw._set_task_called = True
    if hand_init is not None:
        mw.hand_init_pos = np.asarray(hand_init, dtype=np.float64).copy()
    mw.max_path_length = max_path_length
    return mw


def _configure_fast_rendering(model, render_size: int) -> None:
    """Model-level visual settings for cheap off-screen frames (before the Renderer exists)."""
    model.vis.quality.shadowsize = 0
    model.vis.quality.offsamples = 0
    model.vis.global_.offwidth = render_size
    model.vis.global_.offheight = render_size


def _style_scene(model) -> None:
    """Make the goal marker visible (yellow, Fig. 10), hide other sites and unseen geoms."""
    import mujoco

    for i in range(model.nsite):
        if model.site(i).name != "goal":
            model.site_rgba[i, 3] = 0.0
    hidden_bodies = {model.body(name).id for name in _OFFSCREEN_BODIES if _has_body(model, name)}
    for g in range(model.ngeom):
        if model.geom_bodyid[g] in hidden_bodies:
            model.geom_group[g] = _HIDDEN_GROUP
        # table legs: a mesh under the table top, never visible from above
        elif model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH and model.body(model.geom_bodyid[g]).name == "tablelink":
            model.geom_group[g] = _HIDDEN_GROUP


def _has_body(model, name: str) -> bool:
    import mujoco

    return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name) >= 0


class _FastRenderer:
    """A ``mujoco.Renderer`` with a fixed free camera and cheap scene flags."""

    def __init__(self, model, render_size: int, camera: CameraSpec):
        import mujoco

        self._mujoco = mujoco
        _configure_fast_rendering(model, render_size)
        try:
            self.renderer = mujoco.Renderer(model, render_size, render_size, max_geom=500)
        except Exception as exc:  # mujoco.FatalError when no GL platform could be set up
            raise RuntimeError(
                f"Could not create an off-screen MuJoCo renderer ({exc}). MUJOCO_GL is read when "
                "mujoco is first imported: import envs (or thick_agents) before mujoco, or set "
                "MUJOCO_GL=egl (or osmesa) in the environment."
            ) from exc
        _register_exit_hook()
        flags = self.renderer.scene.flags
        for flag in (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION,
                     mujoco.mjtRndFlag.mjRND_SKYBOX, mujoco.mjtRndFlag.mjRND_FOG):
            flags[flag] = 0
        self.option = mujoco.MjvOption()
        self.option.geomgroup[_HIDDEN_GROUP] = 0
        self.option.sitegroup[:] = 0
        self.option.sitegroup[0] = 1
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        self.camera.lookat[:] = camera.lookat
        self.camera.distance = camera.distance
        self.camera.azimuth = camera.azimuth
        self.camera.elevation = camera.elevation
        if camera.fovy is not None:
            model.vis.global_.fovy = camera.fovy

    def render(self, data) -> np.ndarray:
        self.renderer.update_scene(data, camera=self.camera, scene_option=self.option)
        return self.renderer.render()

    def close(self) -> None:
        self.renderer.close()


class SawyerMultiworldEnv(gym.Env):
    """Base of the pixel Sawyer tasks: fixed task, fast renderer, action repeat, seeding.

    Observation: ``Box(0, 255, (S, S, 3), uint8)`` from a fixed camera (S = ``image_size``).
    No termination; truncation comes from the registered ``TimeLimit`` (50 agent steps).

    Args:
        image_size: side S of the square observation.
        render_mode: ``None`` or ``"rgb_array"`` (``render()`` then returns the frame of
            the current observation).
        render_size: side of the frame MuJoCo renders before it is resized to S with
            ``resize_frame`` (INTER_AREA); default S (no resize). ``2 * S`` gives
            anti-aliased frames at some speed cost.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 80}

    # --- declared by each task --------------------------------------------------------
    mw_env_name: ClassVar[str] = ""
    task_vector: ClassVar[tuple[float, ...]] = ()
    hand_init: ClassVar[tuple[float, float, float] | None] = None
    action_repeat: ClassVar[int] = 1
    action_dim: ClassVar[int] = 3
    camera: ClassVar[CameraSpec]
    goal_rgba: ClassVar[tuple[float, float, float, float]] = (1.0, 0.85, 0.0, 1.0)
    goal_size: ClassVar[float] = 0.025
    show_goal: ClassVar[bool] = True  # draw the goal site (Pusher, PickUp; Door has none to show)
    max_agent_steps: ClassVar[int] = 50  # the registered TimeLimit (for the raw backend)
    # Meta-World reward version for the raw backend's own step (None: Meta-World's default)
    raw_reward_function_version: ClassVar[str | None] = None

    def __init__(self, image_size: int = 64, render_mode: str | None = None,
                 render_size: int | None = None):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.observation_space = image_space(image_size)
        self.action_space = spaces.Box(-1.0, 1.0, (self.action_dim,), np.float32)
        self.render_mode = render_mode
        self.image_size = int(image_size)
        self.render_size = int(render_size) if render_size is not None else self.image_size
        import mujoco

        self._mujoco = mujoco
        self._mw = self._build_backend()
        self._renderer: _FastRenderer | None = None
        self._reset_state: np.ndarray | None = None
        self._frame: np.ndarray | None = None
        self._needs_reset = True
        self.sim_steps = 0  # Meta-World steps since reset (= action_repeat x agent steps)
        _LIVE_ENVS.add(self)

    # --- construction -------------------------------------------------------------------
    @classmethod
    def _build_backend(cls):
        mw = _make_metaworld_env(cls.mw_env_name, cls.task_vector, cls.hand_init,
                                 max_path_length=cls.max_agent_steps * cls.action_repeat)
        _style_scene(mw.model)
        goal = mw.model.site("goal")
        goal.rgba[:] = cls.goal_rgba if cls.show_goal else (0.0, 0.0, 0.0, 0.0)
        goal.size[0] = cls.goal_size
        goal.group[0] = 0
        return mw

    @classmethod
    def raw_backend(cls, image_size: int = 64, render_size: int | None = None, **_task_kwargs):
        """The raw Meta-World env of this task, for ``thick bench env`` (wrapper overhead).

        A Gymnasium env: same Meta-World class, frozen task, hand start and scene
        styling as the wrapped task; it steps with Meta-World's own 4-D actions
        ``[dx, dy, dz, gripper]`` (``SawyerXYZEnv.step``, including Meta-World's own
        reward code), truncates after ``50 * action_repeat`` of its steps (the same
        simulated time as one registered episode), and renders an rgb_array frame after
        every ``reset``/``step`` with the same renderer settings (``info["pixels"]`` and
        ``render()``). Task kwargs such as ``reward_type`` are accepted and ignored.
        Its rewards are Meta-World's, not the task's (see ``raw_reward_function_version``).
        """
        mw = cls._build_backend()
        if cls.raw_reward_function_version is not None:
            mw.reward_function_version = cls.raw_reward_function_version
        return _RawBackend(mw, render_size or image_size, cls.camera)

    # --- Gymnasium API ------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        mujoco = self._mujoco
        m, d = self._mw.model, self._mw.data
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        if self._reset_state is None:
            self._mw.reset()  # Meta-World's own reset, once
            self._reset_state = np.empty(mujoco.mj_stateSize(m, spec))
            mujoco.mj_getState(m, d, self._reset_state, spec)
        # Every reset (the first too) restores the snapshot the same way. mj_forward
        # refreshes derived quantities (Meta-World moves the goal site after its last
        # forward) but also rewrites qacc_warmstart, so the state is set once more.
        mujoco.mj_resetData(m, d)
        mujoco.mj_setState(m, d, self._reset_state, spec)
        mujoco.mj_forward(m, d)
        mujoco.mj_setState(m, d, self._reset_state, spec)
        self._mw.curr_path_length = 0
        self.sim_steps = 0
        self._needs_reset = False
        self._on_reset()
        obs = self._observe()
        _, info = self._reward_and_info()
        return obs, {**info, "is_success": info["success"]}

    def step(self, action):
        if self._needs_reset:
            raise RuntimeError("Call reset() before step().")
        action = validate_action(self.action_space, action)
        mw_action = np.asarray(self._mw_action(action), dtype=np.float32)  # Meta-World's action dtype
        mw, mujoco = self._mw, self._mujoco
        ctrl = np.array([mw_action[3], -mw_action[3]])
        for _ in range(self.action_repeat):  # as SawyerXYZEnv.step, without its reward code
            mw.set_xyz_action(mw_action[:3])
            mw.do_simulation(ctrl, n_frames=mw.frame_skip)
            mujoco.mj_forward(mw.model, mw.data)
        self.sim_steps += self.action_repeat
        obs = self._observe()
        reward, info = self._reward_and_info()
        return obs, float(reward), False, False, {**info, "is_success": info["success"]}

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called with render_mode=None; make the env with render_mode='rgb_array'.")
            return None
        if self._frame is None:
            self._frame = self._render_frame()
        return self._frame.copy()

    def close(self) -> None:
        self._close_renderer()
        super().close()

    # --- state for controllers / tests ---------------------------------------------------
    def privileged_state(self) -> dict[str, Any]:
        """True simulator state (copies). Keys, all world-frame metres unless noted:

        - ``hand``: (3,) gripper tool centre (mid-point of the two fingertips),
        - ``mocap``: (3,) the mocap target the hand is welded to (moved by the actions),
        - ``gripper``: fingers' opening in [0, 1] (1 = fully open),
        - ``object``: (3,) object position (puck / block; door: handle),
        - ``goal``: (3,) goal position (door: Meta-World's pull target, unused by the reward),
        - ``time``: simulated seconds since reset; ``sim_steps``: Meta-World steps since reset.
        Task modules add their own keys (``distance``, ``door_angle``).
        """
        mw = self._mw
        fingers = np.linalg.norm(mw.data.body("rightclaw").xpos - mw.data.body("leftclaw").xpos)
        return {
            "hand": np.array(mw.tcp_center, dtype=np.float64),
            "mocap": mw.data.mocap_pos[0].copy(),
            "gripper": float(np.clip(fingers / 0.1, 0.0, 1.0)),
            "object": np.array(mw._get_pos_objects(), dtype=np.float64),
            "goal": np.array(mw._target_pos, dtype=np.float64),
            "time": float(mw.data.time),
            "sim_steps": int(self.sim_steps),
        }

    # --- task hooks ------------------------------------------------------------------------
    def _mw_action(self, action: np.ndarray) -> np.ndarray:
        """Map the agent's (validated) action to Meta-World's ``[dx, dy, dz, gripper]``."""
        raise NotImplementedError

    def _on_reset(self) -> None:
        """Task bookkeeping after a reset (e.g. the initial distance delta_1)."""

    def _reward_and_info(self) -> tuple[float, dict[str, Any]]:
        raise NotImplementedError

    # --- internals ------------------------------------------------------------------------
    def _render_frame(self) -> np.ndarray:
        if self._renderer is None:
            self._renderer = _FastRenderer(self._mw.model, self.render_size, self.camera)
        return resize_frame(self._renderer.render(self._mw.data), self.image_size)

    def _observe(self) -> np.ndarray:
        self._frame = self._render_frame()
        return self._frame

    def _close_renderer(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


class _RawBackend(gym.Wrapper):
    """Meta-World env as it is (4-D actions, 39-D state observations), plus one frame
    rendered with the task's fast renderer after every reset/step (``info["pixels"]``)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 80}

    def __init__(self, mw_env, render_size: int, camera: CameraSpec):
        super().__init__(mw_env)
        self._camera = camera
        self._render_size = render_size
        self._renderer: _FastRenderer | None = None
        self._frame: np.ndarray | None = None
        _LIVE_ENVS.add(self)

    @property
    def render_mode(self) -> str:
        return "rgb_array"

    def _render(self) -> np.ndarray:
        if self._renderer is None:
            self._renderer = _FastRenderer(self.env.unwrapped.model, self._render_size, self._camera)
        self._frame = self._renderer.render(self.env.unwrapped.data)
        return self._frame

    def reset(self, *, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options=options)
        info = dict(info, pixels=self._render())
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        info = dict(info, pixels=self._render())
        return obs, reward, terminated, truncated, info

    def render(self):
        return None if self._frame is None else self._frame.copy()

    def _close_renderer(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def close(self):
        self._close_renderer()
        super().close()
