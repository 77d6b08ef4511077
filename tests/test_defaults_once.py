"""Each default is declared once, in ``thick_agents/config.py``.

The world-model, behaviour and planner components are built from their config sections; a
parameter that mirrors a config field has no default, the field's, or None (the component then
reads the field's default, as ``ActorCritic(max_delta=None)`` does). Below, every such
component lists the parameters whose names differ from their fields; a parameter named like a
field mirrors it. A default that differs from its field fails, naming both.
"""
from __future__ import annotations

import inspect

import pytest
import torch

from thick_agents.behavior import actor_critic, director, disagreement
from thick_agents.config import FIELD_SECTION, WorldModelConfig, ThickConfig, load_preset, section_kwargs
from thick_agents.nn import conv, distributions
from thick_agents.planning import cem, mcts, mpc, objectives
from thick_agents.world_model import crssm, gatel0rd, heads, high_level, segmentation
from thick_agents.world_model.thick_world_model import ThickWorldModel

# component -> {parameter: the config field it mirrors}, where the names differ; a parameter
# named like a field mirrors that field
COMPONENTS = {
    crssm.CRSSM: {},
    crssm.CRSSM.from_config: {},
    gatel0rd.GateL0RDCell: {"layers": "gate_layers", "units": "hidden_dim", "noise_always": "gate_noise_always"},
    gatel0rd.AdaptiveSparsity: {"target": "target_change_rate", "init": "sparsity_init", "lr": "sparsity_lr",
                                 "kp": "sparsity_kp", "ema": "sparsity_ema"},
    high_level.HighLevel: {},
    high_level.HighLevel.loss: {"gamma": "discount", "kl_balance": "hl_kl_balance"},
    heads.Heads: {"depth": "cnn_depth", "layers": "head_layers", "units": "head_units"},
    conv.ConvEncoder: {"depth": "cnn_depth"},
    conv.ConvDecoder: {"depth": "cnn_depth"},
    segmentation.segment: {"gamma": "discount"},
    distributions.balanced_kl: {"balance": "kl_balance"},
    actor_critic.Actor: {"layers": "actor_layers", "units": "actor_units", "min_std": "actor_min_std",
                         "init_std": "actor_init_std"},
    actor_critic.ActorCritic: {"max_delta": "seq_len"},
    director.GoalAutoencoder: {"layers": "goal_vae_layers", "units": "goal_vae_units",
                               "lr": "goal_vae_lr", "kl_target": "goal_kl_target"},
    disagreement.EnsembleMLP: {"members": "disag_models", "layers": "disag_layers", "units": "disag_units"},
    disagreement.disagreement: {"stat": "disag_stat"},
    cem.cem_plan: {"horizon": "cem_horizon", "candidates": "cem_candidates", "top_k": "cem_top_k",
                   "iterations": "cem_iterations"},
    mcts.mcts_search: {"simulations": "mcts_simulations", "discount": "mcts_discount"},
    mcts.mcts_search_many: {"simulations": "mcts_simulations", "discount": "mcts_discount"},
    mcts.edge_reward_discount: {"gamma": "mcts_discount"},
    mcts.abstract_return: {"gamma": "mcts_discount"},
    objectives.subgoal_return: {"kappa": "long_horizon_scale"},
    mpc.imagined_returns: {"similarity": "subgoal_similarity", "continuation": "cem_continuation"},
    mpc.FlatMPC: mpc.FlatMPC.CONFIG_FIELDS,
    mpc.SubgoalMPC: mpc.SubgoalMPC.CONFIG_FIELDS,
}
DEFAULTS = ThickConfig()


def mirrored(component) -> dict[str, str]:
    """Parameter -> the config field it mirrors."""
    names = COMPONENTS[component]
    return {p: names.get(p, p) for p in inspect.signature(component).parameters if p in names or p in FIELD_SECTION}


@pytest.mark.parametrize("component", list(COMPONENTS), ids=lambda c: c.__qualname__)
def test_no_default_differs_from_its_config_field(component):
    params = inspect.signature(component).parameters
    unknown = {p: f for p, f in COMPONENTS[component].items() if p not in params or f not in FIELD_SECTION}
    assert not unknown, f"{component.__qualname__}: the map names what is not there: {unknown}"
    drifted = {p: (params[p].default, getattr(DEFAULTS, f)) for p, f in mirrored(component).items()
               if params[p].default not in (inspect.Parameter.empty, None) and params[p].default != getattr(DEFAULTS, f)}
    assert not drifted, (f"{component.__qualname__}: defaults that differ from config.py's (parameter: "
                         f"(its default, the field's)): {drifted}")


def test_the_config_builds_the_world_model_from_its_sections():
    """Every field a C-RSSM, GateL0RD cell or high level takes reaches it, whatever its value:
    a config with each of them off its default builds exactly those modules."""
    cfg = load_preset("cpu-small", context_dim=5, deter_dim=24, stoch_categoricals=3, stoch_classes=4, hidden_dim=20,
                      gate_noise=0.3, gate_layers=1, gate_input="raw", coarse_prior_layers=0, gate_noise_always=False,
                      gate_grad="surrogate", hl_actions=4, hl_ap_layers=1, hl_ap_units=6, hl_f_layers=2,
                      hl_f_units=7, hl_head_layers=0, hl_state_head_layers=2, hl_post_target="z_before",
                      hl_state_loss="posterior_kl", hl_time_dist="unit_mse", hl_loss_mean="valid_rows",
                      hl_reward_start=0, cnn_depth=4)
    wm = ThickWorldModel(cfg, action_dim=3)
    rssm, cell, hl = wm.rssm, wm.rssm.cell, wm.high_level
    assert (rssm.C, rssm.H, rssm.n_cat, rssm.n_cls, rssm.gate_input) == (5, 24, 3, 4, "raw")
    assert rssm.coarse_trunk is None and rssm.gru.hidden_size == 24
    assert (cell.gate_noise, cell.noise_always, cell.activation) == (0.3, False, gatel0rd.retanh_surrogate)
    assert [m.out_features for m in cell.gate.net if isinstance(m, torch.nn.Linear)] == [20, 5]   # 1 x hidden_dim
    assert (hl.n_actions, hl.a_out.in_features, hl.prior_net.net[0].out_features) == (4, 7, 6)
    assert sum(isinstance(m, torch.nn.Linear) for m in hl.trunk.net) == 2
    assert sum(isinstance(m, torch.nn.Linear) for m in hl.z_out.net) == 3 and hl.dt_out.out_features == 1
    assert (hl.post_target, hl.state_loss, hl.time_dist, hl.loss_mean, hl.reward_start) == (
        "z_before", "posterior_kl", "unit_mse", "valid_rows", 0)


def test_section_kwargs_takes_the_fields_named_like_parameters():
    wmc = WorldModelConfig(deter_dim=8)
    kwargs = section_kwargs(crssm.CRSSM, wmc)
    keyword_only = [p.name for p in inspect.signature(crssm.CRSSM).parameters.values()
                    if p.kind is inspect.Parameter.KEYWORD_ONLY and p.name != "noise_free_changes"]
    assert sorted(kwargs) == sorted(keyword_only) and kwargs["deter_dim"] == 8
