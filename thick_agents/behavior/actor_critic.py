"""Actor-critic learning in imagination: DreamerV2 behaviour and THICK Dreamer (Sec. 2.3.1).

``ActorCritic.train_step(wm, posts)`` imagines H steps with the actor from every posterior
state of a batch, computes V^λ (Eq. 33) with the slow critic v_ξ and, with ``thick=True``, a
temporal abstract prediction from every imagined state (Alg. 1) for V^long (Eq. 19) with the slow
long-horizon critic v_χ, mixes both (Eq. 20) and regresses both critics on sg(V) (Eq. 21).
Trajectories are dicts of ``(N, H+1, ...)`` tensors, N = B·T starts; index 0 is the start state,
``action[:, t]`` is the action taken *at* s_t (``(N, H, A)``). See ``returns.py`` for the index
conventions of the targets. World-model parameters are never updated here and get no ``.grad``.

Choices where the paper is silent (all as DreamerV2 / the authors' TF code): V^λ and V^long of
the same state s_t are mixed, for t = 0..H-1; V^long is not fed back into the λ recursion;
Eq. 21 is a cumulative-discount-weighted *mean* over states; the actor maximises V^λ
(``actor_target="mixed"``: V of Eq. 20 instead).

v_χ's input (``long_critic_input``; Eq. 21 writes v_χ(s_t), Eq. 19 evaluates v_χ(ĉ_τ, ẑ_τ)): it
is evaluated on the coarse prediction (c_τ, ẑ^c_τ) of a temporal abstract step, so by default
(``coarse_prior``, the release's ``ctxt_out = get_coarse_pred(state)``) it is also trained on
coarse predictions: [c_t, ẑ^c_t] with ẑ^c_t a sample of the coarse prior p^c(a_{t-1}, c_t, z_{t-1})
(Eq. 5) of every imagined state. ``precise`` trains it on [c_t, z_t] with the precise z_t instead,
an input it never sees when evaluated (what models saved before the field existed were trained with).
"""
from __future__ import annotations

import copy
import functools
import math

import torch
from torch import nn

from thick_agents.behavior.entropy import EntropyBonus
from thick_agents.behavior.normalize import ReturnNorm
from thick_agents.behavior.returns import lambda_return, long_horizon_value, mix_values
from thick_agents.config import BehaviorConfig, DataConfig, OptimConfig
from thick_agents.nn.distributions import onehot_st
from thick_agents.nn.mlp import MLP
from thick_agents.nn.init import initialise
from thick_agents.nn.optim import adam_for
from thick_agents.world_model.abstract import abstract_predict
from thick_agents.nn.metrics import to_floats


# ------------------------------------------------------------------------------ policies
class OneHotDist:
    """Categorical over ``A`` actions from logits ``(..., A)``; samples are straight-through
    one-hots ``(..., A)``."""

    def __init__(self, logits: torch.Tensor):
        self.logits = logits.log_softmax(-1)

    def sample(self) -> torch.Tensor:
        return onehot_st(self.logits.unsqueeze(-2), True).squeeze(-2)

    def mode(self) -> torch.Tensor:
        return onehot_st(self.logits.unsqueeze(-2), False).squeeze(-2)

    def log_prob(self, action: torch.Tensor) -> torch.Tensor:
        return (action * self.logits).sum(-1)

    def entropy(self) -> torch.Tensor:
        return -(self.logits.exp() * self.logits).sum(-1)

    def entropy_per_dim(self) -> torch.Tensor:
        """``(..., 1)``: one action dimension (``EntropyBonus``)."""
        return self.entropy().unsqueeze(-1)

    def entropy_bounds(self) -> tuple[float, float]:
        """The entropy's range per dimension: 0 (one action) to log A (uniform)."""
        return 0.0, math.log(self.logits.shape[-1])


