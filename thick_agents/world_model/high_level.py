"""High-level world model W_θ (Sec. 2.2, Eqs. 12-18, Suppl. D.3, Eqs. 31-32).

Inputs are low-level c_t ``(..., C)`` and z_t ``(..., n_cat, n_cls)`` (always detached: no
gradient of the high level reaches the low level). High-level actions A_t are one-hot over
``n_actions`` classes, shape ``(..., n_actions)``.

Where the paper and the authors' release (CognitiveModeling/THICK, ``thick/common/thick_utils.py``)
differ, a ``high_level`` field chooses (docs/paper-vs-release.md): Q_θ's end-of-segment state
(``hl_post_target``), F_θ's heads (``hl_head_layers``, ``hl_state_head_layers``), the state loss
(``hl_state_loss``), the Δτ head (``hl_time_dist``), the loss average (``hl_loss_mean``) and the
first reward of r^γ (``hl_reward_start``).
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from thick_agents.config import HighLevelConfig, section_kwargs
from thick_agents.nn.distributions import (balanced_kl, categorical_kl, categorical_nll, gaussian_nll, mse_nll,
                                           onehot_st)
from thick_agents.nn.metrics import to_floats
from thick_agents.nn.mlp import MLP
from thick_agents.world_model.segmentation import Segments, segment


def _head(in_dim: int, out_dim: int, layers: int, units: int) -> nn.Module:
    """One output of F_θ on the trunk's features: a Linear for ``layers=0`` (the parameter names of
    models saved with linear outputs), else ``layers`` hidden ELU layers of ``units`` and a Linear."""
    return nn.Linear(in_dim, out_dim) if layers == 0 else MLP(in_dim, out_dim, layers, units)


class HighLevel(nn.Module):
    """Posterior Q(A | c, z, c_τ, z_τ), prior P(A | c, z) and predictors F(· | A, c, z).

    F is one trunk (``hl_f_layers x hl_f_units``) with four heads: ẑ_{τ-1} logits
    ``(..., n_cat, n_cls)`` (``hl_state_head_layers`` hidden layers), and â_{τ-1} (logits
    ``(..., A)`` for discrete actions, mean and std for continuous), Δτ̂ ``(...)`` and r̂^γ ``(...)``
    (``hl_head_layers`` each); a head of 0 layers is one Linear. The release: trunk 3, state head 1,
    the others 2, all 1024 wide (``thick_utils.py`` ``forward_thick_body``, ``_state_pred_layers``,
    ``thick_heads``).
    """

    def __init__(self, context_dim: int, n_cat: int, n_cls: int, action_dim: int, discrete: bool, *,
                 hl_actions: int, hl_ap_layers: int, hl_ap_units: int, hl_f_layers: int, hl_f_units: int,
                 hl_head_layers: int, hl_state_head_layers: int, hl_post_target: str, hl_state_loss: str,
                 hl_time_dist: str, hl_loss_mean: str, hl_reward_start: int):
        """The keywords are the ``high_level`` fields of their names (``from_config``)."""
        super().__init__()
        self.C, self.n_cat, self.n_cls = context_dim, n_cat, n_cls
        self.Z = n_cat * n_cls
        self.A = action_dim
        self.discrete = discrete
        self.n_actions = n_actions = hl_actions
        self.post_target, self.state_loss, self.time_dist = hl_post_target, hl_state_loss, hl_time_dist
        self.loss_mean, self.reward_start = hl_loss_mean, hl_reward_start
        cz = context_dim + self.Z
        self.post_net = MLP(2 * cz, n_actions, hl_ap_layers, hl_ap_units)     # Q_θ
        self.prior_net = MLP(cz, n_actions, hl_ap_layers, hl_ap_units)        # P_θ
        self.trunk = MLP(n_actions + cz, None, hl_f_layers, hl_f_units)       # F_θ
        d, hu = self.trunk.out_dim, hl_f_units
        self.z_out = _head(d, self.Z, hl_state_head_layers, hu)
        self.a_out = _head(d, action_dim if discrete else 2 * action_dim, hl_head_layers, hu)
        self.dt_out = _head(d, 2 if hl_time_dist == "pos_normal" else 1, hl_head_layers, hu)
        self.r_out = _head(d, 1, hl_head_layers, hu)

    @classmethod
    def from_config(cls, context_dim: int, n_cat: int, n_cls: int, action_dim: int, discrete: bool,
                    cfg: HighLevelConfig) -> "HighLevel":
        """The high level of the ``high_level`` section ``cfg`` (each keyword the field of its name)."""
        return cls(context_dim, n_cat, n_cls, action_dim, discrete, **section_kwargs(cls, cfg))

    @staticmethod
    def _cz(c: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        return torch.cat([c, z.flatten(-2)], -1)

    def prior_logits(self, c: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """P_θ(Â_t | c_t, z_t) logits ``(..., n_actions)`` (Eq. 15)."""
        return self.prior_net(self._cz(c, z))

    def posterior_logits(self, c, z, c_tau, z_tau) -> torch.Tensor:
        """Q_θ(A_t | c_t, z_t, c_τ, z_τ) logits ``(..., n_actions)`` (Eq. 12); ``loss`` passes
        z_{τ-1} as ``z_tau`` with ``hl_post_target='z_before'`` (the release)."""
        return self.post_net(torch.cat([self._cz(c, z), self._cz(c_tau, z_tau)], -1))

    def predict(self, A: torch.Tensor, c: torch.Tensor, z: torch.Tensor) -> dict[str, torch.Tensor]:
        """F_θ(· | A, c, z) for ``A (..., n_actions)``: dict with ``z_logits (..., n_cat, n_cls)``
        (Eq. 14), ``a_logits (..., A)`` or ``a_mean``/``a_std`` (Eq. 13), ``delta (...)`` (Eq. 16:
        the mode of Δτ̂; ``sample_delta`` draws one), ``reward (...)`` (Eq. 17); with
        ``hl_time_dist='pos_normal'`` also ``delta_loc`` = relu μ and ``delta_std`` = σ ``(...)``."""
        x = self.trunk(torch.cat([A, self._cz(c, z)], -1))
        out = {"z_logits": self.z_out(x).reshape(*x.shape[:-1], self.n_cat, self.n_cls),
               "reward": self.r_out(x).squeeze(-1)}
        if self.time_dist == "pos_normal":
            # release pos_clamp_normal: Normal(relu μ, elu(s) + 1 + 0.1) on Δτ - 1
            loc, scale = self.dt_out(x).unbind(-1)
            out["delta_loc"] = F.relu(loc)                                                # of Δτ - 1
            out["delta"] = out["delta_loc"] + 1.0                                         # Eq. 16
            out["delta_std"] = F.elu(scale) + 1.1
        else:
            out["delta"] = self.dt_out(x).squeeze(-1)                                     # Eq. 16
        if self.discrete:
            out["a_logits"] = self.a_out(x)
        else:
            mean, std = self.a_out(x).chunk(2, -1)
            out["a_mean"] = torch.tanh(mean)
            out["a_std"] = F.softplus(std) + 0.1
        return out

    def sample_delta(self, pred: dict, sample: bool) -> torch.Tensor:
        """Δτ̂ ``(...)`` from ``predict``'s output: with ``sample`` and ``hl_time_dist='pos_normal'``
        a draw of Normal(relu μ, σ) + 1 (the release samples it wherever it imagines), else the mode
        (``'unit_mse'``: always the mean, its only output). Not clamped: the callers clamp."""
        if sample and self.time_dist == "pos_normal":
            return pred["delta_loc"] + pred["delta_std"] * torch.randn_like(pred["delta_std"]) + 1.0  # Eq. 16
        return pred["delta"]

    def time_nll(self, pred: dict, delta: torch.Tensor) -> torch.Tensor:
        """-log F^τ̂(Δτ | ...) ``(...)`` (Eq. 31): 'pos_normal' the Gaussian NLL of Δτ - 1 under
        Normal(relu μ, σ) (release), 'unit_mse' 0.5 (Δτ - μ)^2."""
        if self.time_dist == "pos_normal":
            return gaussian_nll(pred["delta_loc"], pred["delta_std"], delta - 1.0, 0)
        return mse_nll(pred["delta"], delta)

    def state_nll(self, pred: dict, z_target: torch.Tensor, q_logits: torch.Tensor | None) -> torch.Tensor:
        """The state term of Eq. 31 ``(...)``: 'sample' -log F^ẑ(z_{τ-1}) of the one-hot sample
        ``z_target`` (the paper); 'posterior_kl' KL(sg q(z_{τ-1}) || F^ẑ) from the low-level
        posterior's logits ``q_logits`` (the release: a soft target, same gradient as the
        cross-entropy with q's probabilities, less q's entropy). Summed over categoricals."""
        if self.state_loss == "posterior_kl":
            if q_logits is None:
                raise ValueError("hl_state_loss='posterior_kl' needs the posterior's logits (z_logits)")
            return categorical_kl(q_logits.detach(), pred["z_logits"])                     # Eq. 31
        return categorical_nll(pred["z_logits"], z_target)                                 # Eq. 31

    def action_nll(self, pred: dict, target: torch.Tensor) -> torch.Tensor:
        """-log F^â(a | ...) ``(...)``: CCE for one-hot discrete, Gaussian NLL for continuous."""
        if self.discrete:
            return -(target * pred["a_logits"].log_softmax(-1)).sum(-1)
        return gaussian_nll(pred["a_mean"], pred["a_std"], target, 1)

    def loss(self, c: torch.Tensor, z: torch.Tensor, actions: torch.Tensor, changes: torch.Tensor,
             rewards: torch.Tensor, is_first: torch.Tensor, is_terminal: torch.Tensor | None,
             gamma: float, scales: dict[str, float], kl_balance: float, float_metrics: bool = True,
             z_logits: torch.Tensor | None = None):
        """High-level loss (Eq. 18) on one batch of low-level posteriors.

        c ``(B, T, C)``, z ``(B, T, n_cat, n_cls)``, actions ``(B, T, A)`` with ``actions[:, t]`` =
        a_{t-1} (DreamerV2 storage), changes/is_first/is_terminal ``(B, T)`` bool, rewards ``(B, T)``;
        ``is_terminal=None`` disables terminations in the segmentation. ``z_logits``: the posterior's
        logits ``(B, T, n_cat, n_cls)``, needed by ``hl_state_loss='posterior_kl'``.
        Each term's sum over the rows with a target is divided by their number (``hl_loss_mean=
        'valid_rows'``) or by the window's B·(T-1) input rows (``'all_rows'``, the release, whose
        inputs are t = 0..T-2).
        ``scales``: alpha_action, alpha_state, alpha_time, alpha_reward, alpha_kl.
        Returns ``(loss, metrics, segments)``: the metrics python floats (one conversion), or with
        ``float_metrics=False`` detached 0-d tensors, for a caller that converts once per update.
        """
        c, z, actions, rewards = c.detach(), z.detach(), actions.detach(), rewards.detach()
        seg: Segments = segment(changes, rewards, gamma, is_terminal, is_first,
                                reward_start=self.reward_start)                        # Alg. 2
        B, T = c.shape[:2]
        tau = seg.tau.clamp(max=T - 1)
        c_tau = _gather(c, tau)
        z_tau = _gather(z, tau)
        z_tgt = _gather(z, seg.target_idx.clamp(max=T - 1))            # z_{τ-1}
        a_tgt = _gather(actions, tau)                                  # a_{τ-1}, stored at index τ
        # Eq. 12: z_τ (paper); the release feeds z_{τ-1} (thick_utils.py gen_thick_data, target_stoch)
        post = self.posterior_logits(c, z, c_tau, z_tau if self.post_target == "z_tau" else z_tgt)
        prior = self.prior_logits(c, z)                                # Eq. 15
        A = onehot_st(post.unsqueeze(-2)).squeeze(-2)                  # A_t ~ Q during training
        pred = self.predict(A, c, z)                                   # Eqs. 13, 14, 16, 17
        q_tgt = None if z_logits is None else _gather(z_logits.detach(), seg.target_idx.clamp(max=T - 1))
        nll_z = self.state_nll(pred, z_tgt, q_tgt)                                         # Eq. 31
        nll_a = self.action_nll(pred, a_tgt)
        nll_dt = self.time_nll(pred, seg.delta.to(pred["delta"].dtype))                    # Eq. 31
        nll_r = mse_nll(pred["reward"], seg.reward.to(pred["reward"].dtype))
        kl = balanced_kl(post.unsqueeze(-2), prior.unsqueeze(-2), kl_balance)              # Eq. 32
        m = seg.valid.to(c.dtype)
        n = m.sum().clamp(min=1.0)
        # Eq. 18's expectation: the masked mean over all input rows (release) or over the valid ones
        rows = float(max(B * (T - 1), 1)) if self.loss_mean == "all_rows" else n
        avg = lambda x: (x * m).sum() / rows  # noqa: E731
        terms = {"state": avg(nll_z), "action": avg(nll_a), "time": avg(nll_dt),
                 "reward": avg(nll_r), "kl": avg(kl)}
        pred_loss = (scales["alpha_state"] * terms["state"] + scales["alpha_action"] * terms["action"]
                     + scales["alpha_time"] * terms["time"] + scales["alpha_reward"] * terms["reward"])
        loss = pred_loss + scales["alpha_kl"] * terms["kl"]                                # Eq. 18
        logged = {f"hl/{k}": v for k, v in terms.items()}
        logged["hl/loss"] = loss
        logged["hl/valid_frac"] = m.mean()
        logged["hl/mean_delta"] = (seg.delta.to(c.dtype) * m).sum() / n
        logged = {k: v.detach() for k, v in logged.items()}
        if float_metrics:
            logged = to_floats(logged)                                               # one conversion
        return loss, logged, seg


def _gather(x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """x ``(B, T, ...)`` indexed along time by ``idx (B, T)`` -> ``(B, T, ...)``."""
    B, T = idx.shape
    return x[torch.arange(B, device=x.device).unsqueeze(1), idx]
