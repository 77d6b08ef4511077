from thick_agents.algorithms.base import WorldModelAgent
from thick_agents.algorithms.dreamer import DreamerV2, ThickDreamer

__all__ = ["WorldModelAgent", "DreamerV2", "ThickDreamer"]
