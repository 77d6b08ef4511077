"""Door (Suppl. E.2): open the door; 3-D actions move the hand in x/y/z, gripper fixed.

Built on Meta-World's ``door-open-v3`` (door at a fixed place; Meta-World's Sawyer has a
two-finger gripper, held closed, where Multiworld's had a hook). Action repeat 2: one
agent step = 2 Meta-World steps.

Reward: the door joint's opening angle in radians (``-qpos`` of Meta-World's
``doorjoint``; 0 = closed, 2 = the joint limit). ``info``: ``door_angle`` (= the reward),
``success`` (angle >= ``SUCCESS_ANGLE``).
"""
from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from ..multiworld.base import CameraSpec, SawyerMultiworldEnv

SUCCESS_ANGLE = 1.0  # radians (~57 degrees): wide open for the hand to pass


class SawyerDoorEnv(SawyerMultiworldEnv):
    """## Description
    Sawyer opens a door (Suppl. E.2), on Meta-World's ``door-open-v3``; gripper held closed,
    action repeat 2 (one agent step = 2 Meta-World steps).

    ## Action Space
    ``Box(-1, 1, (3,), float32)``: (dx, dy, dz) of the hand per step.

    ## Observation Space
    ``Box(0, 255, (S, S, 3), uint8)``: the camera image, S = ``image_size`` (default 64).

    ## Rewards
    The door's opening angle in radians (0 closed, 2 at the joint limit).

    ## Starting State
    Fixed: door closed, hand in front of it.

    ## Episode End
    Never terminates; truncated after 50 steps. ``info``: ``door_angle``, ``success`` =
    ``is_success`` (angle >= 1 rad).

    ## Arguments
    ``image_size`` (S), ``render_mode`` (``"rgb_array"`` or None), ``render_size`` (the
    offscreen render's size before the resize to S; default the task's).
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 40}
    mw_env_name = "door-open-v3"
    task_vector = (0.0, 0.85, 0.15)  # door body position
    hand_init = (0.0, 0.6, 0.2)
    action_repeat = 2
    action_dim = 3
    gripper_command = 1.0
    camera = CameraSpec(lookat=(0.0, 0.68, 0.1), distance=1.0, azimuth=160.0, elevation=-55.0)
    show_goal = False  # the goal is "door wide open", not a place

    def _mw_action(self, action: np.ndarray) -> np.ndarray:
        return np.array([action[0], action[1], action[2], self.gripper_command])

    def door_angle(self) -> float:
        """Opening angle of the door in radians (0 closed, 2 fully open)."""
        return float(-self._mw.data.qpos[self._mw.door_qpos_adr]) + 0.0  # + 0.0: no -0.0

    def _reward_and_info(self) -> tuple[float, dict[str, Any]]:
        angle = self.door_angle()
        return angle, {"success": bool(angle >= SUCCESS_ANGLE), "door_angle": angle}

    def privileged_state(self) -> dict[str, Any]:
        """Base keys (``object`` = the handle) plus ``door_angle`` (radians)."""
        state = super().privileged_state()
        state["door_angle"] = self.door_angle()
        return state
