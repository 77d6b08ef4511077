"""Plan2Explore's intrinsic reward: the disagreement of an ensemble of one-step predictors.

Sekar et al. (2020), "Planning to Explore via Self-Supervised World Models", as DreamerV2's
``expl.py`` implements it (the THICK release's copy is the reference for the defaults):
K = ``disag_models`` MLPs each regress a target of the next latent state (``disag_target``:
the stochastic state z_{t+1} by default) from the features s_t = [h_t, z_t] and the action a_t
taken there (``disag_action_cond``), ``disag_offset`` steps ahead, with a unit-variance
Gaussian (MSE) likelihood. Where the world model has seen a transition often, the members
agree; where it has not, they disagree, and the disagreement is the reward::

    D(s_t, a_t) = mean_d std_k f_k(s_t, a_t)_d      (``disag_stat: std``, DreamerV2's code)
    D(s_t, a_t) = mean_d var_k f_k(s_t, a_t)_d      (``disag_stat: var``, the paper's Eq. for the
                                                     epistemic uncertainty)
    r̂^intr = expl_intr_scale * (log D if disag_log else D) + expl_extr_scale * r̂^extr

(std and var over members are population statistics, as ``tf.math.reduce_std`` computes them;
DreamerV2's reward normaliser has momentum 1 in that config, i.e. is the identity, so none
is applied here.)

Index convention of the imagined trajectory (``returns.py``): ``reward[:, t]`` is the reward of
*arriving* in s_t, so the disagreement about the step (s_t, a_t) -> s_{t+1} is the reward at
index t + 1; the start state's incoming step is not imagined and gets 0.

Shapes: ``feat (..., F)``, ``action (..., A)``; the ensemble's outputs ``(K, ..., D)``.
"""
from __future__ import annotations

import math

import torch
from torch import nn

from thick_agents.nn.optim import adam_for


class EnsembleMLP(nn.Module):
    """K independent ELU MLPs evaluated in one batched matmul per layer: the same input
    ``(..., in)`` for every member -> ``(K, ..., out)``. Each member's layers are initialised as a
    dense layer is by ``init`` (``thick_agents.nn.init``): ``"tf"`` Glorot-uniform weights and zero
    biases, ``"torch"`` as ``nn.Linear`` (uniform in ±1/sqrt(fan_in), biases too)."""

    def __init__(self, members: int, in_dim: int, out_dim: int, layers: int, units: int, init: str):
        super().__init__()
        dims = [in_dim] + [units] * layers + [out_dim]
        self.members = members
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for d_in, d_out in zip(dims[:-1], dims[1:]):
            bound = math.sqrt(6.0 / (d_in + d_out)) if init == "tf" else 1.0 / math.sqrt(d_in)
            self.weights.append(nn.Parameter(torch.empty(members, d_in, d_out).uniform_(-bound, bound)))
            bias = torch.zeros(members, 1, d_out) if init == "tf" else torch.empty(members, 1, d_out).uniform_(-bound, bound)
            self.biases.append(nn.Parameter(bias))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        K, lead = self.members, x.shape[:-1]
        h = x.reshape(1, -1, x.shape[-1]).expand(K, -1, -1)
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            h = torch.baddbmm(b, h, w)
            if i < last:
                h = nn.functional.elu(h)
        return h.reshape(K, *lead, h.shape[-1])


def disagreement(preds: torch.Tensor, stat: str = "std") -> torch.Tensor:
    """``preds (K, ..., D)`` -> ``(...)``: the std (or variance) across the K members, averaged
    over the D target dims (population statistics, ddof 0)."""
    # var over the members as a sum over K contiguous slices: torch's strided reduction over a
    # leading dim took 0.55 s of a 2.9 s Plan2Explore update at cpu-small (12k imagined states x
    # 10 members x 256 dims, one thread), the loop 0.07 s; same value up to float rounding.
    mean = preds.mean(0)
    spread = torch.zeros_like(mean)
    for member in preds.unbind(0):
        diff = member - mean
        spread = spread.addcmul_(diff, diff)
    spread = spread / preds.shape[0]
    return (spread.sqrt() if stat == "std" else spread).mean(-1)


