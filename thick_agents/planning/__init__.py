"""Planners of THICK PlaNet: CEM on the low level (Eq. 23-24), MCTS on the high level (Eq. 22).

Model-agnostic: the planners take callables (``evaluate`` for CEM, ``expand`` for MCTS), so
any world model that can score action sequences / predict abstract outcomes plugs in.
"""
from thick_agents.planning.cem import cem_plan, shift_plan
from thick_agents.planning.mcts import (Expansion, abstract_return, edge_reward_discount, index_state, mcts_search,
                                        mcts_search_many)
from thick_agents.planning.objectives import logit_cosine_similarity, subgoal_return

__all__ = ["cem_plan", "shift_plan", "Expansion", "abstract_return", "edge_reward_discount", "index_state",
           "mcts_search", "mcts_search_many", "logit_cosine_similarity", "subgoal_return"]
