"""Hyper-parameter presets (Table 1 + DreamerV2 defaults) as one flat dataclass.

Presets are YAML files in ``thick_agents/presets/``; ``load_preset(name, **overrides)``
reads one and overrides any field by keyword::

    cfg = load_preset("cpu-small", sparsity_scale=5.0)

An unknown preset or field raises a ``KeyError``/``TypeError`` that lists the valid ones.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import yaml

PRESET_DIR = Path(__file__).with_name("presets")


@dataclass
class ThickConfig:
    """All hyper-parameters of the THICK world model (and of the behaviour parts, for later)."""

    name: str = "custom"
    # --- data ------------------------------------------------------------------------
    image_size: int = 64
    batch_size: int = 16
    seq_len: int = 50
    prioritize_ends: bool = False
    # --- low level: C-RSSM ------------------------------------------------------------
    use_context: bool = True          # False: flat DreamerV2 RSSM (no c, no coarse heads)
    context_dim: int = 16             # dim c_t
    deter_dim: int = 256              # dim h_t
    stoch_categoricals: int = 32      # z_t: n_cat x n_cls
    stoch_classes: int = 32
    hidden_dim: int = 256             # RSSM MLP features per layer
    gate_noise: float = 0.1           # std of the Gaussian before ReTanh
    gate_noise_always: bool = True    # noise in training, imagination and acting (release:
                                      # ctxt_always_sample); False: only while training
    gate_layers: int = 0              # hidden layers inside g^p and g^g (0 = one linear layer)
    gate_input: str = "embedding"     # cell input: "embedding" shared with the GRU (release) or "raw" [a, z]
    gate_grad: str = "exact"          # "exact" ReTanh gradient (paper) or "surrogate": shut gates get
                                      # tanh's gradient and can reopen (beyond the paper)
    coarse_prior_layers: int = 3      # p^c depth: release 3 x hidden -> deter, skip z_{t-1}; 0: 1 x hidden
    cnn_depth: int = 48
    head_layers: int = 4              # reward / discount heads (DreamerV2: 4 x 400)
    head_units: int = 400
    predict_discount: bool = True     # discount head (only where episodes terminate)
    sparsity_scale: float | str = 10.0  # beta^sparse, or "auto": set online by target_change_rate
    sparsity_convention: str = "release"  # "release": (beta + 1) / C per unit-step (the authors' mean
                                      # over units, counted twice); "eq30": beta per unit-step (Eq. 30)
    target_change_rate: float = 0.1   # sparsity_scale auto: fraction of steps with a context change
    sparsity_lr: float = 0.003        # sparsity_scale auto: step size on log beta per update
    sparsity_init: float = 1.0        # sparsity_scale auto: beta+ and beta- at the start (beta = beta+ - beta- = 0)
    pred_scale: float = 1.0           # beta^pred
    kl_scale: float = 1.0             # beta^KL
    kl_balance: float = 0.8           # beta^bal
    kl_free: float = 0.0              # DreamerV2 free nats (free_avg)
    image_scale: float = 1.0          # per-head scales inside L^pred (DreamerV2 loss_scales)
    reward_scale: float = 1.0
    discount_scale: float = 1.0
    lr: float = 1e-4
    adam_eps: float = 1e-5
    weight_decay: float = 1e-6
    decoupled_weight_decay: bool = True  # release: every weight x (1 - wd) per step; False: AdamW's lr * wd
    reward_transform: str = "tanh"    # targets of the reward heads: "tanh" (release clip_rewards) or "identity"
    grad_clip: float = 100.0
    # --- high level ---------------------------------------------------------------
    hl_actions: int = 5               # number of one-hot high-level actions A_t
    hl_ap_layers: int = 3             # Q_theta & P_theta layers x features
    hl_ap_units: int = 200
    hl_f_layers: int = 5              # F_theta layers x features
    hl_f_units: int = 1024
    use_terminations: bool = False    # d_t in the segmentation (Eq. 10)
    alpha_action: float = 1.0
    alpha_state: float = 1.0
    alpha_time: float = 1.0
    alpha_reward: float = 1.0
    alpha_kl: float = 1.0
    hl_kl_balance: float = 0.8        # alpha^bal
    hl_lr: float = 1e-4
    discount: float = 0.99            # gamma
    # --- behaviour (used by THICK Dreamer / THICK PlaNet) --------------------------------
    imag_horizon: int = 15
    value_balance: float = 0.9        # psi
    lambda_: float = 0.95
    lh_critic_layers: int = 4
    lh_critic_units: int = 400
    lh_critic_lr: float = 2e-4
    actor_lr: float = 8e-5            # DreamerV2 defaults (configs.yaml) where Table 1 is silent
    critic_lr: float = 2e-4
    actor_layers: int = 4             # actor and critic v_xi: 4 x 400 ELU MLPs
    actor_units: int = 400
    critic_layers: int = 4
    critic_units: int = 400
    actor_dist: str = "auto"          # onehot (discrete) / trunc_normal (continuous)
    actor_min_std: float = 0.1
    actor_ent: float = 2e-3           # entropy scale
    actor_grad: str = "auto"          # reinforce (discrete) / dynamics backprop (continuous)
    actor_grad_mix: float = 0.1
    actor_target: str = "lambda"      # the actor maximises V^lambda (as the authors' code)
    slow_target_update: int = 100     # slow critics copied every 100 updates
    slow_target_fraction: float = 1.0
    abstract_sample: bool = True      # Alg. 1 samples (False: modes)
    long_critic_input: str = "coarse_prior"  # v_chi trained on [c, z^c ~ p^c] (release; the paper is silent),
                                      # the input it is evaluated on in Eq. 19; "precise": [c, z]
    # --- agent loop (Alg. 3) ---------------------------------------------------------
    train_every: int = 5              # env steps between updates (Suppl. B: 5 for all agents)
    train_steps: int = 1              # updates each time
    prefill: int = 5000               # random-policy env steps before the first update
    replay_capacity: int = 2_000_000  # env steps kept
    cem_horizon: int = 12             # PlaNet's CEM (Table 1 / Hafner et al. 2019)
    cem_candidates: int = 1000
    cem_top_k: int = 100
    cem_iterations: int = 10
    cem_continuation: bool = False    # weight imagined rewards by the predicted P(no termination so far)
    replan_inhibit: int = 3           # I: steps without high-level replanning after a new subgoal
    expl_noise: float = 0.3           # PlaNet's exploration while learning online: Gaussian std
                                      # (continuous) / random-action probability (discrete)
    long_horizon_scale: float = 0.025  # kappa
    subgoal_similarity: str = "probs"  # Eq. 24's sim: "probs" per-categorical cosine of probabilities,
                                      # averaged (release); "log_probs" cosine of flattened log-softmax
    mcts_simulations: int = 100
    mcts_discount: float = 0.997
    # --- Plan2Explore (DreamerV2's expl.py / configs.yaml defaults) ------------------------
    disag_models: int = 10            # ensemble of one-step predictors; their disagreement is the reward
    disag_target: str = "stoch"       # what they predict: z_{t+1} ("stoch"), h_{t+1} ("deter"), s_{t+1} ("feat")
    disag_layers: int = 4             # each an ELU MLP (DreamerV2 expl_head: 4 x 400, MSE)
    disag_units: int = 400
    disag_lr: float = 3e-4            # DreamerV2 expl_opt (Adam, eps 1e-5, clip 100, wd 1e-6)
    disag_action_cond: bool = True    # the predictors read [s_t, a_t] (False: s_t only)
    disag_offset: int = 1             # predict the target this many steps ahead
    disag_log: bool = False           # reward log(disagreement)
    disag_stat: str = "std"           # across members: "std" (DreamerV2's code) or "var" (Sekar et al. 2020)
    expl_intr_scale: float = 1.0      # reward = intr_scale * disagreement + extr_scale * reward head
    expl_extr_scale: float = 0.0
    # --- Director (Hafner et al. 2022; danijar/director configs.yaml, keys named per line) ---
    skill_duration: int = 8           # K: a new manager goal every K steps (env_/train_skill_duration)
    skill_categoricals: int = 8       # the manager's skill code: 8 categoricals ... (skill_shape [8, 8])
    skill_classes: int = 8            # ... of 8 classes
    director_horizon: int = 16        # imagination horizon of manager + worker (imag_horizon), a multiple of K
    manager_extr_weight: float = 1.0  # manager_rews.extr
    manager_expl_weight: float = 0.1  # manager_rews.expl (the goal autoencoder's reconstruction error)
    goal_vae_layers: int = 4          # goal encoder / decoder MLPs (goal_encoder, goal_decoder: 4 x 512)
    goal_vae_units: int = 512
    goal_vae_lr: float = 1e-4         # encdec_opt.lr
    goal_kl_target: float = 10.0      # encdec_kl: the KL scale adapts (x or / 1.1 per update, in [1e-5, 1]) to this KL

    def __post_init__(self) -> None:
        _validate(self)

    @property
    def adaptive_sparsity(self) -> bool:
        """True when beta^sparse is set online (``sparsity_scale: auto``)."""
        return self.sparsity_scale == "auto"

    def replace(self, **overrides: Any) -> "ThickConfig":
        """A copy with some fields changed (unknown names raise TypeError)."""
        _check_keys(overrides, "override")
        return dataclasses.replace(self, **overrides)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


_CHOICES = {"image_size": (32, 64), "gate_input": ("embedding", "raw"),
            "gate_grad": ("exact", "surrogate"), "sparsity_convention": ("release", "eq30"),
            "reward_transform": ("tanh", "identity"), "subgoal_similarity": ("probs", "log_probs"),
            "disag_target": ("stoch", "deter", "feat"), "disag_stat": ("std", "var"),
            "long_critic_input": ("coarse_prior", "precise")}


_TYPES = {"int": (int,), "float": (float, int), "bool": (bool,), "str": (str,), "float | str": (float, int, str)}
_TYPE_WORDS = {"int": "an integer", "float": "a number", "bool": "true or false", "str": "a string",
               "float | str": "a number or a string"}
# Integer fields that count something and so must be >= 1; the other integers must be >= 0.
_COUNTS = ("image_size", "batch_size", "seq_len", "context_dim", "deter_dim", "stoch_categoricals", "stoch_classes",
           "hidden_dim", "cnn_depth", "head_units", "hl_actions", "hl_ap_units", "hl_f_units", "imag_horizon",
           "lh_critic_units", "actor_units", "critic_units", "slow_target_update", "train_every", "train_steps",
           "replay_capacity", "cem_horizon", "cem_candidates", "cem_top_k", "cem_iterations", "mcts_simulations",
           "disag_models", "disag_units", "disag_offset",
           "skill_duration", "skill_categoricals", "skill_classes", "director_horizon", "goal_vae_units")
_UNIT_INTERVAL = ("kl_balance", "hl_kl_balance", "value_balance", "lambda_", "discount", "mcts_discount",
                  "slow_target_fraction", "actor_grad_mix", "expl_noise")


def _check_types(cfg: "ThickConfig") -> None:
    """Each field holds its annotated type (integral floats such as 1e3 become ints, ints
    become floats); a wrong type or range names the field, what it expects and the value."""
    for f in fields(cfg):
        value, kind = getattr(cfg, f.name), str(f.type)
        allowed = _TYPES.get(kind)
        if allowed is None:
            continue
        if kind == "int" and isinstance(value, float) and value.is_integer():
            value = int(value)
        ok = isinstance(value, allowed) and (kind == "bool" or not isinstance(value, bool))
        if not ok:
            raise TypeError(f"{f.name} must be {_TYPE_WORDS[kind]}, got {value!r} ({type(value).__name__})")
        if kind == "float" and isinstance(value, int):
            value = float(value)
        setattr(cfg, f.name, value)
        if kind == "int" and value < (1 if f.name in _COUNTS else 0):
            raise ValueError(f"{f.name} must be {'at least 1' if f.name in _COUNTS else '>= 0'}, got {value}")
        if kind == "float":
            if f.name in _UNIT_INTERVAL and not 0.0 <= value <= 1.0:
                raise ValueError(f"{f.name} must lie in [0, 1], got {value}")
            if (f.name == "lr" or f.name.endswith("_lr")) and f.name != "sparsity_lr" and value <= 0:
                raise ValueError(f"{f.name} must be > 0, got {value}")
            if value < 0 or value != value:
                raise ValueError(f"{f.name} must be a number >= 0, got {value}")


def _validate(cfg: "ThickConfig") -> None:
    _check_types(cfg)
    for key, choices in _CHOICES.items():
        if getattr(cfg, key) not in choices:
            raise ValueError(f"{key} must be one of {choices}, got {getattr(cfg, key)!r}")
    beta = cfg.sparsity_scale
    if not (beta == "auto" or (isinstance(beta, (int, float)) and not isinstance(beta, bool) and beta >= 0)):
        raise ValueError(f"sparsity_scale must be a number >= 0 or 'auto', got {beta!r}")
    if not 0.0 < cfg.target_change_rate < 1.0:
        raise ValueError(f"target_change_rate must lie in (0, 1), got {cfg.target_change_rate!r}")
    if cfg.sparsity_init <= 0 or cfg.sparsity_lr < 0:
        raise ValueError("sparsity_init must be > 0 and sparsity_lr >= 0")
    if cfg.coarse_prior_layers < 0:
        raise ValueError(f"coarse_prior_layers must be >= 0, got {cfg.coarse_prior_layers}")
    if cfg.director_horizon % cfg.skill_duration:
        raise ValueError(f"director_horizon ({cfg.director_horizon}) must be a multiple of skill_duration "
                         f"({cfg.skill_duration}): the manager acts every skill_duration imagined steps")


def _valid_keys() -> list[str]:
    return [f.name for f in fields(ThickConfig)]


def _check_keys(d: dict, what: str) -> None:
    bad = sorted(set(d) - set(_valid_keys()))
    if bad:
        import difflib

        close = sorted({m for k in bad for m in difflib.get_close_matches(k, _valid_keys(), n=2)})
        hint = f" (did you mean {', '.join(close)}?)" if close else ""
        raise TypeError(f"unknown {what} key(s) {bad}{hint}; valid keys: {', '.join(_valid_keys())}")


# The values that reproduce models saved before a field existed (checkpoints store their config).
LEGACY_DEFAULTS = {"subgoal_similarity": "log_probs", "gate_noise_always": False, "gate_input": "raw", "gate_grad": "exact", "coarse_prior_layers": 0,
                   "sparsity_convention": "eq30", "decoupled_weight_decay": False, "reward_transform": "identity",
                   "long_critic_input": "precise"}


# Fields that older saved configs hold and that no longer exist (their effect is fixed now):
# hl_action_loss -- the high level's action loss follows the action space (CCE for discrete,
# Gaussian NLL for continuous actions: Table 1's column), so the field was never read.
RETIRED_FIELDS = ("hl_action_loss",)


def config_from_saved(d: dict) -> ThickConfig:
    """The config of a saved model: fields it lacks take the value that reproduces the model
    as it was saved (``LEGACY_DEFAULTS``), not today's default; retired fields are dropped."""
    d = {k: v for k, v in d.items() if k not in RETIRED_FIELDS}
    return ThickConfig(**{**{k: v for k, v in LEGACY_DEFAULTS.items() if k not in d}, **d})


