"""GateL0RD cell g_phi: the sparsely changing context c_t (Suppl. D.1, Eqs. 25-27), its
sparsity loss (Eq. 30) and the adaptive sparsity scale (``sparsity_scale: auto``)."""
from __future__ import annotations

import math

import torch
from torch import nn

from thick_agents.nn.distributions import heaviside_st
from thick_agents.nn.mlp import MLP

GATE_GRADS = ("exact", "surrogate")
SPARSITY_CONVENTIONS = ("release", "eq30")


def retanh(x: torch.Tensor) -> torch.Tensor:
    """ReTanh(x) = max(0, tanh(x))."""
    return torch.tanh(x).clamp(min=0.0)


def retanh_surrogate(x: torch.Tensor) -> torch.Tensor:
    """ReTanh's value with tanh's gradient everywhere (beyond the paper).

    ReTanh has zero derivative wherever x <= 0, so a shut gate never receives a gradient from
    any loss again (the paper's and the release's cell both have this property). With this
    surrogate a shut gate unit learns from the task losses whether opening would help:
    dL/dΛ = (ĉ_t - c_{t-1}) · dL/dc_t (Eq. 27) passed through tanh'(x)."""
    t = torch.tanh(x)
    return t.clamp(min=0.0).detach() + (t - t.detach())


class GateL0RDCell(nn.Module):
    """c_t = g(a_{t-1}, c_{t-1}, z_{t-1}) with a proposal net g^p and a gate net g^g.

    ``forward(x, c_prev)`` with cell input ``x`` ``(B, in_dim)`` (``[a_{t-1}, z_{t-1}]``, or an
    embedding of it) and ``c_prev`` ``(B, C)`` returns ``(c_t (B, C), gate Λ_t (B, C))``. No
    multiplicative output gate: the context itself is the output and feeds the GRU f (Suppl. D.1).

    Gate noise N(0, gate_noise^2) is added before ReTanh when ``noise`` is True; ``noise=None``
    means "while training" or, with ``noise_always`` (the release's ``ctxt_always_sample``),
    always: in training, imagination and acting alike. ``noise=False`` gives deterministic
    gates (analysis: ``thick bench contexts``, ``thick viz contexts``).
    ``gate_grad="surrogate"``: shut gates get tanh's gradient (see :func:`retanh_surrogate`).
    """

    def __init__(self, in_dim: int, context_dim: int, gate_noise: float, layers: int, units: int, *,
                 noise_always: bool, gate_grad: str):
        """``gate_noise``, ``layers`` (of g^p and g^g), ``units``, ``noise_always`` and ``gate_grad``
        are the ``world_model`` fields ``gate_noise``, ``gate_layers``, ``hidden_dim``,
        ``gate_noise_always`` and ``gate_grad`` (the C-RSSM passes them)."""
        super().__init__()
        if gate_grad not in GATE_GRADS:
            raise ValueError(f"gate_grad must be one of {GATE_GRADS}, got {gate_grad!r}")
        self.context_dim = context_dim
        self.gate_noise = gate_noise
        self.noise_always = noise_always
        self.activation = retanh if gate_grad == "exact" else retanh_surrogate
        self.proposal = MLP(in_dim + context_dim, context_dim, layers, units)  # g^p
        self.gate = MLP(in_dim + context_dim, context_dim, layers, units)      # g^g

    def forward(self, x: torch.Tensor, c_prev: torch.Tensor, noise: bool | None = None):
        return self.forward_xc(torch.cat([x, c_prev], -1), c_prev, noise)

    def noisy(self, noise: bool | None) -> bool:
        """Whether gate noise is added for the ``noise`` argument (see the class docstring)."""
        if noise is None:
            noise = self.training or self.noise_always
        return bool(noise) and self.gate_noise > 0

    def forward_xc(self, xc: torch.Tensor, c_prev: torch.Tensor, noise: bool | None = None):
        """``forward`` with the cell input already concatenated: ``xc = [x, c_prev]``."""
        c_hat = torch.tanh(self.proposal(xc))                               # Eq. 25
        lam = self.gates(xc, noise)                                         # Eq. 26
        c = torch.lerp(c_prev, c_hat, lam)       # Eq. 27: lam * c_hat + (1 - lam) * c_prev
        return c, lam

    def gates(self, xc: torch.Tensor, noise: bool | None = None) -> torch.Tensor:
        """Λ = ReTanh(g^g(xc) + noise) (Eq. 26) for the concatenated cell input ``xc``."""
        pre = self.gate(xc)
        if self.noisy(noise):
            pre = pre + self.gate_noise * torch.randn_like(pre)
        return self.activation(pre)


def context_changed(gate: torch.Tensor) -> torch.Tensor:
    """A context change at t is Λ_t > 0 in any unit: ``(..., C)`` -> bool ``(...)``."""
    return (gate > 0).any(-1)


def change_rate(gate: torch.Tensor, is_first: torch.Tensor) -> torch.Tensor:
    """Fraction of steps with a context change, episode starts left out (there the context is
    initialised, not changed): ``gate (B, T, C)``, ``is_first (B, T)`` -> scalar tensor. The same
    measure as ``thick bench contexts``'s ``change_rate``."""
    keep = ~is_first.bool()
    return (context_changed(gate) & keep).sum() / keep.sum().clamp(min=1)