class Disagreement(nn.Module):
    """The ensemble, its optimiser, its loss on replay posteriors and the intrinsic reward of
    imagined trajectories (module docstring). ``cfg``: the agent's ``ThickConfig``; the ensemble
    keeps its ``plan2explore`` section (``self.cfg``) and its ``optim`` section."""

    def __init__(self, rssm, action_dim: int, cfg):
        super().__init__()
        self.cfg, self.optim = cfg.plan2explore, cfg.optim       # this component's sections
        pc, opt = self.cfg, self.optim
        self.target_dim = {"stoch": rssm.Z, "deter": rssm.H, "feat": rssm.feat_dim}[pc.disag_target]
        in_dim = rssm.feat_dim + (action_dim if pc.disag_action_cond else 0)
        self.ensemble = EnsembleMLP(pc.disag_models, in_dim, self.target_dim, pc.disag_layers, pc.disag_units,
                                    opt.init)
        self.opt = adam_for(self.ensemble.parameters(), pc.disag_lr, opt)
        # the release's StreamNorm of the intrinsic reward: a running mean of |reward| (1 = no normalisation)
        self.register_buffer("reward_mag", torch.ones((), dtype=torch.float64))

    # ------------------------------------------------------------------------------ inputs
    def inputs(self, feat: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """[s_t, a_t] (or s_t alone without ``disag_action_cond``): ``(..., F [+ A])``."""
        return torch.cat([feat, action], -1) if self.cfg.disag_action_cond else feat

    def target(self, rssm, state: dict) -> torch.Tensor:
        """The predicted quantity of states ``{h, z, c}`` of ``(B, T, ...)`` -> ``(B, T, D)``."""
        name = self.cfg.disag_target
        if name == "stoch":
            return state["z"].flatten(-2)
        if name == "deter":
            return state["h"]
        return rssm.features(state)

    # ----------------------------------------------------------------------------- training
    def loss(self, rssm, posts: dict, actions: torch.Tensor, is_first: torch.Tensor) -> torch.Tensor:
        """Negative log-likelihood (unit-variance Gaussian, constants dropped) of the targets
        ``disag_offset`` = k steps ahead, summed over members, averaged over the valid pairs.

        ``posts``: detached posteriors ``(B, T, ...)``; ``actions (B, T, A)`` in the replay's
        convention (``actions[:, t]`` = a_{t-1}, so a_t = ``actions[:, t + 1]``); ``is_first (B, T)``:
        a pair (t, t + k) whose window crosses an episode start is left out."""
        k = self.cfg.disag_offset
        T = actions.shape[1]
        if T <= k:
            raise ValueError(f"the replay windows ({T} steps) must be longer than disag_offset ({k})")
        feat = rssm.features(posts).detach()
        x = self.inputs(feat[:, :T - k], actions[:, 1:T - k + 1].to(feat.dtype))      # [s_t, a_t]
        y = self.target(rssm, posts).detach()[:, k:]                                   # target_{t+k}
        first = is_first.to(torch.bool)
        crosses = torch.stack([first[:, 1 + j:T - k + 1 + j] for j in range(k)], 0).any(0)  # (B, T-k)
        valid = (~crosses).to(feat.dtype)
        nll = 0.5 * ((self.ensemble(x) - y) ** 2).sum(-1)                            # (K, B, T-k)
        return (nll * valid).sum((1, 2)).div(valid.sum().clamp(min=1.0)).sum()

    def train_step(self, rssm, posts: dict, actions: torch.Tensor, is_first: torch.Tensor) -> dict[str, torch.Tensor]:
        """One Adam step of the ensemble; returns detached 0-d tensors (``expl/...``)."""
        loss = self.loss(rssm, posts, actions, is_first)
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        norm = nn.utils.clip_grad_norm_(self.ensemble.parameters(), self.optim.grad_clip)
        self.opt.step()
        self.opt.zero_grad(set_to_none=True)
        return {"expl/ensemble_loss": loss.detach(), "expl/ensemble_grad_norm": norm}

    # ------------------------------------------------------------------------------ reward
    def intrinsic(self, feat: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """D(s_t, a_t) (or log D) for ``feat (..., F)``, ``action (..., A)`` -> ``(...)``."""
        d = disagreement(self.ensemble(self.inputs(feat, action)), self.cfg.disag_stat)
        return d.clamp(min=1e-8).log() if self.cfg.disag_log else d

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):
        # agents saved before the reward norm existed: mag 1 (no normalisation, what they trained with)
        state_dict.setdefault(prefix + "reward_mag", torch.ones((), dtype=torch.float64))
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    def normalise(self, intr: torch.Tensor) -> torch.Tensor:
        """The release's ``StreamNorm`` (``expl_reward_norm``, momentum m): mag <- m * mag + (1 - m) *
        mean |intr|, then intr / (mag + 1e-8). m = 1 (the default) leaves mag at 1: intr unchanged."""
        m = self.cfg.expl_reward_norm
        if m >= 1.0:
            return intr
        with torch.no_grad():
            self.reward_mag.mul_(m).add_((1.0 - m) * intr.detach().abs().mean().double())
        return intr / (self.reward_mag.to(intr.dtype) + 1e-8)

    def reward(self, traj: dict) -> torch.Tensor:
        """Rewards of an imagined trajectory (``ActorCritic.imagine``): ``(N, H+1)``, index t + 1
        holding the disagreement about (s_t, a_t), index 0 zero; plus the reward head's r̂_t
        times ``expl_extr_scale``."""
        cfg = self.cfg
        feat, action = traj["feat"], traj["action"]
        intr = self.intrinsic(feat[:, :-1], action)                                    # (N, H)
        intr = self.normalise(intr)
        reward = cfg.expl_intr_scale * torch.cat([torch.zeros_like(intr[:, :1]), intr], 1)
        if cfg.expl_extr_scale:
            reward = reward + cfg.expl_extr_scale * traj["reward"]
        return reward
