"""Hyper-parameters: one nested config, one dataclass per component (the model: dreamerv3's
``configs.yaml`` sections, CleanRL's ``Args``).

``ThickConfig`` holds the sections

========================  ============================================================
``data``                  image size, replay windows, replay capacity
``world_model``           C-RSSM, heads, Eq. 9's scales, the world model's optimiser
``high_level``            the high-level model (Eqs. 12-18) and its loss scales
``optim``                 what every Adam optimiser here shares (eps, weight decay, clip)
``behavior``              actor-critic and the long-horizon critic (Eqs. 19-21)
``planner``               CEM (Eq. 23), MCTS (Eq. 22), subgoal bonus (Eq. 24)
``loop``                  the agent loop (Alg. 3): prefill, update cadence
``plan2explore``          Plan2Explore's ensemble and rewards (Sekar et al. 2020)
``director``              Director's manager, worker and goal autoencoder (Hafner et al. 2022)
========================  ============================================================

Each field has its default (Table 1's MiniHack column and DreamerV2's defaults where Table 1 is
silent) and a one-line doc (``field_docs()``, ``thick config show --docs``). Presets
(``thick_agents/presets/*.yaml``) are overlays: they hold only the fields that differ from these
defaults, nested by section.

Every field name is unique across the sections, so a field can be named flat or dotted,
wherever a field is named::

    cfg = load_preset("cpu-small", sparsity_scale=5.0)          # flat (the keyword contract)
    cfg = load_preset("cpu-small", **{"world_model.sparsity_scale": 5.0})   # dotted
    cfg.world_model.sparsity_scale                                # the section (what code reads)
    cfg.sparsity_scale                                            # flat read, for scripts

``--set key=value`` takes either form. Validation runs in each section's ``__post_init__``, so
``ThickConfig(...)``, ``replace`` and ``load_preset`` all check types, ranges and choices; an
unknown key raises a ``TypeError`` naming the valid keys closest to it.
"""
from __future__ import annotations

import dataclasses
import difflib
import inspect
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, ClassVar

import yaml

PRESET_DIR = Path(__file__).with_name("presets")


def _f(default: Any, doc: str, *, minimum: float | None = None, unit: bool = False, positive: bool = False,
       choices: tuple | None = None):
    """A config field: its default, its one-line doc and its constraints. Integers are >= 0
    unless ``minimum`` says otherwise, numbers >= 0; ``unit``: in [0, 1]; ``positive``: > 0."""
    return field(default=default, metadata={"doc": doc, "minimum": minimum, "unit": unit, "positive": positive,
                                            "choices": choices})


_TYPES = {"int": (int,), "float": (float, int), "bool": (bool,), "str": (str,), "float | str": (float, int, str)}
_TYPE_WORDS = {"int": "an integer", "float": "a number", "bool": "true or false", "str": "a string",
               "float | str": "a number or a string"}


class Section:
    """Base of the component configs: validation on construction, ``replace``, ``to_dict``."""

    SECTION: ClassVar[str] = ""

    def __post_init__(self) -> None:
        for f in fields(self):
            setattr(self, f.name, _checked(f, getattr(self, f.name)))
        self.validate()

    def validate(self) -> None:
        """Checks across fields of this section (the per-field ones come from the metadata)."""

    def replace(self, **overrides: Any):
        """A copy with some fields changed (unknown names raise ``TypeError`` listing the valid ones)."""
        _reject_unknown(overrides, [f.name for f in fields(self)], f"{self.SECTION} key")
        return dataclasses.replace(self, **overrides)

    @classmethod
    def from_dict(cls, d: dict | None = None, **overrides: Any):
        """Build from a dict of this section's fields (unknown keys raise ``TypeError``)."""
        d = {**(d or {}), **overrides}
        _reject_unknown(d, [f.name for f in fields(cls)], f"{cls.SECTION} key")
        return cls(**d)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def _checked(f: dataclasses.Field, value: Any) -> Any:
    """``value`` for field ``f``, of the field's type (integral floats such as 1e3 become ints,
    ints become floats) and within its range and choices; else a ``TypeError``/``ValueError``
    naming the field, what it expects and the value."""
    kind, meta = str(f.type), f.metadata
    allowed = _TYPES.get(kind)
    if allowed is None:
        return value
    if kind == "int" and isinstance(value, float) and value.is_integer():
        value = int(value)
    if not (isinstance(value, allowed) and (kind == "bool" or not isinstance(value, bool))):
        raise TypeError(f"{f.name} must be {_TYPE_WORDS[kind]}, got {value!r} ({type(value).__name__})")
    if kind == "float" and isinstance(value, int):
        value = float(value)
    if meta.get("choices") is not None and value not in meta["choices"]:
        raise ValueError(f"{f.name} must be one of {meta['choices']}, got {value!r}")
    if kind == "int":
        low = meta.get("minimum") if meta.get("minimum") is not None else 0
        if value < low:
            raise ValueError(f"{f.name} must be {'at least 1' if low == 1 else f'>= {low}'}, got {value}")
    if kind == "float":
        if value != value or value < 0:
            raise ValueError(f"{f.name} must be a number >= 0, got {value}")
        if meta.get("unit") and value > 1.0:
            raise ValueError(f"{f.name} must lie in [0, 1], got {value}")
        if meta.get("positive") and value <= 0:
            raise ValueError(f"{f.name} must be > 0, got {value}")
    return value


def _count(default: int, doc: str):
    return _f(default, doc, minimum=1)


