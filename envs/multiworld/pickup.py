"""PickUp (Suppl. E.2): lift the block to a goal in the air; actions y, z and gripper.

Built on Meta-World's ``pick-place-v3``. The hand's x is held fixed (the block and the
goal share its x), the 3-D action is (dy, dz, gripper) and the gripper command is
binarised, ``+1`` (close) if ``action[2] > 0`` else ``-1`` (open), to prevent accidental
drops. Action repeat 2. The goal is drawn as a yellow sphere.

Reward (Eq. 34): ``r_t = 1 - delta_t / delta_1``, delta_t the block-goal distance in
the y-z plane, delta_1 the distance at the start of the episode. ``info``: ``distance``,
``success`` (delta_t < ``SUCCESS_DISTANCE``), ``initial_distance``.
"""
from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from ..multiworld.base import CameraSpec, SawyerMultiworldEnv

SUCCESS_DISTANCE = 0.05


def binarize_gripper(command: float) -> float:
    """``+1`` (close) for a positive command, ``-1`` (open) otherwise."""
    return 1.0 if command > 0 else -1.0


class SawyerPickUpEnv(SawyerMultiworldEnv):
    """## Description
    Sawyer lifts a block to a goal in the air (Suppl. E.2), on Meta-World's
    ``pick-place-v3``; the hand's x is fixed, action repeat 2, the goal drawn as a sphere.

    ## Action Space
    ``Box(-1, 1, (3,), float32)``: (dy, dz, gripper); the gripper command is binarised
    (close if > 0, else open).

    ## Observation Space
    ``Box(0, 255, (S, S, 3), uint8)``: the camera image, S = ``image_size`` (default 64).

    ## Rewards
    Eq. 34: ``1 - delta_t / delta_1``, delta_t the block-goal distance in the y-z plane.

    ## Starting State
    Fixed: the block on the table below the hand; the goal above and beyond it.

    ## Episode End
    Never terminates; truncated after 50 steps. ``info``: ``success`` = ``is_success``
    (delta_t < 0.05), ``distance``, ``initial_distance``.

    ## Arguments
    ``image_size`` (S), ``render_mode`` (``"rgb_array"`` or None), ``render_size`` (the
    offscreen render's size before the resize to S; default the task's).
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 40}
    mw_env_name = "pick-place-v3"
    # Meta-World pick-place rand_vec: block (x, y, z), goal (x, y, z); same x as the hand
    task_vector = (0.0, 0.6, 0.02, 0.0, 0.78, 0.16)
    hand_init = (0.0, 0.6, 0.2)
    action_repeat = 2
    action_dim = 3
    camera = CameraSpec(lookat=(0.0, 0.69, 0.1), distance=0.8, azimuth=180.0, elevation=-25.0)

    def __init__(self, image_size: int = 64, render_mode: str | None = None,
                 render_size: int | None = None):
        self._initial_distance = 1.0
        super().__init__(image_size=image_size, render_mode=render_mode, render_size=render_size)

    def _mw_action(self, action: np.ndarray) -> np.ndarray:
        return np.array([0.0, action[0], action[1], binarize_gripper(float(action[2]))])

    def _distance(self) -> float:
        block = self._mw._get_pos_objects()
        return float(np.linalg.norm(block[1:] - self._mw._target_pos[1:]))

    def _on_reset(self) -> None:
        self._initial_distance = self._distance()

    def _reward_and_info(self) -> tuple[float, dict[str, Any]]:
        distance = self._distance()
        reward = 1.0 - distance / self._initial_distance  # Eq. 34
        return reward, {"success": bool(distance < SUCCESS_DISTANCE), "distance": distance,
                        "initial_distance": self._initial_distance}

    def privileged_state(self) -> dict[str, Any]:
        """Base keys (``object`` = block) plus ``distance`` (y-z block-goal distance) and
        ``initial_distance`` (delta_1)."""
        state = super().privileged_state()
        state["distance"] = self._distance()
        state["initial_distance"] = self._initial_distance
        return state