def sparsity_loss(gate: torch.Tensor) -> torch.Tensor:
    """L^sparse per step: ||Δc_t||_0 = Σ_units Θ(Λ_t) with a straight-through gradient;
    ``(..., C)`` -> ``(...)`` (Eq. 30)."""
    return heaviside_st(gate).sum(-1)                                       # Eq. 30


def sparsity_weight(beta: torch.Tensor | float, context_dim: int, convention: str,
                    adaptive: bool = False) -> torch.Tensor | float:
    """The factor w with which ``mean_{B,T}(sparsity_loss)`` enters Eq. 9.

    - ``"eq30"``: w = β (Eq. 30 literally: β per unit-step).
    - ``"release"``: w = (β + 1) / C. The authors' release takes the mean of the binarised gates
      over batch, time *and* units, and adds it twice to the loss: scaled by β
      (``ctxt_sparsity``) and unscaled (``gate_activity``), i.e. (β + 1) / C per unit-step.
      Table 1's β values were tuned under this convention. With ``adaptive`` (β learned, see
      :class:`AdaptiveSparsity`) the unscaled copy is left out: w = β / C.
    """
    if convention not in SPARSITY_CONVENTIONS:
        raise ValueError(f"sparsity_convention must be one of {SPARSITY_CONVENTIONS}, got {convention!r}")
    if convention == "eq30":
        return beta
    return (beta if adaptive else beta + 1.0) / context_dim


class AdaptiveSparsity(nn.Module):
    """β^sparse set by a target change rate (``sparsity_scale: auto``; beyond the paper).

    In the spirit of SAC's automatic entropy coefficient, β is the multiplier of the constraint
    "change rate = target": two dual variables, β⁺ = exp(log β⁺) for "at most the target" and
    β⁻ = exp(log β⁻) for "at least the target", give the signed scale β = β⁺ - β⁻. After every
    world-model update each takes one step on its log,

        e = clip((rate - target) / target, -1, 1),   log β⁺ += lr · e,   log β⁻ -= lr · e

    (clipped to [log β_min, log β_max]), with ``rate`` the measured fraction of (non-first) steps
    whose context changed. The error is relative and clipped, so each moves by at most a factor
    e^lr per update, as fast down as up. While the rate stays below the target, β turns
    negative and the loss *rewards* gate openings: with the surrogate gate gradient
    (``gate_grad: surrogate``) this reopens shut gates, so the gates cannot die. Both start
    at ``init`` (β = 0). The variables are buffers: saved with the model, not optimised by Adam.

    With ``kp`` > 0 a one-sided proportional term is added (after the PID Lagrangian of Stooke
    et al., 2020, for RL's constraint multipliers): on an exponential average
    ``ē ← ē + ema · (e - ē)`` of the same error, ``p = kp · min(ē, 0)`` shifts both logs,
    ``β = exp(log β⁺ + p) - exp(log β⁻ - p)``, so that β falls as soon as the rate drops below
    the target, instead of only after the integral has unwound what it gathered while the rate
    was above it (the overshoot that loses the contexts, docs/results/contexts.md). Above the
    target nothing changes: the long open phase in which the model learns where to open stays.
    """

    def __init__(self, target: float, init: float, lr: float, beta_min: float = 1e-3, beta_max: float = 1e3,
                 kp: float = 0.0, ema: float = 0.05):
        super().__init__()
        if not 0.0 < target < 1.0:
            raise ValueError(f"target_change_rate must lie in (0, 1), got {target}")
        if kp < 0.0 or not 0.0 < ema <= 1.0:
            raise ValueError(f"sparsity_kp must be >= 0 and sparsity_ema in (0, 1], got {kp} and {ema}")
        self.target, self.lr, self.kp, self.ema = float(target), float(lr), float(kp), float(ema)
        self.bounds = (math.log(beta_min), math.log(beta_max))
        self.register_buffer("log_beta", torch.tensor([math.log(init), math.log(init)]))  # (β⁺, β⁻)
        if self.kp:   # only then, so that the I-only controller's checkpoints keep their keys
            self.register_buffer("err_avg", torch.zeros(()))

    @property
    def beta(self) -> torch.Tensor:
        """The signed scale β = β⁺ - β⁻ (a scalar tensor), with the proportional shift p if kp > 0."""
        log_beta = self.log_beta
        if self.kp:
            log_beta = log_beta + self.kp * self.err_avg.clamp(max=0.0) * self._signs()
        up, down = log_beta.exp()
        return up - down

    def _signs(self) -> torch.Tensor:
        return torch.tensor([1.0, -1.0], device=self.log_beta.device)

    @torch.no_grad()
    def update(self, rate: torch.Tensor) -> None:
        err = ((rate - self.target) / self.target).clamp(-1.0, 1.0)
        self.log_beta.add_(self.lr * err * self._signs())
        self.log_beta.clamp_(*self.bounds)
        if self.kp:
            self.err_avg.add_(self.ema * (err - self.err_avg))