# ----------------------------------------------------------------------------- sections
@dataclass
class DataConfig(Section):
    """What the world model is trained on: images, replay windows (Suppl. D, Table 1)."""

    SECTION: ClassVar[str] = "data"
    image_size: int = _f(64, "observation side in pixels (the envs resize to it)", choices=(32, 64))
    batch_size: int = _count(16, "sequences per update")
    seq_len: int = _count(50, "steps per replay window (also bounds the high level's Δτ)")
    prioritize_ends: bool = _f(True, "windows that end at an episode's end are drawn more often (DreamerV2; "
                                     "Table 1: yes for MiniHack, no for VisualPinPad and Multiworld)")
    window_is_first: bool = _f(True, "every replay window's first step is marked is_first, so a_{t-1} there is "
                                     "zeroed as at an episode's start (the release's replay); False: only true "
                                     "episode starts")
    replay_capacity: int = _count(2_000_000, "env steps the replay keeps")
    # beyond DreamerV2, whose replay draws episodes uniformly: "step" weights an episode by its length
    replay_sampling: str = _f("episode", "a window's episode: uniform over 'episode's (DreamerV2) or over 'step's",
                              choices=("episode", "step"))

    def replay_kwargs(self) -> dict:
        """What a ``SequenceReplay`` (or ``open_dataset``) is built with."""
        return dict(capacity=self.replay_capacity, seq_len=self.seq_len, batch_size=self.batch_size,
                    prioritize_ends=self.prioritize_ends, sample_by=self.replay_sampling,
                    window_is_first=self.window_is_first)


@dataclass
class WorldModelConfig(Section):
    """The low level: C-RSSM (Eqs. 2-6), output heads (Eqs. 7-8), loss (Eq. 9) and optimiser."""

    SECTION: ClassVar[str] = "world_model"
    use_context: bool = _f(True, "False: DreamerV2's flat RSSM (no c_t, no coarse heads, no high level)")
    context_dim: int = _count(16, "dim c_t, the GateL0RD context")
    deter_dim: int = _count(256, "dim h_t, the GRU state")
    stoch_categoricals: int = _count(32, "z_t: number of categoricals")
    stoch_classes: int = _count(32, "z_t: classes per categorical")
    hidden_dim: int = _count(256, "features per layer of the RSSM's MLPs")
    gru: str = _f("release", "the cell f of Eq. 3: 'release' the authors' GRU (one dense layer over [x, h], "
                             "reset inside the candidate's tanh, update bias -1; LayerNorm for the flat RSSM "
                             "as DreamerV2, none in the C-RSSM as the THICK release) or 'torch' nn.GRUCell",
                  choices=("release", "torch"))
    gate_noise: float = _f(0.1, "std of the Gaussian noise before GateL0RD's ReTanh gate")
    gate_noise_always: bool = _f(True, "gate noise in training, imagination and acting (release: "
                                       "ctxt_always_sample); False: only while training")
    gate_layers: int = _f(0, "hidden layers inside g^p and g^g (0: one linear layer)")
    gate_input: str = _f("embedding", "cell input: 'embedding' shared with the GRU (release) or 'raw' [a, z]",
                         choices=("embedding", "raw"))
    gate_grad: str = _f("exact", "'exact' ReTanh gradient (paper) or 'surrogate': shut gates get tanh's "
                                 "gradient and can reopen (beyond the paper)", choices=("exact", "surrogate"))
    coarse_prior_layers: int = _f(3, "p^c depth (Eq. 5): release L x hidden -> deter, skip z_{t-1}; 0: 1 x hidden")
    coarse_image_grad_c: bool = _f(True, "the coarse image head o^c's loss trains c_t (release: ctxt_grad_heads "
                                         "holds decoder); False: c_t detached in that head's input, so c changes "
                                         "only where p^c or the coarse reward/discount pay (beyond the paper)")
    cnn_depth: int = _count(48, "channels of the first conv layer (DreamerV2)")
    head_layers: int = _f(4, "layers of the reward / discount heads (DreamerV2: 4 x 400)")
    head_units: int = _count(400, "features per layer of the reward / discount heads")
    predict_discount: bool = _f(True, "a discount head (only where episodes terminate)")
    sparsity_scale: float | str = _f(10.0, "β^sparse of Eq. 9, or 'auto': set online by target_change_rate")
    sparsity_convention: str = _f("release", "'release': (β + 1) / C per unit-step (the authors' mean over "
                                             "units, counted twice); 'eq30': β per unit-step",
                                  choices=("release", "eq30"))
    target_change_rate: float = _f(0.1, "sparsity_scale auto: fraction of steps with a context change, in (0, 1)")
    sparsity_lr: float = _f(0.003, "sparsity_scale auto: step size on log β per update")
    sparsity_rate_gates: str = _f("noisy", "sparsity_scale auto: the change rate it steers counts the gates "
                                           "'noisy' (as trained, imagined, acted) or 'noise_free' (as "
                                           "thick bench contexts scores them)", choices=("noisy", "noise_free"))
    sparsity_kp: float = _f(0.0, "sparsity_scale auto: gain of a proportional term on log β below the "
                                 "target (0: the integral step alone)", minimum=0.0)
    sparsity_ema: float = _f(0.05, "sparsity_scale auto, sparsity_kp > 0: weight of each update's error in "
                                   "the average that the proportional term reads", unit=True)
    sparsity_init: float = _f(1.0, "sparsity_scale auto: β+ and β- at the start (β = β+ - β- = 0)", positive=True)
    pred_scale: float = _f(1.0, "β^pred of Eq. 9")
    kl_scale: float = _f(1.0, "β^KL of Eq. 9")
    kl_balance: float = _f(0.8, "β^bal of Eq. 29", unit=True)
    kl_free: float = _f(0.0, "DreamerV2 free nats (free_avg)")
    image_scale: float = _f(1.0, "scale of the image term inside L^pred (DreamerV2 loss_scales)")
    reward_scale: float = _f(1.0, "scale of the reward term inside L^pred")
    discount_scale: float = _f(1.0, "scale of the discount term inside L^pred")
    reward_transform: str = _f("tanh", "reward targets: 'tanh' (release clip_rewards) or 'identity'",
                               choices=("tanh", "identity"))
    lr: float = _f(1e-4, "learning rate of the low level (Table 1)", positive=True)

    def validate(self) -> None:
        beta = self.sparsity_scale
        if not (beta == "auto" or (isinstance(beta, (int, float)) and not isinstance(beta, bool) and beta >= 0)):
            raise ValueError(f"sparsity_scale must be a number >= 0 or 'auto', got {beta!r}")
        if not 0.0 < self.target_change_rate < 1.0:
            raise ValueError(f"target_change_rate must lie in (0, 1), got {self.target_change_rate!r}")

    @property
    def adaptive_sparsity(self) -> bool:
        """True when β^sparse is set online (``sparsity_scale: auto``)."""
        return self.sparsity_scale == "auto"


