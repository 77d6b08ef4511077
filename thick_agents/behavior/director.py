"""Director's hierarchical behaviour on a flat world model (Hafner, Lee, Fischer, Abbeel 2022,
"Deep Hierarchical Planning from Pixels"; defaults from the public release danijar/director,
``embodied/agents/director/configs.yaml`` and ``hierarchy.py``, whose keys are named at their lines).

Three learned parts, all on the deterministic state h of the world model (``deter``):

- ``GoalAutoencoder``: encoder h -> 8 categoricals of 8 classes (the skill code), decoder
  skill -> goal state ĝ in h-space, KL of the code to the uniform prior, trained on replay
  states (``vae_replay``). With the release's defaults it is not conditioned on a context
  (``goal_decoder.inputs: [skill]``), so neither is it here.
- the manager: an actor-critic over skill codes, acting every K = ``skill_duration`` steps on
  [h, z]; rewarded by the world model's extrinsic reward and the exploration reward = the goal
  autoencoder's reconstruction error of the state (``expl_rew: adver``, ``adver_impl: squared``),
  with weights ``manager_rews`` (extr 1.0, expl 0.1);
- the worker: an actor-critic on [h, z, goal], rewarded by the max-cosine similarity of goal and
  state (``goal_reward: cosine_max``, ``worker_rews: {goal: 1.0}``).

Training (``jointly: new``): one imagined roll-out of ``director_horizon`` steps (16) in which
the manager proposes a goal every K steps and the worker acts; it is cut into K+1-state worker
pieces, each bootstrapped with its own goal (``split_traj``), and into an abstract manager
trajectory of every K-th state with each segment's rewards averaged (``abstract_traj``). Both
actor-critics are ``ActorCritic``s of this toolkit trained on those trajectories.

Choices (this toolkit's, where it differs from the release): both actor-critics follow
``ActorCritic``'s DreamerV2 conventions (a fixed entropy scale ``actor_ent``, no return /
advantage normalisation, the reward r̂_t is that of *arriving* in s_t, so the actor learns from
H-1 of H decisions: with H = 16, K = 8 the manager's first skill of each roll-out); the manager
has one critic on the weighted reward extr + 0.1 expl instead of one critic per reward: without
the release's per-critic return normalisation the two are the same target (λ-returns are linear in
the reward). The segment discount is γ · Π P(continue) per abstract step (the release's
``abstract_traj``). The worker's pieces keep the roll-out's cumulative discount weights, unless
``worker_termination="absorbing"`` (beyond the release; :func:`absorbing_returns`) makes a final
state pay its goal reward on every later step: with the release's cut, a goal that ends the episode
is worth less than circling near it. ``return_norm`` (``ActorCritic``) gives both actor-critics
the release's advantage standardisation (``advantage_std``) or DreamerV3's return scale.
"""
from __future__ import annotations

import math

import torch
from torch import nn

from thick_agents.behavior.actor_critic import ActorCritic, OneHotDist
from thick_agents.config import OptimConfig
from thick_agents.nn.distributions import onehot_st
from thick_agents.nn.mlp import MLP
from thick_agents.nn.init import initialise
from thick_agents.nn.optim import adam_for
from thick_agents.nn.metrics import to_floats


def cosine_max(goal: torch.Tensor, state: torch.Tensor, eps: float = 1e-12) -> torch.Tensor:
    """The worker's reward ``goal_reward: cosine_max``: (g · s) / max(|g|, |s|)^2 over the last
    axis, ``(..., D)`` x ``(..., D)`` -> ``(...)``. It is the cosine similarity scaled by
    min(|g|, |s|) / max(|g|, |s|): 1 only when s equals g, lower for a longer or shorter s."""
    norm = torch.maximum(goal.norm(dim=-1, keepdim=True) + eps, state.norm(dim=-1, keepdim=True) + eps)
    return ((goal / norm) * (state / norm)).sum(-1)


