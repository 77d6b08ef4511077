"""Data: the sequence replay (``replay``), env-step collection (``collect``) and offline
datasets (``datasets``, ``thick collect``). Data flows one way: env -> collect -> replay ->
world model."""
from thick_agents.data.replay import SequenceReplay, load_episode

__all__ = ["SequenceReplay", "load_episode"]
