"""High-level world model W_θ (Sec. 2.2, Eqs. 12-18, Suppl. D.3, Eqs. 31-32).

Inputs are low-level c_t ``(..., C)`` and z_t ``(..., n_cat, n_cls)`` (always detached: no
gradient of the high level reaches the low level). High-level actions A_t are one-hot over
``n_actions`` classes, shape ``(..., n_actions)``.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from thick_agents.config import HighLevelConfig, section_kwargs
from thick_agents.nn.distributions import balanced_kl, categorical_nll, gaussian_nll, mse_nll, onehot_st
from thick_agents.nn.metrics import to_floats
from thick_agents.nn.mlp import MLP
from thick_agents.world_model.segmentation import Segments, segment


class HighLevel(nn.Module):
    """Posterior Q(A | c, z, c_τ, z_τ), prior P(A | c, z) and predictors F(· | A, c, z).

    F is one trunk (``hl_f_layers x hl_f_units``) with four output layers: ẑ_{τ-1} logits
    ``(..., n_cat, n_cls)``, â_{τ-1} (logits ``(..., A)`` for discrete actions, mean and std
    for continuous), Δτ̂ ``(...)`` and r̂^γ ``(...)``.
    """

    def __init__(self, context_dim: int, n_cat: int, n_cls: int, action_dim: int, discrete: bool, *,
                 hl_actions: int, hl_ap_layers: int, hl_ap_units: int, hl_f_layers: int, hl_f_units: int):
        """The keywords are the ``high_level`` fields of their names (``from_config``)."""
        super().__init__()
        self.C, self.n_cat, self.n_cls = context_dim, n_cat, n_cls
        self.Z = n_cat * n_cls
        self.A = action_dim
        self.discrete = discrete
        self.n_actions = n_actions = hl_actions
        cz = context_dim + self.Z
        self.post_net = MLP(2 * cz, n_actions, hl_ap_layers, hl_ap_units)     # Q_θ
        self.prior_net = MLP(cz, n_actions, hl_ap_layers, hl_ap_units)        # P_θ
        self.trunk = MLP(n_actions + cz, None, hl_f_layers, hl_f_units)       # F_θ
        self.z_out = nn.Linear(hl_f_units, self.Z)
        self.a_out = nn.Linear(hl_f_units, action_dim if discrete else 2 * action_dim)
        self.dt_out = nn.Linear(hl_f_units, 1)
        self.r_out = nn.Linear(hl_f_units, 1)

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
        """Q_θ(A_t | c_t, z_t, c_τ, z_τ) logits ``(..., n_actions)`` (Eq. 12)."""
        return self.post_net(torch.cat([self._cz(c, z), self._cz(c_tau, z_tau)], -1))

    def predict(self, A: torch.Tensor, c: torch.Tensor, z: torch.Tensor) -> dict[str, torch.Tensor]:
        """F_θ(· | A, c, z) for ``A (..., n_actions)``: dict with ``z_logits (..., n_cat, n_cls)``
        (Eq. 14), ``a_logits (..., A)`` or ``a_mean``/``a_std`` (Eq. 13), ``delta (...)`` (Eq. 16),
        ``reward (...)`` (Eq. 17)."""
        x = self.trunk(torch.cat([A, self._cz(c, z)], -1))
        out = {"z_logits": self.z_out(x).reshape(*x.shape[:-1], self.n_cat, self.n_cls),
               "delta": self.dt_out(x).squeeze(-1), "reward": self.r_out(x).squeeze(-1)}
        if self.discrete:
            out["a_logits"] = self.a_out(x)
        else:
            mean, std = self.a_out(x).chunk(2, -1)
            out["a_mean"] = torch.tanh(mean)
            out["a_std"] = F.softplus(std) + 0.1
        return out

    def action_nll(self, pred: dict, target: torch.Tensor) -> torch.Tensor:
        """-log F^â(a | ...) ``(...)``: CCE for one-hot discrete, Gaussian NLL for continuous."""
        if self.discrete:
            return -(target * pred["a_logits"].log_softmax(-1)).sum(-1)
        return gaussian_nll(pred["a_mean"], pred["a_std"], target, 1)

    def loss(self, c: torch.Tensor, z: torch.Tensor, actions: torch.Tensor, changes: torch.Tensor,
             rewards: torch.Tensor, is_first: torch.Tensor, is_terminal: torch.Tensor | None,
             gamma: float, scales: dict[str, float], kl_balance: float, float_metrics: bool = True):
        """High-level loss (Eq. 18) on one batch of low-level posteriors.

        c ``(B, T, C)``, z ``(B, T, n_cat, n_cls)``, actions ``(B, T, A)`` with ``actions[:, t]`` =
        a_{t-1} (DreamerV2 storage), changes/is_first/is_terminal ``(B, T)`` bool, rewards ``(B, T)``;
        ``is_terminal=None`` disables terminations in the segmentation.
        ``scales``: alpha_action, alpha_state, alpha_time, alpha_reward, alpha_kl.
        Returns ``(loss, metrics, segments)``: the metrics python floats (one conversion), or with
        ``float_metrics=False`` detached 0-d tensors, for a caller that converts once per update.
        """
        c, z, actions, rewards = c.detach(), z.detach(), actions.detach(), rewards.detach()
        seg: Segments = segment(changes, rewards, gamma, is_terminal, is_first)      # Alg. 2
        T = c.shape[1]
        tau = seg.tau.clamp(max=T - 1)
        c_tau = _gather(c, tau)
        z_tau = _gather(z, tau)
        z_tgt = _gather(z, seg.target_idx.clamp(max=T - 1))            # z_{τ-1}
        a_tgt = _gather(actions, tau)                                  # a_{τ-1}, stored at index τ
        post = self.posterior_logits(c, z, c_tau, z_tau)               # Eq. 12
        prior = self.prior_logits(c, z)                                # Eq. 15
        A = onehot_st(post.unsqueeze(-2)).squeeze(-2)                  # A_t ~ Q during training
        pred = self.predict(A, c, z)                                   # Eqs. 13, 14, 16, 17
        nll_z = categorical_nll(pred["z_logits"], z_tgt)                                   # Eq. 31
        nll_a = self.action_nll(pred, a_tgt)
        nll_dt = mse_nll(pred["delta"], seg.delta.to(pred["delta"].dtype))
        nll_r = mse_nll(pred["reward"], seg.reward.to(pred["reward"].dtype))
        kl = balanced_kl(post.unsqueeze(-2), prior.unsqueeze(-2), kl_balance)              # Eq. 32
        m = seg.valid.to(c.dtype)
        n = m.sum().clamp(min=1.0)
        avg = lambda x: (x * m).sum() / n  # noqa: E731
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