class SkillDist:
    """``G`` independent categoricals of ``C`` classes from logits ``(..., G, C)``; samples and
    actions are flat one-hot codes ``(..., G*C)`` (the manager's ``skill_shape [8, 8]``),
    log-probabilities and entropies summed over the categoricals."""

    def __init__(self, logits: torch.Tensor):
        self.groups = OneHotDist(logits)

    def sample(self) -> torch.Tensor:
        return self.groups.sample().flatten(-2)

    def mode(self) -> torch.Tensor:
        return self.groups.mode().flatten(-2)

    def log_prob(self, skill: torch.Tensor) -> torch.Tensor:
        return self.groups.log_prob(skill.unflatten(-1, self.groups.logits.shape[-2:])).sum(-1)

    def entropy(self) -> torch.Tensor:
        return self.groups.entropy().sum(-1)

    def entropy_per_dim(self) -> torch.Tensor:
        """``(..., G)``: one entropy per categorical (the release's ``actent_perdim``)."""
        return self.groups.entropy()

    def entropy_bounds(self) -> tuple[float, float]:
        return self.groups.entropy_bounds()


class SkillActor(nn.Module):
    """The manager's policy: features ``(..., F)`` -> ``SkillDist`` over ``G`` x ``C`` skill codes."""

    def __init__(self, feat_dim: int, groups: int, classes: int, layers: int, units: int):
        super().__init__()
        self.shape = (groups, classes)
        self.entropy_dims = groups                  # EntropyBonus: a scale per categorical (actent_perdim)
        self.net = MLP(feat_dim, groups * classes, layers, units)

    def forward(self, feat: torch.Tensor) -> SkillDist:
        return SkillDist(self.net(feat).unflatten(-1, self.shape))


class GoalAutoencoder(nn.Module):
    """Director's goal VAE over h ``(..., D)``: ``encode`` -> logits ``(..., G, C)``, ``decode``
    a flat one-hot code ``(..., G*C)`` -> goal ``(..., D)``. Loss = Σ_d (dec - h)^2 (``goal_decoder``
    ``dist: mse``, summed) + β · KL(q(code | h) || uniform) (``goal_kl``), β adapted towards a KL
    of ``kl_target`` (``encdec_kl: {impl: mult, target: 10, min: 1e-5, max: 1}``, velocity 0.1,
    tolerance 10 %), starting at 1."""

    def __init__(self, deter_dim: int, groups: int, classes: int, layers: int, units: int, lr: float,
                 kl_target: float, optim: OptimConfig):
        """``optim``: the agent's ``optim`` section (Adam's settings, the clip, the initialisation)."""
        super().__init__()
        self.shape, self.kl_target, self.grad_clip = (groups, classes), kl_target, optim.grad_clip
        self.enc = MLP(deter_dim, groups * classes, layers, units)           # goal_encoder
        self.dec = MLP(groups * classes, deter_dim, layers, units)           # goal_decoder
        initialise(self, optim.init)
        self.register_buffer("kl_scale", torch.ones(()))
        self.opt = adam_for(self.parameters(), lr, optim)   # encdec_opt

    def encode(self, h: torch.Tensor) -> torch.Tensor:
        return self.enc(h).unflatten(-1, self.shape)

    def decode(self, skill: torch.Tensor) -> torch.Tensor:
        return self.dec(skill)

    def kl_to_uniform(self, logits: torch.Tensor) -> torch.Tensor:
        """KL(Cat(logits) || uniform), summed over the categoricals: ``(..., G, C)`` -> ``(...)``."""
        logp = logits.log_softmax(-1)
        return (logp.exp() * (logp + math.log(self.shape[1]))).sum((-2, -1))

    @torch.no_grad()
    def novelty(self, h: torch.Tensor) -> torch.Tensor:
        """The manager's exploration reward: mean_d (dec(enc(h)) - h)^2 with a sampled code
        (``expl_rew: adver``, ``adver_impl: squared``), ``(..., D)`` -> ``(...)``."""
        code = onehot_st(self.encode(h), True).flatten(-2)
        return ((self.decode(code) - h) ** 2).mean(-1)

    def train_step(self, h: torch.Tensor) -> dict[str, torch.Tensor]:
        """One update on replay states ``h (N, D)`` (``train_vae_replay``); metrics as 0-d tensors."""
        h = h.detach()
        logits = self.encode(h)
        rec = ((self.decode(onehot_st(logits, True).flatten(-2)) - h) ** 2).sum(-1)
        kl = self.kl_to_uniform(logits)
        loss = (rec + self.kl_scale * kl).mean()
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        nn.utils.clip_grad_norm_(self.parameters(), self.grad_clip)
        self.opt.step()
        self.opt.zero_grad(set_to_none=True)
        with torch.no_grad():                                                # AutoAdapt "mult"
            mean_kl = kl.mean()
            up = (mean_kl > 1.1 * self.kl_target).float()
            down = (mean_kl < self.kl_target / 1.1).float()
            self.kl_scale.mul_(1.1 ** (up - down)).clamp_(1e-5, 1.0)
        return {"goal/rec": rec.detach().mean(), "goal/kl": mean_kl, "goal/kl_scale": self.kl_scale.clone()}