def available_presets() -> list[str]:
    return sorted(p.stem for p in PRESET_DIR.glob("*.yaml"))


def load_preset(name: str = "cpu-small", **overrides: Any) -> ThickConfig:
    """Load preset ``name`` (``minihack``, ``pinpad``, ``multiworld``, ``cpu-small``) and apply
    keyword ``overrides``. Raises ``KeyError`` for an unknown preset and ``TypeError`` for an
    unknown field, each listing the valid choices."""
    path = PRESET_DIR / f"{name}.yaml"
    if not path.is_file():
        raise KeyError(f"unknown preset {name!r}; available presets: {', '.join(available_presets())}")
    data = yaml.safe_load(path.read_text()) or {}
    if not isinstance(data, dict):
        raise ValueError(f"preset file {path} must hold a mapping, got {type(data).__name__}")
    _check_keys(data, f"preset {name!r}")
    _check_keys(overrides, "override")
    data.setdefault("name", name)
    return ThickConfig(**{**data, **overrides})


def parse_overrides(pairs: list[str] | None) -> dict:
    """``--set key=value`` pairs -> dict. Values are read as YAML scalars (``1e-4``, ``true``,
    ``auto``); each key must be a field and each value of the field's type and range, else
    one ``TypeError``/``ValueError`` line names the field, what it expects and the value."""
    out = {}
    for pair in pairs or []:
        if "=" not in pair:
            raise ValueError(f"--set expects KEY=VALUE, got {pair!r}")
        key, value = (part.strip() for part in pair.split("=", 1))
        parsed = yaml.safe_load(value) if value else None
        if isinstance(parsed, str):  # YAML 1.1 reads "1e-3" as a string: take numbers as numbers
            try:
                parsed = int(parsed) if parsed.lstrip("+-").isdigit() else float(parsed)
            except ValueError:
                pass
        out[key] = parsed
    _check_keys(out, "--set")
    for key, value in out.items():
        try:
            ThickConfig().replace(**{key: value})
        except (TypeError, ValueError) as exc:
            raise type(exc)(f"--set {key}={value!r}: {exc}") from None
    return out