@dataclass
class HighLevelConfig(Section):
    """The high-level world model W_θ (Eqs. 12-18, Suppl. D.3) and its loss (Eq. 18)."""

    SECTION: ClassVar[str] = "high_level"
    hl_actions: int = _count(5, "number of one-hot high-level actions A_t")
    # Q_θ and P_θ: Table 1's 3 x 200 (paper). The release builds 3 x 200 MLPs but calls one hidden
    # layer of 1024 (thick_utils.py _hl_act_prior_layer / _hl_act_post_layer): --set hl_ap_layers=1
    # --set hl_ap_units=1024 for the release's.
    hl_ap_layers: int = _f(3, "hidden layers of Q_θ and P_θ (Table 1: 3 x 200, the paper; the release "
                              "runs 1 x 1024)")
    hl_ap_units: int = _count(200, "features per layer of Q_θ and P_θ")
    # F_θ: Table 1 says 5 x 1024 and is silent on the heads; the release's layout (a 3 x 1024 trunk,
    # then 1 x 1024 for ẑ and 2 x 1024 for each of â, Δτ̂ and r̂: 5 deep on those) is the default.
    hl_f_layers: int = _f(3, "layers of F_θ's shared trunk (release: 3 x 1024; Table 1's 5 x 1024 counts "
                             "the trunk and a head)")
    hl_f_units: int = _count(1024, "features per layer of F_θ's trunk and heads")
    hl_head_layers: int = _f(2, "hidden layers of each of F_θ's â, Δτ̂ and r̂ heads on the trunk (release: 2, "
                                "thick_readouts; the paper is silent); 0: a linear output")
    hl_state_head_layers: int = _f(1, "hidden layers of F_θ's ẑ_{τ-1} head on the trunk (release: 1, "
                                      "thick_logit_pre; the paper is silent); 0: a linear output")
    # Eq. 12 states z_τ (paper, the default); the release's Q_θ reads z_{τ-1}, F's state target
    hl_post_target: str = _f("z_tau", "the segment-end state Q_θ reads: 'z_tau' z_τ (Eq. 12, the paper) or "
                                      "'z_before' z_{τ-1} (release)", choices=("z_tau", "z_before"))
    # Eq. 31 states -log F(z_{τ-1}) of the sample (paper, the default); the release: a KL to q's logits
    hl_state_loss: str = _f("sample", "Eq. 31's state term: 'sample' -log F^ẑ(z_{τ-1}) of the one-hot sample "
                                      "(the paper) or 'posterior_kl' KL(sg q(z_{τ-1}) || F^ẑ), a soft target from "
                                      "the posterior's logits (release)", choices=("sample", "posterior_kl"))
    # the paper does not say which distribution F^τ̂ is (Eq. 16 samples it): the release's, the default
    hl_time_dist: str = _f("pos_normal", "F^τ̂ (Eq. 16; the paper is silent): 'pos_normal' Normal(relu μ, "
                                         "elu(s) + 1.1) on Δτ - 1, sampled when imagining (release); "
                                         "'unit_mse' a unit-variance Gaussian on Δτ, its mean always",
                         choices=("pos_normal", "unit_mse"))
    # Eq. 18 is an expectation of sums over t; the normalisation is the release's (the default)
    hl_loss_mean: str = _f("all_rows", "Eq. 18's average (the paper is silent): 'all_rows' the masked mean over "
                                       "the window's B·(T-1) input rows (release) or 'valid_rows' over the "
                                       "rows with a target", choices=("all_rows", "valid_rows"))
    # Eq. 11 sums from δ = 1 (paper, the default); the release's r^γ includes r_t (δ = 0)
    hl_reward_start: int = _f(1, "first δ of r^γ_{t:τ} = Σ_δ γ^δ r_{t+δ}: 1 as Eq. 11 (the paper); 0 includes "
                                 "r_t (release; V^λ counts r̂_t too)", choices=(0, 1))
    use_terminations: bool = _f(False, "d_t ends a segment (Eq. 10)")
    alpha_action: float = _f(1.0, "α^action of Eq. 18")
    alpha_state: float = _f(1.0, "α^state of Eq. 18")
    alpha_time: float = _f(1.0, "α^time of Eq. 18")
    alpha_reward: float = _f(1.0, "α^reward of Eq. 18")
    alpha_kl: float = _f(1.0, "α^KL of Eq. 18")
    hl_kl_balance: float = _f(0.8, "α^bal of the high level's KL", unit=True)
    hl_lr: float = _f(1e-4, "learning rate of the high level (Table 1)", positive=True)

    def loss_scales(self) -> dict[str, float]:
        """The α's of Eq. 18 by name."""
        return {k: getattr(self, k) for k in ("alpha_action", "alpha_state", "alpha_time", "alpha_reward", "alpha_kl")}


@dataclass
class OptimConfig(Section):
    """What every Adam optimiser of an agent shares (DreamerV2's *_opt blocks)."""

    SECTION: ClassVar[str] = "optim"
    adam_eps: float = _f(1e-5, "Adam's epsilon")
    adam_eps_convention: str = _f("tf", "where epsilon enters: 'tf' added to the uncorrected sqrt(v) (Keras' "
                                        "Adam, the release) or 'torch' to the bias-corrected sqrt(v)",
                                  choices=("tf", "torch"))
    init: str = _f("tf", "weight initialisation of every dense and conv layer: 'tf' Glorot-uniform weights and "
                         "zero biases (Keras' defaults, the release) or 'torch' torch's defaults",
                   choices=("tf", "torch"))
    weight_decay: float = _f(1e-6, "weight decay per step")
    decoupled_weight_decay: bool = _f(True, "release: every weight x (1 - wd) per step; False: AdamW's lr * wd")
    grad_clip: float = _f(100.0, "global gradient-norm clip")