class TruncNormalDist:
    """Normal(mean, std) truncated to [-1, 1] per action dimension (DreamerV2 ``trunc_normal``),
    reparameterised by the inverse CDF; log-prob and entropy summed over the action dims."""

    def __init__(self, mean: torch.Tensor, std: torch.Tensor, low: float = -1.0, high: float = 1.0,
                 min_std: float = 0.1):
        self.mean, self.std, self.low, self.high, self.min_std = mean, std, low, high, min_std
        self.alpha = (low - mean) / std
        self.beta = (high - mean) / std
        self.cdf_a = torch.special.ndtr(self.alpha)
        self.Z = (torch.special.ndtr(self.beta) - self.cdf_a).clamp(min=1e-8)

    def sample(self) -> torch.Tensor:
        u = torch.rand_like(self.mean)
        p = (self.cdf_a + u * self.Z).clamp(1e-6, 1 - 1e-6)
        x = self.mean + self.std * torch.special.ndtri(p)
        return x.clamp(self.low + 1e-6, self.high - 1e-6)

    def mode(self) -> torch.Tensor:
        return self.mean.clamp(self.low, self.high)

    def log_prob(self, x: torch.Tensor) -> torch.Tensor:
        y = (x - self.mean) / self.std
        lp = -0.5 * y ** 2 - 0.5 * math.log(2 * math.pi) - self.std.log() - self.Z.log()
        return lp.sum(-1)

    def entropy(self) -> torch.Tensor:
        return self.entropy_per_dim().sum(-1)

    def entropy_per_dim(self) -> torch.Tensor:
        """``(..., A)``: the entropy of each action dimension."""
        phi = lambda v: torch.exp(-0.5 * v ** 2) / math.sqrt(2 * math.pi)  # noqa: E731
        return (0.5 * math.log(2 * math.pi * math.e) + self.std.log() + self.Z.log()
                + (self.alpha * phi(self.alpha) - self.beta * phi(self.beta)) / (2 * self.Z))

    def entropy_bounds(self) -> tuple[float, float]:
        """The entropy's range per dimension: centred at the smallest std (``min_std``) to the
        uniform distribution's log(high - low)."""
        return _narrowest_entropy(float(self.min_std), self.low, self.high), math.log(self.high - self.low)


@functools.lru_cache(maxsize=None)
def _narrowest_entropy(min_std: float, low: float, high: float) -> float:
    """The entropy of the centred truncated normal at ``min_std``: computed once per bounds (one
    host read), not once per actor update."""
    return float(TruncNormalDist(torch.zeros(()), torch.tensor(min_std), low, high).entropy_per_dim())


class Actor(nn.Module):
    """π(a | s) on features ``(..., F)`` -> a ``OneHotDist`` or ``TruncNormalDist`` over ``(..., A)``."""

    def __init__(self, feat_dim: int, action_dim: int, dist: str, layers: int, units: int, min_std: float,
                 init_std: float):
        super().__init__()
        self.dist, self.min_std, self.init_std = dist, min_std, init_std
        self.entropy_dims = 1 if dist == "onehot" else action_dim      # EntropyBonus's scales
        self.net = MLP(feat_dim, action_dim if dist == "onehot" else 2 * action_dim, layers, units)

    def forward(self, feat: torch.Tensor):
        return self.dist_from(self.net(feat))

    def dist_from(self, out: torch.Tensor):
        """The distribution for the network's raw output ``out`` (``self.net(feat)``)."""
        if self.dist == "onehot":
            return OneHotDist(out)
        mean, std = out.chunk(2, -1)
        return TruncNormalDist(torch.tanh(mean), 2 * torch.sigmoid((std + self.init_std) / 2) + self.min_std,  # DreamerV2
                               min_std=self.min_std)


def _critic(in_dim: int, layers: int, units: int, init: str) -> tuple[nn.Module, nn.Module]:
    net = initialise(MLP(in_dim, 1, layers, units), init)
    slow = copy.deepcopy(net).requires_grad_(False)
    return net, slow


