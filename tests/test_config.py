"""The nested config: sections per component, presets as overlays, flat and dotted keys."""
from __future__ import annotations

import copy
import pickle
from dataclasses import MISSING, fields

import pytest
import yaml

from thick_agents.config import (FIELD_SECTION, PRESET_DIR, SECTIONS, BehaviorConfig, ThickConfig, available_presets,
                                 config_from_saved, field_docs, load_preset, parse_overrides, preset_overlay)


def test_every_field_has_a_default_and_a_one_line_doc_in_one_section():
    docs = field_docs()
    assert set(docs) == {"data", "world_model", "high_level", "optim", "behavior", "planner", "loop",
                         "plan2explore", "director"}
    for section, cls in SECTIONS.items():
        for f in fields(cls):
            assert docs[section][f.name].strip() and "\n" not in docs[section][f.name], f.name
            assert f.default is not MISSING, f.name
    assert len(FIELD_SECTION) == sum(len(fields(c)) for c in SECTIONS.values())   # names unique across sections


@pytest.mark.parametrize("preset", ["minihack", "pinpad", "multiworld", "cpu-small"])
def test_presets_are_overlays_of_what_differs_from_the_defaults(preset):
    overlay = preset_overlay(preset)
    default = ThickConfig()
    assert overlay, preset
    for section, values in overlay.items():
        for key, value in values.items():
            assert getattr(getattr(default, section), key) != value, f"{preset}: {section}.{key} restates the default"
    # the YAML file is nested by section (no flat keys in the shipped presets)
    raw = yaml.safe_load((PRESET_DIR / f"{preset}.yaml").read_text())
    assert set(raw) <= set(SECTIONS)


def test_presets_resolve_to_their_table1_columns():
    mh, vpp, mw = load_preset("minihack"), load_preset("pinpad"), load_preset("multiworld")
    assert (mh.world_model.sparsity_scale, vpp.world_model.sparsity_scale, mw.world_model.sparsity_scale) == (10, 1, 25)
    assert (mh.high_level.hl_actions, vpp.high_level.hl_actions, mw.high_level.hl_actions) == (3, 5, 5)
    assert (mh.high_level.use_terminations, vpp.high_level.use_terminations) == (True, False)
    assert (mh.data.prioritize_ends, vpp.world_model.predict_discount) == (True, False)
    assert mh.world_model.deter_dim == 256 and load_preset("cpu-small").world_model.deter_dim == 128
    assert load_preset("cpu-small").name == "cpu-small" and available_presets() == sorted(
        ["cpu-small", "minihack", "multiworld", "pinpad"])


def test_flat_dotted_and_nested_keys_name_the_same_field():
    flat = load_preset("cpu-small", deter_dim=64, actor_lr=1e-3)
    dotted = load_preset("cpu-small", **{"world_model.deter_dim": 64, "behavior.actor_lr": 1e-3})
    nested = ThickConfig(**{**load_preset("cpu-small").to_dict(), "world_model": {
        **load_preset("cpu-small").world_model.to_dict(), "deter_dim": 64}}).replace(behavior={"actor_lr": 1e-3})
    assert flat == dotted == nested
    assert flat.world_model.deter_dim == flat.deter_dim == 64           # section read and flat read
    # a flat write goes to the section (and is validated there)
    cfg = load_preset("cpu-small")
    cfg.deter_dim = 32
    assert cfg.world_model.deter_dim == 32 and "deter_dim" not in vars(cfg)
    with pytest.raises(ValueError, match="deter_dim"):
        cfg.deter_dim = 0
    with pytest.raises(AttributeError, match="did you mean"):
        cfg.deter_dims = 3


def test_validation_runs_on_construction_replace_and_sections():
    with pytest.raises(ValueError, match="kl_balance must lie in"):
        ThickConfig(kl_balance=1.5)
    with pytest.raises(ValueError, match="lr must be > 0"):
        load_preset("cpu-small").replace(lr=0.0)
    with pytest.raises(TypeError, match="batch_size must be an integer"):
        ThickConfig(data={"batch_size": "big"})
    with pytest.raises(ValueError, match="actor_grad must be one of"):
        BehaviorConfig(actor_grad="sideways")
    with pytest.raises(ValueError, match="multiple of skill_duration"):
        ThickConfig(director_horizon=12)
    assert ThickConfig(batch_size=8.0).data.batch_size == 8 and isinstance(ThickConfig(lr=1).lr, float)


def test_unknown_keys_name_the_closest_valid_ones():
    with pytest.raises(TypeError, match=r"did you mean .*actor_ent"):
        load_preset("cpu-small", actor_entropy=1e-3)
    with pytest.raises(TypeError, match=r"did you mean .*world_model\.kl_scale"):
        parse_overrides(["world_model.kl_scales=1"])
    with pytest.raises(TypeError, match="planner.deter_dim"):       # a field of another section
        ThickConfig(**{"planner.deter_dim": 3})
    with pytest.raises(KeyError, match="available presets"):
        load_preset("huge")
    assert parse_overrides(["behavior.imag_horizon=5", "lr=1e-3"]) == {"behavior.imag_horizon": 5, "lr": 1e-3}


def test_saved_configs_load_flat_old_and_nested_new():
    cfg = load_preset("pinpad", deter_dim=64)
    assert config_from_saved(cfg.to_dict()) == cfg == config_from_saved(cfg.to_flat_dict())
    # a flat file from before a field existed gets the value that reproduces it, not today's default
    old = {k: v for k, v in cfg.to_flat_dict().items() if k not in ("gate_input", "long_critic_input")}
    restored = config_from_saved({**old, "hl_action_loss": "nll"})
    assert (restored.world_model.gate_input, restored.behavior.long_critic_input) == ("raw", "precise")
    assert restored.world_model.deter_dim == 64
    assert copy.deepcopy(cfg) == cfg == pickle.loads(pickle.dumps(cfg))


def test_config_show_prints_the_resolved_nested_config_and_docs(capsys):
    from thick_agents.cli import main

    assert main(["config", "show", "pinpad", "--set", "world_model.deter_dim=64"]) == 0
    shown = yaml.safe_load(capsys.readouterr().out)
    assert shown == load_preset("pinpad", deter_dim=64).to_dict()
    assert main(["config", "show", "minihack", "--docs"]) == 0
    out = capsys.readouterr().out
    assert "deter_dim: 256" in out and "# dim h_t, the GRU state" in out and "world_model:" in out