@dataclass
class BehaviorConfig(Section):
    """Behaviour learning in imagination: Table 1 (THICK Dreamer) and DreamerV2's defaults
    (danijar/dreamerv2 ``configs.yaml``) where Table 1 is silent."""

    SECTION: ClassVar[str] = "behavior"
    imag_horizon: int = _count(15, "H, imagined steps per roll-out (Table 1)")
    discount: float = _f(0.99, "γ (Table 1); the high level's r^γ uses it too", unit=True)
    lambda_: float = _f(0.95, "λ of V^λ (Table 1)", unit=True)
    value_balance: float = _f(0.9, "ψ of Eq. 20, the weight of V^λ against V^long (Table 1)", unit=True)
    actor_layers: int = _f(4, "actor layers (DreamerV2 4 x 400 ELU)")
    actor_units: int = _count(400, "actor features per layer")
    actor_dist: str = _f("auto", "'onehot' | 'trunc_normal'; auto: by action space (DreamerV2)",
                         choices=("auto", "onehot", "trunc_normal"))
    actor_min_std: float = _f(0.1, "smallest std of the continuous actor (DreamerV2)")
    actor_init_std: float = _f(0.0, "the continuous actor's std is 2 sigmoid((s + init_std) / 2) + min_std "
                                          "(DreamerV2's DistLayer init_std, 0 there and in the release)")
    actor_lr: float = _f(8e-5, "actor learning rate (DreamerV2 actor_opt)", positive=True)
    actor_ent: float = _f(2e-3, "entropy scale (DreamerV2)")
    actor_ent_target: float = _f(0.0, "beyond DreamerV2: 0 keeps actor_ent fixed (DreamerV2); in (0, 1) the "
                                      "Director release's adaptive scale, one per action dimension, starting at 1 "
                                      "and x or / 1.1 per update to hold the entropy normalised to [0, 1] near "
                                      "this target (actent, behavior/entropy.py)", unit=True)
    actor_grad: str = _f("auto", "'reinforce' | 'dynamics' | 'both'; auto: reinforce if discrete (DreamerV2). "
                                 "'all_actions' (beyond DreamerV2, discrete only): the exact expectation over "
                                 "every action of its one-step look-ahead value v_slow(s'_a), no sampled action "
                                 "(behavior/actor_critic.py)",
                         choices=("auto", "reinforce", "dynamics", "both", "all_actions"))
    actor_grad_mix: float = _f(0.1, "dynamics share when actor_grad is 'both' (DreamerV2)", unit=True)
    actor_target: str = _f("lambda", "the actor maximises V^λ ('lambda', the authors' code) or Eq. 20's "
                                     "mix ('mixed')", choices=("lambda", "mixed"))
    critic_layers: int = _f(4, "critic v_ξ layers (DreamerV2 4 x 400)")
    critic_units: int = _count(400, "critic v_ξ features per layer")
    critic_lr: float = _f(2e-4, "critic learning rate (DreamerV2 critic_opt)", positive=True)
    lh_critic_layers: int = _f(4, "long-horizon critic v_χ layers (Table 1)")
    lh_critic_units: int = _count(400, "long-horizon critic v_χ features per layer")
    lh_critic_lr: float = _f(2e-4, "long-horizon critic learning rate (Table 1)", positive=True)
    critic_clip: str = _f("joint", "the gradient-norm clip of v_ξ and v_χ: 'joint' one global norm over both "
                                   "(the release's one critic optimiser) or 'separate' each clipped alone",
                          choices=("joint", "separate"))
    long_critic_input: str = _f("coarse_prior", "v_χ trained on [c, ẑ^c ~ p^c], the input Eq. 19 evaluates it "
                                                "on (release; the paper is silent), or on [c, z] ('precise')",
                                choices=("coarse_prior", "precise"))
    abstract_sample: bool = _f(True, "Alg. 1 samples ẑ_{τ-1}, â_{τ-1}, ẑ^c_τ and, with hl_time_dist "
                                     "'pos_normal', Δτ̂ (False: modes)")
    # Eq. 19 states γ^Δτ̂ (paper, the default); the release raises the coarse discount head's mean
    long_discount: str = _f("gamma", "the discount over Δτ̂ in V^long (Eq. 19): 'gamma' γ^Δτ̂ (the paper) or "
                                     "'coarse_head' (γ̂^c_τ)^Δτ̂ with γ̂^c_τ = γ P(continue) from o^c (release; "
                                     "γ^Δτ̂ without a discount head)", choices=("gamma", "coarse_head"))
    critic_replay_scale: float = _f(0.0, "beyond DreamerV2: weight of a second critic loss on λ-returns of the replay "
                                         "windows' own rewards (DreamerV3's repval loss, 0.3 there); 0: DreamerV2")
    return_norm: str = _f("none", "beyond DreamerV2: the actor's advantages divided by a running scale "
                                  "(behavior/normalize.py): 'percentile' max(1, P95-P5 of the returns) as "
                                  "DreamerV3, 'advantage_std' standardised as Director's release; 'none': "
                                  "DreamerV2", choices=("none", "percentile", "advantage_std"))
    slow_target_update: int = _count(100, "updates between copies into the slow critics (Suppl. D.4)")
    slow_target_fraction: float = _f(1.0, "share copied each time (1: hard copy, DreamerV2)", unit=True)

    def validate(self) -> None:
        if self.actor_ent_target >= 1.0:
            raise ValueError(f"actor_ent_target must lie in [0, 1) (0: the fixed scale actor_ent; a normalised "
                             f"entropy of 1 is the uniform policy), got {self.actor_ent_target!r}")