def absorbing_returns(reward: torch.Tensor, discount: torch.Tensor, weight: torch.Tensor,
                      gamma: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """A worker piece whose predicted terminations make the final state absorbing: the episode
    that ends in s_k stays there, so every later step pays s_k's reward. ``reward``, ``discount``
    (γ · P(continue after s_t)), ``weight`` ``(N, L)``. Returns the expected reward of each
    step, E_t = P(alive at t) r_t + Σ_{k<t} P(alive at k) P(s_k terminal) r_k, with the
    discount γ throughout and the weights of the piece's start times γ^t (nothing is cut any
    more). Without it a goal state that ends the episode is worth less than circling near it.
    E_t is linear in the rewards and keeps their graph (the worker's dynamics gradients, continuous
    actions); the termination probabilities and the weights carry none."""
    cont = (discount.detach() / gamma).clamp(0.0, 1.0)
    alive = torch.cumprod(torch.cat([torch.ones_like(cont[:, :1]), cont[:, :-1]], 1), 1)     # reached s_t
    ended = alive * (1 - cont) * reward                                                        # stopped in s_t
    absorbed = torch.cumsum(torch.cat([torch.zeros_like(ended[:, :1]), ended[:, :-1]], 1), 1)
    steps = torch.arange(reward.shape[1], device=reward.device, dtype=reward.dtype)
    return (alive * reward + absorbed, torch.full_like(discount, gamma),
            weight[:, :1].detach() * gamma ** steps)


def _strip(prefix: str, metrics: dict) -> dict:
    return {f"{prefix}/{k.removeprefix('ac/')}": v for k, v in metrics.items()}


class Hierarchy(nn.Module):
    """Manager, worker and goal autoencoder of Director on a flat ``ThickWorldModel`` ``wm``
    (see the module docstring); ``cfg`` is the agent's ``ThickConfig``, of which it keeps the
    ``director`` section (``self.cfg``) and γ."""

    def __init__(self, wm, cfg):
        super().__init__()
        self.cfg, self.gamma = cfg.director, cfg.behavior.discount     # this component's section, and γ
        dc, opt = cfg.director, cfg.optim
        F, D = wm.rssm.feat_dim, wm.rssm.H
        G, C = dc.skill_categoricals, dc.skill_classes
        self.skill_dim = G * C
        if cfg.behavior.actor_grad == "all_actions":
            raise ValueError("Director's worker cannot use actor_grad='all_actions' (its rewards and critic read the "
                             "manager's goal, which a one-step look-ahead of the flat critic does not): use "
                             "'reinforce' or 'dynamics'")
        norm = cfg.behavior.return_norm if dc.director_return_norm == "inherit" else dc.director_return_norm
        bcfg = cfg.behavior.replace(imag_horizon=dc.director_horizon, return_norm=norm)
        shared = dict(optim=opt, max_delta=cfg.data.seq_len)
        wcfg = bcfg.replace(actor_ent_target=dc.worker_ent_target)               # actent
        self.worker = ActorCritic(F + D, wm.action_dim, wm.discrete, wcfg, **shared)  # worker_inputs [deter, stoch, goal]
        mcfg = bcfg.replace(actor_dist="onehot", actor_grad="reinforce",           # manager_actent
                            actor_ent_target=dc.manager_ent_target,
                            actor_lr=dc.manager_actor_lr or bcfg.actor_lr)
        self.manager = ActorCritic(F, self.skill_dim, True, mcfg,               # manager_grad: reinforce
                                   actor=SkillActor(F, G, C, bcfg.actor_layers, bcfg.actor_units), **shared)
        self.goal_vae = GoalAutoencoder(D, G, C, dc.goal_vae_layers, dc.goal_vae_units, dc.goal_vae_lr,
                                        dc.goal_kl_target, opt)

    # ------------------------------------------------------------------------------ acting
    @torch.no_grad()
    def propose(self, feat: torch.Tensor, deterministic: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
        """The manager's skill code ``(N, G*C)`` for features ``(N, F)`` and its goal ``(N, D)``
        (the decoded code, ``Hierarchy.policy``)."""
        dist = self.manager.actor(feat)
        skill = dist.mode() if deterministic else dist.sample()
        return skill, self.goal_vae.decode(skill)

    def worker_input(self, feat: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        return torch.cat([feat, goal], -1)

    @torch.no_grad()
    def act(self, feat: torch.Tensor, goal: torch.Tensor, deterministic: bool = False) -> torch.Tensor:
        """The worker's model action ``(N, A)`` towards ``goal``."""
        return self.worker.act(self.worker_input(feat, goal), deterministic)

    # ------------------------------------------------------------------------- imagination
    def imagine(self, wm, start_posts: dict, is_terminal: torch.Tensor | None = None,
                grad: bool = False) -> dict[str, torch.Tensor]:
        """``director_horizon`` = H prior steps from every start state (dict of ``(B, T, ...)``),
        a new manager goal every K steps (``train_skill_duration``), worker actions towards it.
        Returns ``feat (N, H+1, F)``, ``h (N, H+1, D)``, ``action (N, H, A)``, ``skill (N, H/K, G*C)``,
        ``goal (N, H, D)`` (the goal of each step), ``reward``, ``discount``, ``weight`` ``(N, H+1)``
        as ``ActorCritic.imagine``; ``grad=True`` keeps the graph through the dynamics."""
        cfg, rssm = self.cfg, wm.rssm
        K, H = cfg.skill_duration, cfg.director_horizon
        with torch.set_grad_enabled(grad):
            state = {k: v.detach().flatten(0, 1) for k, v in start_posts.items()}
            feats, deters, actions, skills, goals = [rssm.features(state)], [state["h"]], [], [], []
            for t in range(H):  # the imagination recurrence
                if t % K == 0:
                    skill, goal = self.propose(feats[-1].detach())           # sg: goals are inputs
                    skills.append(skill)
                goals.append(goal)
                action = self.worker.actor(self.worker_input(feats[-1], goal).detach()).sample()
                state = rssm.img_step(state, action, coarse=False)
                actions.append(action)
                feats.append(rssm.features(state))
                deters.append(state["h"])
            feat = torch.stack(feats, 1)
            out = wm.heads.scalars(feat)
            disc = self.gamma * out["discount"] if "discount" in out else torch.full_like(out["reward"], self.gamma)
            if is_terminal is not None:
                term = torch.as_tensor(is_terminal, device=disc.device).reshape(-1).to(disc.dtype)
                disc = torch.cat([(self.gamma * (1.0 - term))[:, None], disc[:, 1:]], 1)
            weight = torch.cumprod(torch.cat([torch.ones_like(disc[:, :1]), disc[:, :-1]], 1), 1).detach()
            return {"feat": feat, "h": torch.stack(deters, 1), "action": torch.stack(actions, 1),
                    "skill": torch.stack(skills, 1), "goal": torch.stack(goals, 1), "reward": out["reward"],
                    "discount": disc, "weight": weight}

    def worker_traj(self, traj: dict) -> dict[str, torch.Tensor]:
        """The roll-out cut into pieces of K+1 states, one per goal, stacked on the batch axis
        (``split_traj``): ``feat`` = [s, goal] ``(J·N, K+1, F+D)``, ``action (J·N, K, A)``, reward =
        cosine_max(goal, h) of every state of the piece, bootstrapped against its own goal."""
        K, J = self.cfg.skill_duration, self.cfg.director_horizon // self.cfg.skill_duration
        piece = lambda x: torch.cat([x[:, j * K:j * K + K + 1] for j in range(J)], 0)  # noqa: E731
        goal = torch.cat([traj["goal"][:, j * K] for j in range(J)], 0).detach()
        goal = goal[:, None].expand(-1, K + 1, -1)
        reward = cosine_max(goal, piece(traj["h"]))                          # worker_rews.goal, cosine_max
        discount, weight = piece(traj["discount"]), piece(traj["weight"])
        if self.cfg.worker_termination == "absorbing":
            reward, discount, weight = absorbing_returns(reward, discount, weight, self.gamma)
        return {"feat": self.worker_input(piece(traj["feat"]), goal),
                "action": torch.cat([traj["action"][:, j * K:(j + 1) * K] for j in range(J)], 0),
                "reward": reward, "discount": discount, "weight": weight}

    def manager_traj(self, traj: dict) -> dict[str, torch.Tensor]:
        """Every K-th state (``abstract_traj``): ``feat (N, J+1, F)``, ``action`` = the skill codes
        ``(N, J, G*C)``; reward of abstract state j+1 = the mean over its segment of extr_weight · r̂ +
        expl_weight · novelty, each step weighted by P(no termination so far in the segment);
        discount γ · Π P(continue) over the segment."""
        cfg = self.cfg
        K, J, gamma = cfg.skill_duration, cfg.director_horizon // cfg.skill_duration, self.gamma
        with torch.no_grad():
            reward = (cfg.manager_extr_weight * traj["reward"]                        # manager_rews.extr
                      + cfg.manager_expl_weight * self.goal_vae.novelty(traj["h"]))  # manager_rews.expl
            cont = traj["discount"].detach() / gamma                                  # P(s_t not terminal)
            seg_r, seg_d = [reward[:, :1]], []
            for j in range(J):
                alive = torch.cumprod(cont[:, j * K:(j + 1) * K], 1)                  # to s_{jK+1..jK+K}
                seg_r.append((reward[:, j * K + 1:(j + 1) * K + 1] * alive).mean(1, keepdim=True))
                seg_d.append(gamma * alive[:, -1:])
            disc = torch.cat(seg_d + [traj["discount"][:, -1:].detach()], 1)
            weight = torch.cumprod(torch.cat([torch.ones_like(disc[:, :1]), disc[:, :-1]], 1), 1)
        return {"feat": traj["feat"][:, ::K].detach(), "action": traj["skill"].detach(),
                "reward": torch.cat(seg_r, 1), "discount": disc, "weight": weight}

    # ---------------------------------------------------------------------------- training
    def train_step(self, wm, posts: dict, is_terminal: torch.Tensor | None = None,
                   replay: dict | None = None) -> dict[str, float]:
        """One update of goal autoencoder (on the replay posteriors' h), worker and manager (on one
        joint imagined roll-out from those posteriors); metrics ``goal/...``, ``worker/...``,
        ``manager/...`` as python floats. ``replay`` (the replay value loss, ``critic_replay_scale``)
        has no meaning for the worker's goal rewards and the manager's skill-level returns: refused."""
        if replay is not None:
            raise ValueError("critic_replay_scale is for the DreamerV2 / THICK Dreamer critic; Director's worker "
                             "and manager critics learn in imagination only: leave it at 0")
        mets = self.goal_vae.train_step(posts["h"].flatten(0, -2))                  # vae_replay
        grad = self.worker.actor_grad in ("dynamics", "both")
        traj = self.imagine(wm, posts, is_terminal, grad=grad)
        wtraj, mtraj = self.worker_traj(traj), self.manager_traj(traj)
        mets.update(_strip("worker", self.worker.train_step(wm, posts, traj=wtraj)))
        mets.update(_strip("manager", self.manager.train_step(wm, posts, traj=mtraj)))
        mets["manager/goal_reward"] = wtraj["reward"][:, 1:].detach().mean()
        return to_floats(mets)
