"""Behaviour learning in imagination: DreamerV2 actor-critic and THICK Dreamer (Eqs. 19-21, 33)."""
from thick_agents.behavior.actor_critic import ActorCritic, BehaviorConfig
from thick_agents.behavior.returns import lambda_return, long_horizon_value, mix_values

__all__ = ["ActorCritic", "BehaviorConfig", "lambda_return", "long_horizon_value", "mix_values"]
