"""Pusher (Suppl. E.2): push the puck onto the fixed goal; 2-D actions move the hand in x/y.

Built on Meta-World's ``push-v3``. The hand starts low (fingertips at puck height), with
the gripper closed (constant command +1) and z held (the agent has no z action, so the
mocap height never changes). The puck starts between the hand and the goal.

Reward (Eq. 34), with delta_t the x-y distance between puck and goal:
dense ``r_t = 1 - delta_t / delta_1`` (delta_1: the distance at the start of the episode,
a constant of this fixed task), sparse ``r_t = 1`` iff ``delta_t < 0.025`` else 0.
``info``: ``distance`` (delta_t), ``success`` (delta_t < 0.025), ``initial_distance``.
"""
from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from ..multiworld.base import CameraSpec, SawyerMultiworldEnv

SUCCESS_DISTANCE = 0.025


class SawyerPusherEnv(SawyerMultiworldEnv):
    """## Description
    Sawyer pushes a puck onto a fixed goal (Suppl. E.2), on Meta-World's ``push-v3``; the
    gripper is held closed and the hand's height fixed at the puck's.

    ## Action Space
    ``Box(-1, 1, (2,), float32)``: (dx, dy) of the hand (mocap) per step.

    ## Observation Space
    ``Box(0, 255, (S, S, 3), uint8)``: the camera image, S = ``image_size`` (default 64).

    ## Rewards
    Eq. 34 with delta_t the puck-goal x-y distance: dense ``1 - delta_t / delta_1``; sparse
    ``1`` iff ``delta_t < 0.025`` else 0.

    ## Starting State
    Fixed: hand low in front of the puck, the puck between the hand and the goal.

    ## Episode End
    Never terminates; truncated after 50 steps (the registration's ``max_episode_steps``).
    ``info``: ``success`` = ``is_success`` (delta_t < 0.025), ``distance``, ``initial_distance``.

    ## Arguments
    ``image_size`` (S), ``render_mode`` (``"rgb_array"`` or None), ``render_size`` (the
    offscreen render's size before the resize to S; default the task's), ``reward_type`` (``"dense"`` or ``"sparse"``).
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 80}
    mw_env_name = "push-v3"
    # Meta-World push rand_vec: puck (x, y, z), goal (x, y, z)
    task_vector = (0.0, 0.62, 0.02, 0.06, 0.80, 0.02)
    hand_init = (0.0, 0.50, 0.07)
    action_repeat = 1
    action_dim = 2
    gripper_command = 1.0  # closed fingers push like one paddle
    camera = CameraSpec(lookat=(0.0, 0.66, 0.0), distance=0.65, azimuth=-90.0, elevation=-52.0)
    goal_size = SUCCESS_DISTANCE  # the marker's radius is the sparse-success radius
    # Meta-World's v2 push reward raises (negative caging margin) with the hand starting
    # at puck height; the raw backend uses its v1 reward instead.
    raw_reward_function_version = "v1"

    def __init__(self, image_size: int = 64, render_mode: str | None = None,
                 reward_type: str = "dense", render_size: int | None = None):
        if reward_type not in ("dense", "sparse"):
            raise ValueError(f"reward_type must be 'dense' or 'sparse', got {reward_type!r}")
        self.reward_type = reward_type
        self._initial_distance = 1.0
        super().__init__(image_size=image_size, render_mode=render_mode, render_size=render_size)

    def _mw_action(self, action: np.ndarray) -> np.ndarray:
        return np.array([action[0], action[1], 0.0, self.gripper_command])

    def _distance(self) -> float:
        puck = self._mw._get_pos_objects()
        return float(np.linalg.norm(puck[:2] - self._mw._target_pos[:2]))

    def _on_reset(self) -> None:
        self._initial_distance = self._distance()

    def _reward_and_info(self) -> tuple[float, dict[str, Any]]:
        distance = self._distance()
        success = distance < SUCCESS_DISTANCE
        if self.reward_type == "dense":
            reward = 1.0 - distance / self._initial_distance  # Eq. 34
        else:
            reward = float(success)
        return reward, {"success": bool(success), "distance": distance,
                        "initial_distance": self._initial_distance}

    def privileged_state(self) -> dict[str, Any]:
        """Base keys (``hand``, ``mocap``, ``gripper``, ``object`` = puck, ``goal``, ...)
        plus ``distance`` (puck-goal x-y distance) and ``initial_distance`` (delta_1)."""
        state = super().privileged_state()
        state["distance"] = self._distance()
        state["initial_distance"] = self._initial_distance
        return state