@dataclass
class PlannerConfig(Section):
    """The planners: PlaNet's CEM (Eq. 23), THICK PlaNet's MCTS (Eq. 22) and subgoal bonus (Eq. 24)."""

    SECTION: ClassVar[str] = "planner"
    cem_horizon: int = _count(12, "CEM planning horizon (Table 1 / Hafner et al. 2019)")
    cem_candidates: int = _count(1000, "CEM candidates per iteration")
    cem_top_k: int = _count(100, "CEM elites refitted per iteration")
    cem_iterations: int = _count(10, "CEM iterations per step")
    cem_continuation: bool = _f(False, "weight imagined rewards by the predicted P(no termination so far)")
    replan_inhibit: int = _f(3, "I: steps without high-level replanning after a new subgoal")
    expl_noise: float = _f(0.3, "PlaNet's exploration while learning online: Gaussian std (continuous) / "
                                "random-action probability (discrete)", unit=True)
    long_horizon_scale: float = _f(0.025, "κ of Eq. 24, the subgoal bonus")
    subgoal_similarity: str = _f("probs", "Eq. 24's sim: 'probs' per-categorical cosine of probabilities, "
                                          "averaged (release); 'log_probs' cosine of flattened log-softmax",
                                 choices=("probs", "log_probs"))
    subgoal_completion: str = _f("gate", "how a reached subgoal is passed (discrete actions; beyond the paper, whose "
                                         "Eq. 23 only rewards closeness and whose release has no discrete "
                                         "planner): 'gate' takes the high level's â_{τ-1} when the model predicts "
                                         "it changes the context, then plans a new subgoal; 'none' is Eq. 23 alone",
                                 choices=("gate", "none"))
    noop_tabu: bool = _f(True, "discrete actions, beyond the paper: an action that left the frame unchanged is "
                               "not chosen again until the frame changes (the deterministic filter would pose "
                               "the same planning problem for ever); false: the paper's planners")
    mcts_simulations: int = _count(100, "MCTS simulations per high-level plan")
    mcts_discount: float = _f(0.997, "MCTS discount per high-level step", unit=True)


@dataclass
class LoopConfig(Section):
    """The agent loop (Alg. 3)."""

    SECTION: ClassVar[str] = "loop"
    train_every: int = _count(5, "env steps between updates (Suppl. B: 5 for all agents)")
    train_steps: int = _count(1, "updates each time")
    prefill: int = _f(10000, "random-policy env steps before the first update (the release; the paper is silent)")
    pretrain: int = _f(1, "updates right after the prefill, before the loop's first env step (the release)")


@dataclass
class Plan2ExploreConfig(Section):
    """Plan2Explore (Sekar et al. 2020): DreamerV2's ``expl.py`` / configs.yaml defaults."""

    SECTION: ClassVar[str] = "plan2explore"
    disag_models: int = _count(10, "ensemble of one-step predictors; their disagreement is the reward")
    disag_target: str = _f("stoch", "what they predict: z_{t+1} ('stoch'), h_{t+1} ('deter'), s_{t+1} ('feat')",
                           choices=("stoch", "deter", "feat"))
    disag_layers: int = _f(4, "layers of each predictor (DreamerV2 expl_head: 4 x 400 ELU, MSE)")
    disag_units: int = _count(400, "features per layer of each predictor")
    disag_lr: float = _f(3e-4, "ensemble learning rate (DreamerV2 expl_opt)", positive=True)
    disag_action_cond: bool = _f(True, "the predictors read [s_t, a_t] (False: s_t only)")
    disag_offset: int = _count(1, "predict the target this many steps ahead")
    disag_log: bool = _f(False, "reward log(disagreement)")
    disag_stat: str = _f("std", "across members: 'std' (DreamerV2's code) or 'var' (Sekar et al. 2020)",
                         choices=("std", "var"))
    expl_intr_scale: float = _f(1.0, "reward = intr_scale * disagreement + extr_scale * reward head")
    expl_extr_scale: float = _f(0.0, "weight of the reward head in the explorer's reward")
    expl_reward_norm: float = _f(1.0, "momentum of the release's StreamNorm on the intrinsic reward (expl_reward_norm): "
                                      "1 = off (its default); < 1 divides by a running mean of |reward|", unit=True)


@dataclass
class DirectorConfig(Section):
    """Director (Hafner et al. 2022; danijar/director configs.yaml, the key named per line)."""

    SECTION: ClassVar[str] = "director"
    skill_duration: int = _count(8, "K: a new manager goal every K steps (env_/train_skill_duration)")
    skill_categoricals: int = _count(8, "the manager's skill code: categoricals (skill_shape [8, 8])")
    skill_classes: int = _count(8, "the manager's skill code: classes per categorical")
    director_horizon: int = _count(16, "imagination horizon of manager + worker (imag_horizon), a multiple of K")
    manager_extr_weight: float = _f(1.0, "manager_rews.extr")
    manager_expl_weight: float = _f(0.1, "manager_rews.expl (the goal autoencoder's reconstruction error)")
    goal_vae_layers: int = _f(4, "goal encoder / decoder layers (goal_encoder, goal_decoder: 4 x 512)")
    goal_vae_units: int = _count(512, "goal encoder / decoder features per layer")
    goal_vae_lr: float = _f(1e-4, "goal autoencoder learning rate (encdec_opt.lr)", positive=True)
    goal_kl_target: float = _f(10.0, "encdec_kl: the KL scale adapts (x or / 1.1 per update, in [1e-5, 1]) "
                                     "to this KL")
    manager_ent_target: float = _f(0.0, "the manager's actor_ent_target (the release's manager_actent: 0.5); "
                                        "0: behavior.actor_ent fixed", unit=True)
    director_return_norm: str = _f("inherit", "return_norm of the manager and the worker (the release: advnorm "
                                              "mean_std for both, i.e. 'advantage_std'); 'inherit': behavior.return_norm",
                                   choices=("inherit", "none", "percentile", "advantage_std"))
    manager_actor_lr: float = _f(0.0, "the manager's actor learning rate; 0: behavior.actor_lr (the release: one "
                                      "actor_opt for both)")
    worker_ent_target: float = _f(0.0, "the worker's actor_ent_target (the release's actent.target: 0.5); "
                                       "0: behavior.actor_ent fixed", unit=True)
    worker_termination: str = _f("cut", "the worker's goal returns at a predicted termination: 'cut' them (the "
                                        "release: a goal state that ends the episode is worth less than circling "
                                        "near it) or treat the final state as 'absorbing' (beyond the release: "
                                        "every later step pays that state's goal reward)",
                                 choices=("cut", "absorbing"))

    def validate(self) -> None:
        for name in ("manager_ent_target", "worker_ent_target"):
            if getattr(self, name) >= 1.0:
                raise ValueError(f"{name} must lie in [0, 1) (0: behavior.actor_ent fixed), got {getattr(self, name)!r}")
        if self.director_horizon % self.skill_duration:
            raise ValueError(f"director_horizon ({self.director_horizon}) must be a multiple of skill_duration "
                             f"({self.skill_duration}): the manager acts every skill_duration imagined steps")


