"""Stable-Baselines3 adapters: ``ThickPolicy`` (an SB3 ``BasePolicy``)."""
from thick_agents.sb3.policy import ThickPolicy

__all__ = ["ThickPolicy"]
