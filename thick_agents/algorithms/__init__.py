from thick_agents.algorithms.base import WorldModelAgent
from thick_agents.algorithms.dreamer import DreamerV2, ThickDreamer
from thick_agents.algorithms.planet import PlaNet, PlanningAgent, ThickPlaNet

__all__ = ["WorldModelAgent", "DreamerV2", "ThickDreamer", "PlanningAgent", "PlaNet", "ThickPlaNet"]