SECTIONS: dict[str, type[Section]] = {cls.SECTION: cls for cls in (
    DataConfig, WorldModelConfig, HighLevelConfig, OptimConfig, BehaviorConfig, PlannerConfig, LoopConfig,
    Plan2ExploreConfig, DirectorConfig)}
# field name -> its section (names are unique across sections: flat keys stay unambiguous)
FIELD_SECTION: dict[str, str] = {}
for _sec, _cls in SECTIONS.items():
    for _fld in fields(_cls):
        assert _fld.name not in FIELD_SECTION and _fld.name not in SECTIONS, f"config field {_fld.name} twice"
        FIELD_SECTION[_fld.name] = _sec


@dataclass
class ThickConfig:
    """All hyper-parameters of one agent: a name and one config per component (module docstring).

    ``ThickConfig(deter_dim=128)`` / ``ThickConfig(world_model={"deter_dim": 128})`` /
    ``ThickConfig(**{"world_model.deter_dim": 128})`` are the same config.
    """

    name: str = "custom"
    data: DataConfig = field(default_factory=DataConfig)
    world_model: WorldModelConfig = field(default_factory=WorldModelConfig)
    high_level: HighLevelConfig = field(default_factory=HighLevelConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    behavior: BehaviorConfig = field(default_factory=BehaviorConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    loop: LoopConfig = field(default_factory=LoopConfig)
    plan2explore: Plan2ExploreConfig = field(default_factory=Plan2ExploreConfig)
    director: DirectorConfig = field(default_factory=DirectorConfig)

    def __init__(self, name: str = "custom", **values: Any):
        nested = nest(values)
        object.__setattr__(self, "name", name)
        if not isinstance(name, str):
            raise TypeError(f"name must be a string, got {name!r}")
        for sec, cls in SECTIONS.items():
            given = nested.get(sec, {})
            object.__setattr__(self, sec, given if isinstance(given, cls) else cls(**given))

    # flat reads and writes go to the field's section
    def __getattr__(self, key: str) -> Any:
        sec = FIELD_SECTION.get(key)
        section = self.__dict__.get(sec) if sec else None
        if section is None:
            raise AttributeError(f"{type(self).__name__} has no field {key!r}{_did_you_mean([key])}")
        return getattr(section, key)

    def __setattr__(self, key: str, value: Any) -> None:
        if key in FIELD_SECTION:
            section = getattr(self, FIELD_SECTION[key])
            object.__setattr__(self, FIELD_SECTION[key], section.replace(**{key: value}))
        elif key in SECTIONS:                               # a section: its dataclass, or a dict of its fields
            cls = SECTIONS[key]
            object.__setattr__(self, key, value if isinstance(value, cls) else cls.from_dict(value))
        elif key == "name":
            object.__setattr__(self, key, value)
        else:
            raise AttributeError(f"{type(self).__name__} has no field {key!r}{_did_you_mean([key])}")

    @property
    def adaptive_sparsity(self) -> bool:
        """True when β^sparse is set online (``sparsity_scale: auto``)."""
        return self.world_model.adaptive_sparsity

    def replace(self, **overrides: Any) -> "ThickConfig":
        """A copy with some fields changed; keys flat (``deter_dim``), dotted
        (``world_model.deter_dim``) or a section's dict. Unknown names raise ``TypeError``."""
        changes = nest(overrides)
        merged = {sec: {**getattr(self, sec).to_dict(), **changes.get(sec, {})} for sec in SECTIONS}
        return ThickConfig(changes.get("name", self.name), **merged)

    def to_dict(self) -> dict:
        """Nested plain dict: ``{"name": ..., "data": {...}, "world_model": {...}, ...}``."""
        return {"name": self.name, **{sec: getattr(self, sec).to_dict() for sec in SECTIONS}}

    def to_flat_dict(self) -> dict:
        """Every field by its flat name (plus ``name``)."""
        return {"name": self.name, **{k: v for sec in SECTIONS for k, v in getattr(self, sec).to_dict().items()}}


def section_kwargs(component, *sections: Section) -> dict[str, Any]:
    """The fields of ``sections`` that ``component`` (a class or a function) takes as parameters
    of the same name: what a component built from its config section is called with, as
    dreamerv3 splats ``**config.rssm``. Such parameters have no defaults of their own: the
    defaults here are the only ones (``tests/test_defaults_once.py``)."""
    params = inspect.signature(component).parameters
    return {f.name: getattr(s, f.name) for s in sections for f in fields(s) if f.name in params}


def valid_keys() -> list[str]:
    """Every key a preset or an override may name: flat and dotted."""
    return ["name", *FIELD_SECTION, *(f"{sec}.{k}" for k, sec in FIELD_SECTION.items())]


def _did_you_mean(bad: list[str]) -> str:
    """The two valid keys closest to each bad one (dotted keys for a dotted one, else flat)."""
    flat = ["name", *FIELD_SECTION]
    dotted = [f"{sec}.{k}" for k, sec in FIELD_SECTION.items()]
    close = sorted({m for k in bad for m in difflib.get_close_matches(k, dotted if "." in k else flat, n=2)})
    return f" (did you mean {', '.join(close)}?)" if close else ""


def _reject_unknown(d: dict, valid: list[str], what: str) -> None:
    bad = sorted(set(d) - set(valid))
    if bad:
        raise TypeError(f"unknown {what}(s) {bad}{_did_you_mean(bad)}; valid keys: {', '.join(valid)}")


def nest(values: dict, what: str = "config") -> dict:
    """Flat, dotted and nested keys -> ``{"name"?: ..., section: {field: value}}``. A section's
    value may be a dict or its dataclass; a key that names nothing raises ``TypeError``."""
    out: dict[str, Any] = {}
    bad = []
    for key, value in values.items():
        if key == "name":
            out["name"] = value
        elif key in SECTIONS:
            items = value.to_dict() if isinstance(value, Section) else value
            if not isinstance(items, dict):
                raise TypeError(f"section {key!r} must be a mapping of its fields, got {value!r}")
            unknown = sorted(set(items) - {f.name for f in fields(SECTIONS[key])})
            bad += [f"{key}.{k}" for k in unknown]
            out.setdefault(key, {}).update({k: v for k, v in items.items() if k not in unknown})
        elif key in FIELD_SECTION:
            out.setdefault(FIELD_SECTION[key], {})[key] = value
        else:
            sec, _, name = key.partition(".")
            if FIELD_SECTION.get(name) == sec:                 # "section.field"
                out.setdefault(sec, {})[name] = value
            else:
                bad.append(key)
    if bad:
        raise TypeError(f"unknown {what} key(s) {sorted(bad)}{_did_you_mean(sorted(bad))}; valid keys: the fields "
                        f"of {', '.join(SECTIONS)}, flat or as section.field (thick_agents.config.field_docs() lists them)")
    return out


def field_docs() -> dict[str, dict[str, str]]:
    """``{section: {field: one-line doc}}``."""
    return {sec: {f.name: f.metadata["doc"] for f in fields(cls)} for sec, cls in SECTIONS.items()}


# Overrides of cpu-small that make the world-model agents learn within a few hundred env steps on
# 2 cores (make demo, thick compare and sweeps with cpu_recipe: true start from them): an update
# every 2 env steps, learning rates 1e-3, a replay window of 16 (the corridor's episodes are <= 20
# steps), a faster slow critic, more entropy and a short prefill; for Director, a final state that
# is absorbing for its worker (the release's cut makes a goal that ends the episode worth less than
# circling near it: 0.00 on the corridor with the cut, 1.00 without, docs/results/director.md), and
# a manager that learns within the budget: the release's adaptive entropy (target 0.5) and advantage
# standardisation, with its own faster actor (1e-3; at cpu-small's 3e-4 it stays uniform).
# A CPU-budget recipe, not Table 1. Flat keys, as users' overrides merged over it usually are (a
# later key wins either way).
CPU_RECIPE = dict(train_every=2, lr=1e-3, critic_lr=1e-3, hl_lr=1e-3, slow_target_update=20, actor_ent=0.1,
                  prefill=200, seq_len=16, worker_termination="absorbing", manager_ent_target=0.5,
                  manager_actor_lr=1e-3, director_return_norm="advantage_std")

# Overrides of cpu-small for learning a MiniHack task from a scripted dataset plus online steps on
# 2 CPU cores (thick bench horizon; docs/results/horizon.md and horizon-series.md have the runs that
# chose each one). The corridor recipe's update rate, learning rates, window and slow critic; γ 0.95
# (the reward head's early hallucinated reward stream, ~0.05 per imagined step, is worth more than
# the goal under γ 0.99, so the actor learns to avoid the terminal step); and the actor the Director
# manager learns with: DreamerV2's REINFORCE for discrete actions, advantages standardised
# (return_norm advantage_std, Director's release) and the release's adaptive entropy at normalised
# target 0.5 (actent). With DreamerV2's fixed entropy (0.003) every actor, REINFORCE or dynamics
# gradients, collapsed within ~1000 env steps onto one no-op (entropy 0.001 nats, KeyCorridor-L2: 0
# of 18 000 steps solved); dynamics gradients with the adaptive entropy stayed at 0 on L2, REINFORCE
# with it solved L2 from 3000 steps (horizon-series.md). Former recipe: MINIHACK_DYNAMICS_RECIPE.
# Replay windows of the release's 50 steps (Table 1's batch length; the corridor recipe's 16 hid the
# taken key: a 5x5 view shows it for 2 steps, and in 45 % of the 16-step windows holding
# KeyCorridor-L6's exit reward no sign of the key was left, so the models imagined the exit
# without it and the actors unlearnt PICKUP), 5 of them per batch instead of 16 so that an update
# trains on the same 250 steps as 16 x 16 did (the CPU budget; horizon-series.md).
# A CPU-budget recipe, not Table 1.
MINIHACK_CPU_RECIPE = {**{k: v for k, v in CPU_RECIPE.items() if k != "prefill"},   # a dataset fills the replay
                       "actor_grad": "reinforce", "discount": 0.95, "actor_ent": 0.003, "actor_ent_target": 0.5,
                       "return_norm": "advantage_std", "seq_len": 50, "batch_size": 5}
# The recipe of the KeyCorridor series' first runs (horizon-series.md, 16-step windows of 16).
MINIHACK_SHORT_WINDOW_RECIPE = {**MINIHACK_CPU_RECIPE, "seq_len": 16, "batch_size": 16}
# The recipe of the KeyRoom and EscapeRoom runs in docs/results/horizon.md (dynamics gradients,
# DreamerV2's fixed entropy 0.003): ``thick bench horizon --set`` with these reproduces them.
MINIHACK_DYNAMICS_RECIPE = {**{k: v for k, v in CPU_RECIPE.items() if k != "prefill"},
                            "actor_grad": "dynamics", "discount": 0.95, "actor_ent": 0.003}

# The release's linear context gate (g^p and g^g one linear layer) with the faster dual step that
# suits it; cpu-small's default gate has a hidden layer instead (presets/cpu-small.yaml says why).
# The demo's contexts model and the tests recorded with this gate use it.
LINEAR_GATE = dict(gate_layers=0, sparsity_lr=0.003)

# The high level of the code before the release's F heads, Δτ head and loss average were fields: F
# one trunk with linear outputs, a unit-variance Δτ, the mean over valid rows (cpu-small's trunk was
# 3 x 256). The numerics tests recorded on that code pin it; the other high-level fields' defaults
# are that code's maths.
SHARED_HIGH_LEVEL = dict(hl_f_layers=3, hl_head_layers=0, hl_state_head_layers=0, hl_time_dist="unit_mse",
                         hl_loss_mean="valid_rows")


# The values that reproduce models saved before a field existed (checkpoints store their config).
LEGACY_DEFAULTS = {"subgoal_similarity": "log_probs", "gate_noise_always": False, "gate_input": "raw",
                   "gate_grad": "exact", "coarse_prior_layers": 0, "sparsity_convention": "eq30",
                   "decoupled_weight_decay": False, "reward_transform": "identity", "long_critic_input": "precise",
                   "gru": "torch", "init": "torch", "adam_eps_convention": "torch", "window_is_first": False,
                   "critic_clip": "separate", "actor_init_std": 2.0, "pretrain": 0,
                   "hl_head_layers": 0, "hl_state_head_layers": 0, "hl_post_target": "z_tau",
                   "hl_state_loss": "sample", "hl_time_dist": "unit_mse", "hl_loss_mean": "valid_rows",
                   "hl_reward_start": 1, "long_discount": "gamma"}


# Fields that older saved configs hold and that no longer exist (their effect is fixed now):
# hl_action_loss -- the high level's action loss follows the action space (CCE for discrete,
# Gaussian NLL for continuous actions: Table 1's column), so the field was never read.
RETIRED_FIELDS = ("hl_action_loss",)


def config_from_saved(d: dict) -> ThickConfig:
    """The config of a saved model, flat (files before the nested config) or nested: fields it
    lacks take the value that reproduces the model as it was saved (``LEGACY_DEFAULTS``), not
    today's default; retired fields are dropped."""
    flat: dict[str, Any] = {}
    for key, value in d.items():
        if key in SECTIONS and isinstance(value, dict):
            flat.update({k: v for k, v in value.items() if k not in RETIRED_FIELDS})
        elif key not in RETIRED_FIELDS:
            flat[key] = value
    return ThickConfig(**{**{k: v for k, v in LEGACY_DEFAULTS.items() if k not in flat}, **flat})


def available_presets() -> list[str]:
    return sorted(p.stem for p in PRESET_DIR.glob("*.yaml"))


def preset_overlay(name: str) -> dict:
    """The preset file's own content: the nested fields that differ from the defaults."""
    path = PRESET_DIR / f"{name}.yaml"
    if not path.is_file():
        raise KeyError(f"unknown preset {name!r}; available presets: {', '.join(available_presets())}")
    data = yaml.safe_load(path.read_text()) or {}
    if not isinstance(data, dict):
        raise ValueError(f"preset file {path} must hold a mapping, got {type(data).__name__}")
    return nest(data, f"preset {name!r}")


def load_preset(name: str = "cpu-small", **overrides: Any) -> ThickConfig:
    """Preset ``name`` (``minihack``, ``pinpad``, ``multiworld``, ``cpu-small``): the defaults with
    the preset's overlay, then keyword ``overrides`` (flat or dotted keys). Raises ``KeyError``
    for an unknown preset and ``TypeError`` for an unknown field, each listing the valid choices."""
    overlay = preset_overlay(name)
    overlay.setdefault("name", name)
    nest(overrides, "override")
    return ThickConfig(**overlay).replace(**overrides)


def parse_pairs(pairs: list[str] | None, what: str = "option") -> dict:
    """``key=value`` strings -> dict, the values read as YAML scalars (numbers as numbers,
    ``true``/``false`` as bools); a string without ``=`` is a ValueError naming ``what``."""
    out = {}
    for pair in pairs or []:
        if "=" not in pair:
            raise ValueError(f"{what} expects KEY=VALUE, got {pair!r}")
        key, value = (part.strip() for part in pair.split("=", 1))
        parsed = yaml.safe_load(value) if value else None
        if isinstance(parsed, str):  # YAML 1.1 reads "1e-3" as a string: take numbers as numbers
            try:
                parsed = int(parsed) if parsed.lstrip("+-").isdigit() else float(parsed)
            except ValueError:
                pass
        out[key] = parsed
    return out


def parse_overrides(pairs: list[str] | None, what: str = "override") -> dict:
    """``key=value`` strings (``thick ... --set key=value``) -> dict. Keys flat (``lr``) or dotted
    (``world_model.lr``); values are read as YAML scalars (``1e-4``, ``true``, ``auto``); each key
    must be a field and each value of the field's type and range, else one
    ``TypeError``/``ValueError`` line names the field, what it expects and the value. ``what``
    names the strings' source in those lines (the command line passes its flag, ``--set``)."""
    out = parse_pairs(pairs, what)
    nest(out, what)
    for key, value in out.items():
        try:
            ThickConfig().replace(**{key: value})
        except (TypeError, ValueError) as exc:
            raise type(exc)(f"{what} {key}={value!r}: {exc}") from None
    return out
