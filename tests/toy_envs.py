"""Tiny pixel tasks that an agent can learn in a minute or two on CPU (learning tests).

``TwoGoalCorridor`` is the package's ``thick/Corridor`` env (``envs/corridor.py``) at 32x32
pixels, the image size of the ``cpu-small`` preset, so the tests need no resizing wrapper.
"""
from thick_envs.corridor import TwoGoalCorridorEnv


class TwoGoalCorridor(TwoGoalCorridorEnv):
    def __init__(self, length: int = 5, max_steps: int = 8, image_size: int = 32, render_mode=None):
        super().__init__(length=length, max_steps=max_steps, image_size=image_size, render_mode=render_mode)