def _start_coarse_logits(posts: dict) -> torch.Tensor:
    """The coarse-prior logits of the imagination's start states (the posteriors of
    ``wm.observe`` carry them), flattened to ``(N, n_cat, n_cls)``."""
    if "coarse_logits" not in posts:
        raise ValueError("long_critic_input='coarse_prior' needs start states with 'coarse_logits' (the posteriors "
                         "of a C-RSSM's observe); pass those, or set long_critic_input='precise'")
    return posts["coarse_logits"].detach().flatten(0, 1)


def _flatten_starts(posts: dict, is_terminal: torch.Tensor | None):
    start = {k: v.detach().flatten(0, 1) for k, v in posts.items()}
    term = None if is_terminal is None else torch.as_tensor(is_terminal).reshape(-1)
    return start, term


# --------------------------------------------------------------------------- actor-critic
class ActorCritic(nn.Module):
    """Actor π, critic v_ξ (+ slow copy) and, if ``thick``, the long-horizon critic v_χ on coarse
    features [c, z] (+ slow copy), each with its own Adam optimiser.

    feat_dim: size of s = [c, h, z]; coarse_feat_dim: size of [c, z] (needed when ``thick``).
    actor: a policy module to use instead of ``Actor`` (features -> a distribution with ``sample``,
    ``mode``, ``log_prob``, ``entropy``), e.g. Director's manager over its skill codes.
    """

    def __init__(self, feat_dim: int, action_dim: int, discrete: bool, cfg: BehaviorConfig | dict | None = None,
                 thick: bool = False, coarse_feat_dim: int | None = None, actor: nn.Module | None = None, *,
                 optim: OptimConfig | None = None, max_delta: float | None = None):
        super().__init__()
        cfg = cfg if isinstance(cfg, BehaviorConfig) else BehaviorConfig.from_dict(cfg)
        self.optim = optim = optim if optim is not None else OptimConfig()
        # Δτ̂ clamped to [1, max_delta]: the replay window length (None: the default seq_len)
        self.max_delta = float(DataConfig().seq_len if max_delta is None else max_delta)
        self.cfg, self.action_dim, self.discrete, self.thick = cfg, action_dim, discrete, thick
        dist = cfg.actor_dist if cfg.actor_dist != "auto" else ("onehot" if discrete else "trunc_normal")
        self.actor_grad = cfg.actor_grad if cfg.actor_grad != "auto" else ("reinforce" if discrete else "dynamics")
        if discrete and dist != "onehot":
            raise ValueError("a discrete action space needs actor_dist='onehot'")
        if self.actor_grad == "all_actions" and not discrete:
            raise ValueError("actor_grad='all_actions' sums over the actions: it needs a discrete action space "
                             "(continuous actions: 'dynamics')")
        self.actor = actor if actor is not None else Actor(feat_dim, action_dim, dist, cfg.actor_layers,
                                                           cfg.actor_units, cfg.actor_min_std, cfg.actor_init_std)
        initialise(self.actor, optim.init)
        self.critic, self.slow_critic = _critic(feat_dim, cfg.critic_layers, cfg.critic_units, optim.init)
        opt = lambda params, lr: adam_for(params, lr, optim)  # noqa: E731
        self.actor_opt = opt(self.actor.parameters(), cfg.actor_lr)
        self.critic_opt = opt(self.critic.parameters(), cfg.critic_lr)
        self.long_critic = self.slow_long_critic = self.long_critic_opt = None
        if thick:
            if coarse_feat_dim is None:
                raise ValueError("thick=True needs coarse_feat_dim (size of [c, z])")
            self.long_critic, self.slow_long_critic = _critic(coarse_feat_dim, cfg.lh_critic_layers, cfg.lh_critic_units,
                                                              optim.init)
            self.long_critic_opt = opt(self.long_critic.parameters(), cfg.lh_critic_lr)
        self.return_norm = ReturnNorm(cfg.return_norm)      # none (DreamerV2): the identity
        self.entropy_bonus = EntropyBonus(cfg.actor_ent, cfg.actor_ent_target,   # 0: DreamerV2's fixed scale
                                          getattr(self.actor, "entropy_dims", 1))
        self.register_buffer("updates", torch.zeros((), dtype=torch.long))
        self._updates_host = None  # (buffer, its _version, its value): ``updates`` known on the host

    @classmethod
    def for_world_model(cls, wm, thick: bool | None = None, cfg: BehaviorConfig | dict | None = None,
                        **overrides) -> "ActorCritic":
        """Sizes from a ``ThickWorldModel``; ``thick`` defaults to whether it has a high level;
        ``cfg`` defaults to the world model's ``behavior`` section, with ``overrides``; the
        optimisers follow its ``optim`` section and Δτ̂ is clamped to its replay window."""
        thick = (wm.high_level is not None) if thick is None else thick
        if thick and wm.high_level is None:
            raise ValueError("thick=True needs a world model with a high level (use_context=True)")
        base = wm.cfg.behavior if cfg is None else cfg if isinstance(cfg, BehaviorConfig) else BehaviorConfig.from_dict(cfg)
        ac = cls(wm.rssm.feat_dim, wm.action_dim, wm.discrete, base.replace(**overrides), thick,
                 wm.rssm.coarse_feat_dim, optim=wm.cfg.optim, max_delta=wm.cfg.data.seq_len)
        return ac.to(wm.device)

    # ---------------------------------------------------------------------------- policy
    @torch.no_grad()
    def act(self, feat: torch.Tensor, deterministic: bool = False) -> torch.Tensor:
        """Action ``(..., A)`` for features ``(..., F)``: one-hot (discrete) or in [-1, 1]."""
        dist = self.actor(feat)
        return dist.mode() if deterministic else dist.sample()

    # ------------------------------------------------------------------------ imagination
    def imagine(self, wm, start_posts: dict, is_terminal: torch.Tensor | None = None,
                grad: bool = False) -> dict[str, torch.Tensor]:
        """Roll out H = ``cfg.imag_horizon`` prior steps with the actor from every state of
        ``start_posts`` (dict of ``(B, T, ...)``, detached here). ``is_terminal (B, T)`` replaces
        the predicted discount of the starts (DreamerV2). ``grad=True`` keeps the graph through
        the dynamics (for dynamics backprop), and every imagined action a_0..a_{H-1} is then sampled
        with its gradient to the actor's weights; the actor's input is always detached.

        Returns ``feat (N, H+1, F)``, ``coarse_feat (N, H+1, C+Z)`` (v_χ's training input, see
        ``long_critic_input``), ``c``, ``z``, ``action (N, H, A)``, ``reward``, ``discount``
        (γ̂_t = γ · P(continue), or γ without a discount head) and ``weight`` (Π_{k<t} γ̂_k)
        ``(N, H+1)``; N = B·T. With the built-in :class:`Actor` also ``actor_out (N, H-1, ·)``:
        the actor's raw output on s_0..s_{H-2}, the states its loss is taken on, with a graph to
        the actor's weights only, so ``train_step`` needs no second actor pass over them.
        """
        cfg, rssm = self.cfg, wm.rssm
        keep_out = isinstance(self.actor, Actor) and torch.is_grad_enabled()
        outs = []
        with torch.set_grad_enabled(grad):
            state, term = _flatten_starts(start_posts, is_terminal)
            states, actions = [state], []
            feats = [rssm.features(state)]
            for t in range(cfg.imag_horizon):  # the imagination recurrence
                if keep_out and t < cfg.imag_horizon - 1:
                    with torch.enable_grad():      # the actor's weights only: its input is detached
                        out = self.actor.net(feats[-1].detach())
                    outs.append(out)
                    # dynamics backprop: a_t carries its gradient to the actor's weights (straight-through
                    # one-hot or the reparameterised truncated normal), as DreamerV2's imagine samples
                    # policy(sg(feat)); REINFORCE needs no graph through the action
                    a = self.actor.dist_from(out if grad else out.detach()).sample()
                else:
                    a = self.actor(feats[-1].detach()).sample()
                state = rssm.img_step(state, a, coarse=False)
                states.append(state)
                actions.append(a)
                feats.append(rssm.features(state))
            # s = [c, h, z] of every step, built once; only c and z are needed separately
            feat = torch.stack(feats, 1)
            seq = {k: torch.stack([s[k] for s in states], 1) for k in ("c", "z")}
            out = wm.heads.scalars(feat)                                                  # Eq. 7
            disc = cfg.discount * out["discount"] if "discount" in out else torch.full_like(out["reward"], cfg.discount)
            if term is not None:
                first = cfg.discount * (1.0 - term.to(disc.dtype, copy=False).to(disc.device))
                disc = torch.cat([first[:, None], disc[:, 1:]], 1)
            weight = torch.cumprod(torch.cat([torch.ones_like(disc[:, :1]), disc[:, :-1]], 1), 1).detach()
            action = torch.stack(actions, 1)
            coarse = seq
            if self.thick and cfg.long_critic_input == "coarse_prior":
                coarse = {"c": seq["c"], "z": self._coarse_prior_sample(rssm, _start_coarse_logits(start_posts), seq, action)}
            traj = {"feat": feat, "coarse_feat": rssm.coarse_features(coarse), "c": seq["c"], "z": seq["z"],
                    "action": action, "reward": out["reward"], "discount": disc, "weight": weight}
            if outs:
                with torch.enable_grad():
                    traj["actor_out"] = torch.stack(outs, 1)
            return traj

    @staticmethod
    @torch.no_grad()
    def _coarse_prior_sample(rssm, start_logits: torch.Tensor, seq: dict, action: torch.Tensor) -> torch.Tensor:
        """ẑ^c_t ~ p^c(a_{t-1}, c_t, z_{t-1}) (Eq. 5) for every imagined state, ``(N, H+1, n_cat,
        n_cls)``: t = 0 from the start posteriors' coarse-prior logits, t >= 1 in one batched call
        over the roll-out (the coarse prior reads only a_{t-1}, c_t and z_{t-1})."""
        logits = rssm.coarse_prior(action, seq["c"][:, 1:], seq["z"][:, :-1])
        return onehot_st(torch.cat([start_logits[:, None], logits], 1), True)

    @torch.no_grad()
    def long_value(self, wm, traj: dict, float_metrics: bool = True) -> tuple[torch.Tensor, dict]:
        """V^long (Eq. 19) for the imagined states s_0..s_{H-1} of ``traj`` -> ``(N, H)``, with one
        temporal abstract prediction each (Alg. 1, Â sampled from the prior P_θ) and the slow v_χ.
        Δτ̂ is drawn with ``abstract_sample`` where the high level's Δτ head is a distribution (the
        release's ``thick_imagine``), then clamped to [1, max_delta]; ``long_discount`` picks what
        is raised to Δτ̂: γ (Eq. 19) or the coarse discount head's γ̂^c_τ (the release). The metrics
        are python floats, or detached 0-d tensors with ``float_metrics=False``."""
        cfg = self.cfg
        # (N, H, ...) views: the high level's first concatenation packs them into (N, H, C + Z) rows,
        # the same rows, in the same order, as flattening the starts to (N·H, ...) first
        c, z = traj["c"][:, :-1].detach(), traj["z"][:, :-1].detach()
        N, H = c.shape[:2]
        A = onehot_st(wm.high_level.prior_logits(c, z).unsqueeze(-2), True).squeeze(-2)  # Alg. 1 line 2
        out = abstract_predict(wm, c, z, A, sample=cfg.abstract_sample)                 # Alg. 1 lines 3-9
        dt = out["delta"].clamp(1.0, self.max_delta)
        disc = cfg.discount * out["discount"] if "discount" in out else torch.full_like(out["reward"], cfg.discount)
        v = self.slow_long_critic(torch.cat([out["c"], out["z"].flatten(-2)], -1)).squeeze(-1)
        # Eq. 19's γ^Δτ̂ (paper), or the coarse head's γ̂^c_τ raised to Δτ̂ (long_discount='coarse_head', release)
        base = disc if cfg.long_discount == "coarse_head" else None
        v_long = long_horizon_value(out["reward_gamma"], dt, out["reward"], disc, v, cfg.discount,
                                    step_discount=base)                                        # Eq. 19
        mets = {"delta_mean": dt.mean(), "long_value_slow": v.mean(), "hl_reward_gamma": out["reward_gamma"].mean()}
        return v_long.reshape(N, H), (to_floats(mets) if float_metrics else mets)

    # --------------------------------------------------------------------------- training
    def replay_targets(self, wm, posts: dict, reward: torch.Tensor, is_first: torch.Tensor,
                       is_terminal: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """λ-returns of the replay windows themselves (DreamerV3's replay value loss, beyond
        DreamerV2): the rewards the env gave (``reward (B, T)``, already transformed as the reward
        head's targets) bootstrapped with the slow critic on the posteriors ``posts``.
        Returns the features ``(B, T-1, F)`` of s_0..s_{T-2}, their targets and their weights: 0
        where a window crosses into another episode without a termination (a time limit), the
        target there being the slow critic's own value; a termination cuts the return (V_t = r_t)."""
        cfg = self.cfg
        with torch.no_grad():
            feat = wm.rssm.features({k: v.detach() for k, v in posts.items()})
            v_slow = self.slow_critic(feat).squeeze(-1)                                       # (B, T)
            term = is_terminal.to(feat.dtype)
            cut = (is_first[:, 1:] & ~is_terminal[:, :-1]).to(feat.dtype)     # a boundary, not a termination
            r = reward[:, :-1] * (1 - cut) + v_slow[:, :-1] * cut
            disc = cfg.discount * (1 - term[:, :-1]) * (1 - cut)
            target = lambda_return(r, v_slow, disc, cfg.lambda_)                                # Eq. 33 on data
        return feat[:, :-1], target, 1 - cut

    def train_step(self, wm, posts: dict, is_terminal: torch.Tensor | None = None,
                   reward_fn=None, traj: dict | None = None, replay: dict | None = None) -> dict[str, float]:
        """One actor and critic update from the posteriors ``posts`` (dict of ``(B, T, ...)``, e.g.
        from ``wm.observe``). Returns logging metrics (``ac/...``, python floats), gathered as 0-d
        tensors and converted once at the end (one host synchronisation on an accelerator).
        ``reward_fn(traj) -> (N, H+1)`` replaces the reward head's r̂_t (e.g. Plan2Explore's
        intrinsic reward; DreamerV2's ``reward_fn`` argument). ``traj``: a trajectory in ``imagine``'s
        format (``feat``, ``action``, ``reward``, ``discount``, ``weight``) to learn from instead of
        imagining one with this actor (Director's worker and manager; ``posts`` is then unused).
        ``replay``: ``reward``, ``is_first``, ``is_terminal`` ``(B, T)`` of the window ``posts`` came
        from; with ``critic_replay_scale > 0`` v_ξ also regresses the window's own λ-returns
        (:meth:`replay_targets`), in the same step as its imagination loss."""
        cfg = self.cfg
        dyn = self.actor_grad in ("dynamics", "both")
        traj = self.imagine(wm, posts, is_terminal, grad=dyn) if traj is None else dict(traj)
        if reward_fn is not None:
            with torch.set_grad_enabled(dyn):
                traj["reward"] = reward_fn(traj)
        feat, weight = traj["feat"], traj["weight"]
        with torch.set_grad_enabled(dyn):
            v_slow = self.slow_critic(feat).squeeze(-1)                                        # (N, H+1)
            v_lam = lambda_return(traj["reward"][:, :-1], v_slow, traj["discount"][:, :-1], cfg.lambda_)  # Eq. 33
        mets: dict[str, torch.Tensor | float] = {}
        if self.thick:
            v_long, lmets = self.long_value(wm, traj, float_metrics=False)                     # Eq. 19
            target = mix_values(v_lam.detach(), v_long, cfg.value_balance)                     # Eq. 20
            mets.update({f"ac/{k}": val for k, val in lmets.items()})
            mets["ac/v_long"] = v_long.mean()
            actor_target = mix_values(v_lam, v_long, cfg.value_balance) if cfg.actor_target == "mixed" else v_lam
        else:
            target, actor_target = v_lam.detach(), v_lam

        # actor: DreamerV2 objective on s_0..s_{H-2}, advantage V(s_{t+1}) - v_slow(s_t)
        if "actor_out" in traj:          # computed by imagine on these states: no second forward pass
            dist = self.actor.dist_from(traj["actor_out"])
        else:
            dist = self.actor(feat[:, :-2].detach())
        # return_norm (beyond DreamerV2): the dynamics objective or the REINFORCE advantage; with
        # actor_grad "both" only the REINFORCE part (its dynamics share stays raw)
        if self.actor_grad == "dynamics":
            objective = self.return_norm(actor_target[:, 1:], actor_target)
        elif self.actor_grad == "all_actions":
            # Σ_a π(a|s_t) (Q(s_t, a) − Σ_b π(b|s_t) Q(s_t, b)) with Q(s_t, a) = v_slow(s'_a), s'_a one prior
            # step from s_t with a: the expectation of REINFORCE's A_t = V(s_{t+1}) − v(s_t) over the
            # actions (v_ξ regresses V^λ, which includes the reward of arriving in a state), without
            # its sampling noise ("mean actor-critic", Allen et al. 2017). For THICK v_ξ carries V^long
            # through its ψ-mixed target (Eq. 21); V^long itself is not looked ahead.
            probs = dist.logits.exp()
            q = self.lookahead_values(wm, traj)                                                # (N, H-1, A)
            adv = self.return_norm(q - (probs.detach() * q).sum(-1, keepdim=True), actor_target)
            objective = (probs * adv).sum(-1)
        else:
            adv = self.return_norm((actor_target[:, 1:] - v_slow[:, :-2]).detach(), actor_target)
            objective = dist.log_prob(traj["action"][:, :-1].detach()) * adv
            if self.actor_grad == "both":
                objective = cfg.actor_grad_mix * actor_target[:, 1:] + (1 - cfg.actor_grad_mix) * objective
        bonus, ent = self.entropy_bonus(dist)       # actor_ent · H, or the adaptive scales (entropy.py)
        actor_loss = -(weight[:, :-2] * (objective + bonus)).mean()
        params = list(self.actor.parameters())
        grads = torch.autograd.grad(actor_loss, params)  # only the actor: no .grad on the world model
        for p, g in zip(params, grads):
            p.grad = g
        mets["ac/actor_grad_norm"] = nn.utils.clip_grad_norm_(params, self.optim.grad_clip)
        self.actor_opt.step()
        self.actor_opt.zero_grad(set_to_none=True)

        # critics: Eq. 21 for v_ξ on s and v_χ on [c, z], targets sg(V), cumulative-discount weights
        w, tgt = weight[:, :-1], target.detach()
        extra = None
        if replay is not None and cfg.critic_replay_scale > 0:
            r_feat, r_tgt, r_w = self.replay_targets(wm, posts, replay["reward"], replay["is_first"],
                                                     replay["is_terminal"])
            extra = (r_feat, r_tgt, r_w, cfg.critic_replay_scale)
            mets["ac/replay_target"] = r_tgt.mean()
        fits = [(self.critic, self.critic_opt, feat[:, :-1], "critic", extra)]
        if self.thick:
            fits.append((self.long_critic, self.long_critic_opt, traj["coarse_feat"][:, :-1], "long_critic", None))
        self._regress(fits, tgt, w, mets)
        updates = self._update_slow()
        mets.update({"ac/actor_loss": actor_loss.detach(), "ac/actor_ent": ent.detach().mean(),
                     "ac/v_lambda": v_lam.detach().mean(), "ac/target": tgt.mean(),
                     "ac/critic_slow": v_slow.detach().mean(),
                     "ac/imag_reward": traj["reward"].detach().mean(),
                     "ac/imag_discount": traj["discount"].detach().mean(),
                     "ac/updates": float(updates)})
        if self.entropy_bonus.adaptive:
            mets["ac/actor_ent_scale"] = self.entropy_bonus.scale.mean()
        return to_floats(mets)   # one conversion for the whole step

    @torch.no_grad()
    def lookahead_values(self, wm, traj: dict) -> torch.Tensor:
        """``(N, H-1, A)``: v_slow of one prior step from each of s_0..s_{H-2} with each of the A
        one-hot actions (one batched ``img_step``; ẑ sampled as in imagination)."""
        rssm, A = wm.rssm, self.action_dim
        N, T = traj["feat"].shape[0], traj["feat"].shape[1] - 2
        states = {"c": traj["c"], "h": traj["feat"][..., rssm.C:rssm.C + rssm.H], "z": traj["z"]}   # feat = [c, h, z]
        start = {k: v[:, :T].flatten(0, 1).repeat_interleave(A, 0) for k, v in states.items()}
        eye = torch.eye(A, device=traj["feat"].device, dtype=traj["feat"].dtype)
        nxt = rssm.img_step(start, eye.repeat(N * T, 1), coarse=False)
        return self.slow_critic(rssm.features(nxt)).view(N, T, A)

    def _regress(self, fits: list, target, w, mets) -> None:
        """One step of each critic in ``fits`` (``(net, optimiser, inputs, name, extra)``) on the
        targets ``target`` with weights ``w`` (Eq. 21). ``extra``: ``(x, target, weight, scale)`` of a
        second regression of that critic in the same step, or None. ``critic_clip: joint`` clips the
        critics' gradients by one global norm over all of them (the release's one critic optimiser;
        both ``*_grad_norm`` metrics are then that norm), ``separate`` each critic's by its own."""
        losses = []
        for net, opt, x, name, extra in fits:
            v = net(x.detach()).squeeze(-1)
            loss = (w * 0.5 * (v - target) ** 2).mean()                                        # Eq. 21
            if extra is not None:
                ex, et, ew, scale = extra
                loss = loss + scale * (ew * 0.5 * (net(ex).squeeze(-1) - et) ** 2).mean()
            opt.zero_grad(set_to_none=True)
            losses.append(loss)
            mets[f"ac/{name}"] = v.detach().mean()
            mets[f"ac/{name}_loss"] = loss.detach()
        clip = self.optim.grad_clip
        if self.cfg.critic_clip == "joint":
            torch.stack(losses).sum().backward()       # the critics share no weights: each gets its own gradient
            norm = nn.utils.clip_grad_norm_([p for net, *_ in fits for p in net.parameters()], clip)
            for *_, name, _ in fits:
                mets[f"ac/{name}_grad_norm"] = norm
        else:
            for (net, _, _, name, _), loss in zip(fits, losses):
                loss.backward()
                mets[f"ac/{name}_grad_norm"] = nn.utils.clip_grad_norm_(net.parameters(), clip)
        for _, opt, *_ in fits:
            opt.step()
            opt.zero_grad(set_to_none=True)

    @torch.no_grad()
    def _count_update(self) -> int:
        """``updates += 1``; returns the new count, kept on the host too, so that the count is
        read from the device only when it was set from outside (a new or loaded module, an
        in-place change), which the buffer's identity and version counter tell."""
        u, known = self.updates, self._updates_host
        n = known[2] if known is not None and known[0] is u and known[1] == u._version else int(u)
        u += 1
        self._updates_host = (u, u._version, n + 1)
        return n + 1

    @torch.no_grad()
    def _update_slow(self) -> int:
        """Slow copies ← fraction · critic + (1 - fraction) · slow, after every
        ``slow_target_update``-th update (Suppl. D.4); they start as exact copies. Returns the
        number of updates so far."""
        updates = self._count_update()
        if updates % self.cfg.slow_target_update:
            return updates
        mix = self.cfg.slow_target_fraction
        pairs = [(self.critic, self.slow_critic)]
        if self.thick:
            pairs.append((self.long_critic, self.slow_long_critic))
        for src, dst in pairs:
            for s, d in zip(src.parameters(), dst.parameters()):
                d.mul_(1 - mix).add_(mix * s)
        return updates
