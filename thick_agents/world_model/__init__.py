"""THICK world model: C-RSSM low level (GateL0RD contexts) and the high level."""
from thick_agents.world_model.abstract import abstract_predict, abstract_rollout, abstract_step_all
from thick_agents.world_model.crssm import CRSSM, last_state
from thick_agents.world_model.gatel0rd import GateL0RDCell, context_changed, sparsity_loss
from thick_agents.world_model.high_level import HighLevel
from thick_agents.world_model.segmentation import Segments, segment
from thick_agents.world_model.thick_world_model import ThickWorldModel

__all__ = ["CRSSM", "GateL0RDCell", "HighLevel", "Segments", "ThickWorldModel", "abstract_predict",
           "abstract_rollout", "abstract_step_all", "context_changed", "last_state", "segment",
           "sparsity_loss"]
