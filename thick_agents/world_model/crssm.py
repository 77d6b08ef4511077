"""C-RSSM (Sec. 2.1, Eqs. 1-8); with ``use_context=False`` the flat DreamerV2 RSSM.

A latent state is a dict of tensors, batch first:

- ``c``      context ``(B, C)`` (``C = 0`` for the flat RSSM)
- ``h``      deterministic state ``(B, H)``
- ``z``      stochastic state, one-hot ``(B, n_cat, n_cls)`` (straight-through)
- ``logits`` logits of the distribution ``z`` was drawn from ``(B, n_cat, n_cls)``
  (posterior q for observed states, precise prior p^h for imagined ones)
- ``coarse_logits`` coarse prior p^c logits ``(B, n_cat, n_cls)`` (C-RSSM only)
- ``gate``   update gate Λ_t ``(B, C)`` (C-RSSM only)

``observe`` / ``imagine`` return the same keys with a time axis: ``(B, T, ...)``.
Action convention (DreamerV2): ``actions[:, t]`` is a_{t-1}, the action that led to step t
(zeros at the first step of an episode).
"""
from __future__ import annotations

import torch
from torch import nn

from thick_agents.config import WorldModelConfig, section_kwargs
from thick_agents.nn.distributions import onehot_st, skip_onehot_sample
from thick_agents.nn.gru import make_gru
from thick_agents.nn.mlp import MLP
from thick_agents.world_model.gatel0rd import GateL0RDCell

State = dict[str, torch.Tensor]


class CRSSM(nn.Module):
    """Context-specific RSSM.

    Components: coarse dynamics g (GateL0RD, Eq. 2), precise dynamics f (GRU, Eq. 3),
    posterior q(z | c, h, i) (Eq. 4), coarse prior p^c(ẑ | a, c, z_{t-1}) (Eq. 5) and precise
    prior p^h(ẑ | c, h) (Eq. 6).
    """

    def __init__(self, embed_dim: int, action_dim: int, *, context_dim: int, deter_dim: int,
                 stoch_categoricals: int, stoch_classes: int, hidden_dim: int, gate_noise: float, gate_layers: int,
                 use_context: bool, gate_input: str, coarse_prior_layers: int, gate_noise_always: bool,
                 gate_grad: str, gru: str, noise_free_changes: bool = False):
        """Every keyword but ``noise_free_changes`` is the ``world_model`` field of its name
        (``from_config`` builds one from that section; ``thick_agents.config`` documents each and
        holds their defaults). ``gate_input``: what the GateL0RD cell reads besides c_{t-1}: ``"embedding"`` (the
        release: the ``elu(Linear([a_{t-1}, z_{t-1}]))`` embedding that also feeds the GRU, which
        then reads ``[embedding, c_t]``) or ``"raw"`` (the one-hot z_{t-1} and a_{t-1} themselves;
        the GRU then reads ``elu(Linear([a, c, z]))``). ``coarse_prior_layers``: depth of p^c
        (Eq. 5): ``L > 0`` is the release's ``L`` hidden layers on ``[a, c, z_{t-1}]`` to a
        ``deter_dim`` vector, concatenated with z_{t-1}, then one hidden layer to the logits;
        ``0`` is one hidden layer on ``[a, c, z_{t-1}]``. ``noise_free_changes``: ``observe`` also returns
        ``posts["gate_noise_free"]`` ``(B, T, C)``, the gates Λ_t without their noise on the
        same trajectory (for ``sparsity_rate_gates: noise_free``).
        See :class:`GateL0RDCell` for the rest."""
        super().__init__()
        if gate_input not in ("embedding", "raw"):
            raise ValueError(f"gate_input must be 'embedding' or 'raw', got {gate_input!r}")
        self.use_context = use_context
        self.gate_input = gate_input
        self.C = context_dim if use_context else 0
        self.H = deter_dim
        self.n_cat, self.n_cls = stoch_categoricals, stoch_classes
        self.Z = stoch_categoricals * stoch_classes
        self.A = action_dim
        self.noise_free_changes = bool(noise_free_changes and use_context)
        shared = gate_input == "embedding"
        if use_context:
            cell_in = hidden_dim if shared else action_dim + self.Z
            self.cell = GateL0RDCell(cell_in, self.C, gate_noise, gate_layers, hidden_dim,
                                     noise_always=gate_noise_always, gate_grad=gate_grad)
            if coarse_prior_layers > 0:                                   # the release's p^c
                self.coarse_trunk = MLP(action_dim + self.C + self.Z, deter_dim, coarse_prior_layers, hidden_dim)
                self.coarse_prior_net = MLP(self.Z + deter_dim, self.Z, 1, hidden_dim)
            else:
                self.coarse_trunk = None
                self.coarse_prior_net = MLP(action_dim + self.C + self.Z, self.Z, 1, hidden_dim)
        # the embedding of [a_{t-1}, (c_t,) z_{t-1}] that feeds the GRU (and, shared, the cell)
        self.gru_in = MLP(action_dim + self.Z + (0 if shared else self.C), None, 1, hidden_dim)
        # f of Eq. 3; the release's cell is layer-normed in the flat RSSM (DreamerV2), not in the C-RSSM
        self.gru = make_gru(gru, hidden_dim + (self.C if shared else 0), deter_dim, norm=not use_context)
        self.prior_net = MLP(self.C + deter_dim, self.Z, 1, hidden_dim)
        self.post_net = MLP(self.C + deter_dim + embed_dim, self.Z, 1, hidden_dim)

    @classmethod
    def from_config(cls, embed_dim: int, action_dim: int, cfg: WorldModelConfig) -> "CRSSM":
        """The C-RSSM of the ``world_model`` section ``cfg``: each keyword is the field of its name;
        the noise-free gates are returned where ``sparsity_scale: auto`` steers their rate."""
        return cls(embed_dim, action_dim, **section_kwargs(cls, cfg),
                   noise_free_changes=cfg.adaptive_sparsity and cfg.sparsity_rate_gates == "noise_free")

    # ----------------------------------------------------------------- state utilities
    @property
    def feat_dim(self) -> int:
        """Size of the precise features s_t = [c_t, h_t, z_t]."""
        return self.C + self.H + self.Z

    @property
    def coarse_feat_dim(self) -> int:
        """Size of the coarse features [c_t, z_t]."""
        return self.C + self.Z

    def initial(self, batch_size: int, device=None) -> State:
        """All-zero state for a batch of ``batch_size``."""
        dev = device or next(self.parameters()).device
        z = torch.zeros(batch_size, self.n_cat, self.n_cls, device=dev)
        st = {"c": torch.zeros(batch_size, self.C, device=dev), "h": torch.zeros(batch_size, self.H, device=dev),
              "z": z, "logits": z.clone()}
        if self.use_context:
            st["coarse_logits"] = z.clone()
            st["gate"] = torch.zeros(batch_size, self.C, device=dev)
        return st

    def features(self, state: State) -> torch.Tensor:
        """Precise features s = [c, h, z]: ``(..., C + H + n_cat*n_cls)`` (Eq. 1)."""
        z = state["z"].flatten(-2)
        return torch.cat([state["c"], state["h"], z], -1)

    def coarse_features(self, state: State) -> torch.Tensor:
        """Coarse features [c, z]: ``(..., C + n_cat*n_cls)`` (input of o^c, Eq. 8)."""
        return torch.cat([state["c"], state["z"].flatten(-2)], -1)

    def _logits(self, net: nn.Module, x: torch.Tensor) -> torch.Tensor:
        return net(x).reshape(*x.shape[:-1], self.n_cat, self.n_cls)

    # ------------------------------------------------------------------- coarse pathway
    def context_step(self, action: torch.Tensor, c_prev: torch.Tensor, z_prev: torch.Tensor,
                     noise: bool | None = None):
        """c_t = g(a_{t-1}, c_{t-1}, z_{t-1}) (Eq. 2). ``action (B, A)``, ``c_prev (B, C)``,
        ``z_prev (B, n_cat, n_cls)`` -> ``(c (B, C), gate (B, C))``. Works for any leading dims."""
        c, gate, _ = self._context(action, c_prev, z_prev.flatten(-2), noise, gru_input=False)
        return c, gate

    def _context(self, action, c_prev, z_prev_flat, noise, gru_input: bool = True, shut=None):
        """Eq. 2 -> ``(c_t, Λ_t, GRU input)``: the GRU input is ``[e, c_t]`` with the shared
        embedding ``e`` (``gate_input="embedding"``), else ``elu(Linear([a, c_t, z]))``; None
        with ``gru_input=False`` (no GRU step follows: nothing of it is computed). ``shut``
        ``(B,)`` bool (analysis only): there the gate is forced shut, c_t = c_{t-1}, Λ_t = 0."""
        xc, e = self._cell_input(action, z_prev_flat, c_prev)
        c, gate = self.cell.forward_xc(xc, c_prev, noise)
        if shut is not None:
            c = torch.where(shut[:, None], c_prev, c)
            gate = torch.where(shut[:, None], torch.zeros_like(gate), gate)
        if not gru_input:
            return c, gate, None
        if e is not None:
            return c, gate, torch.cat([e, c], -1)
        return c, gate, self.gru_in(torch.cat([action, c, z_prev_flat], -1))

    def _cell_input(self, action, z_prev_flat, c_prev):
        """What the GateL0RD cell reads, ``(xc, e)``: ``xc = [e, c_{t-1}]`` with the shared embedding
        ``e = elu(Linear([a_{t-1}, z_{t-1}]))`` (``gate_input="embedding"``), else
        ``xc = [a_{t-1}, z_{t-1}, c_{t-1}]`` and ``e = None``."""
        if self.gate_input == "embedding":
            e = self.gru_in(torch.cat([action, z_prev_flat], -1))
            return torch.cat([e, c_prev], -1), e
        return torch.cat([action, z_prev_flat, c_prev], -1), None

    def coarse_prior(self, action: torch.Tensor, c: torch.Tensor, z_prev: torch.Tensor) -> torch.Tensor:
        """p^c(ẑ_t | a_{t-1}, c_t, z_{t-1}) logits ``(..., n_cat, n_cls)`` (Eq. 5)."""
        return self._coarse_logits(action, c, z_prev.flatten(-2))

    def _coarse_logits(self, action, c, z_prev_flat):
        x = torch.cat([action, c, z_prev_flat], -1)
        if self.coarse_trunk is not None:
            x = torch.cat([z_prev_flat, self.coarse_trunk(x)], -1)
        return self._logits(self.coarse_prior_net, x)

    # ------------------------------------------------------------------------ one step
    def img_step(self, state: State, action: torch.Tensor, sample: bool = True,
                 noise: bool | None = None, coarse: bool = True) -> State:
        """Prior step: from s_{t-1} and a_{t-1} ``(B, A)`` to the imagined s_t with ẑ_t ~ p^h.
        ``coarse=False`` skips the coarse prior p^c (Eq. 5), which only the world-model loss
        needs, not imagination (behaviour, planning)."""
        z_prev = state["z"].flatten(-2)
        out: State = {}
        c, gate, h = self._recurrence(state, action, z_prev, noise)                      # Eqs. 2-3
        if self.use_context:
            if coarse:
                out["coarse_logits"] = self._coarse_logits(action, c, z_prev)          # Eq. 5
            out["gate"] = gate
        logits = self._logits(self.prior_net, torch.cat([c, h], -1))                   # Eq. 6
        out.update(c=c, h=h, logits=logits, z=onehot_st(logits, sample))
        return out

    def _recurrence(self, state: State, action: torch.Tensor, z_prev_flat: torch.Tensor, noise: bool | None):
        """The recurrent part of a step: ``(c_t, Λ_t, h_t)`` (Eqs. 2-3; Λ_t None for the flat RSSM)."""
        if self.use_context:
            c, gate, x = self._context(action, state["c"], z_prev_flat, noise)         # Eq. 2
        else:
            c, gate = state["c"], None
            x = self.gru_in(torch.cat([action, z_prev_flat], -1))
        return c, gate, self.gru(x, state["h"])                                         # Eq. 3

    def obs_step(self, state: State, action: torch.Tensor, embed: torch.Tensor,
                 is_first: torch.Tensor | None = None, sample: bool = True,
                 noise: bool | None = None, priors: bool = True) -> tuple[State, State]:
        """Filter step. ``action (B, A)`` = a_{t-1}, ``embed (B, E)``, ``is_first (B,)`` resets the
        previous state and action to zero. Returns ``(posterior s_t, prior s_t)``. ``priors=False``
        skips the priors p^h and p^c (Eqs. 5-6), which only the loss needs, not acting: the prior
        then holds c, h (and the gate) alone, and the posterior no ``coarse_logits``."""
        if is_first is not None:
            keep = (~is_first.bool()).to(action.dtype)
            state, action = self._reset(state, keep), action * keep[:, None]
        return self._filter(state, action, embed, sample, noise, priors)

    @staticmethod
    def _reset(state: State, keep: torch.Tensor) -> State:
        """The previous state zeroed where ``keep (B,)`` is 0; only c, h and z of it enter the
        prior step, so only they are reset."""
        return {k: state[k] * keep.view(-1, *([1] * (state[k].dim() - 1))) for k in ("c", "h", "z")}

    def _filter(self, state: State, action: torch.Tensor, embed: torch.Tensor, sample: bool,
                noise: bool | None, priors: bool = True) -> tuple[State, State]:
        """``obs_step`` after the reset: prior step, then the posterior (Eq. 4)."""
        if priors:
            prior = self.img_step(state, action, sample, noise)
        else:                                                    # the recurrence alone (Eqs. 2-3)
            c, gate, h = self._recurrence(state, action, state["z"].flatten(-2), noise)
            prior = {"c": c, "h": h, **({"gate": gate} if self.use_context else {})}
        post = self._posterior(prior["c"], prior["h"], embed, sample)
        if self.use_context:
            post["gate"] = prior["gate"]
            if priors:
                post["coarse_logits"] = prior["coarse_logits"]
        return post, prior

    def _posterior(self, c: torch.Tensor, h: torch.Tensor, embed: torch.Tensor, sample: bool) -> State:
        """q(z_t | c_t, h_t, i_t) (Eq. 4): the posterior state's c, h, logits and sample z."""
        logits = self._logits(self.post_net, torch.cat([c, h, embed], -1))                # Eq. 4
        return {"c": c, "h": h, "logits": logits, "z": onehot_st(logits, sample)}

    # ----------------------------------------------------------------------- sequences
    def observe(self, embed: torch.Tensor, actions: torch.Tensor, is_first: torch.Tensor,
                state: State | None = None, sample: bool = True,
                noise: bool | None = None) -> tuple[State, State]:
        """Filter a sequence. ``embed (B, T, E)``, ``actions (B, T, A)`` (a_{t-1} at index t),
        ``is_first (B, T)``; ``state`` the state before step 0 (zeros when None).
        Returns ``(posts, priors)``, dicts of ``(B, T, ...)`` tensors; the priors hold the logits
        (and, for the C-RSSM, ``coarse_logits`` and ``gate``) but no sample ``z``, which nothing uses."""
        B, T = embed.shape[:2]
        if state is None:
            state = self.initial(B, embed.device)
        # obs_step's reset of the actions, for all steps at once (the same products)
        keep = (~is_first.bool()).to(actions.dtype)
        actions = actions * keep[..., None]
        # The scan carries only what the recurrence needs: c, Λ, h and the posterior (Eqs. 2-4).
        # The priors p^h (Eq. 6) and p^c (Eq. 5) feed nothing inside the scan, only the KL terms, so
        # they are computed afterwards for all steps in one batched call each: the same logits as a
        # per-step prior step, in ~15 kernels instead of ~15 per step.
        posts, z_prev, c_prev = [], [], []
        # per-step views by unbind: its backward is one stack, where a slice per step would
        # scatter each step's gradient into a zero tensor of the whole sequence
        embeds, step_actions, step_keep = embed.unbind(1), actions.unbind(1), keep.unbind(1)
        for t in range(T):  # the RSSM scan: the only loop over time
            prev = self._reset(state, step_keep[t])
            z_prev.append(prev["z"])
            if self.noise_free_changes:
                c_prev.append(prev["c"])
            c, gate, h = self._recurrence(prev, step_actions[t], prev["z"].flatten(-2), noise)    # Eqs. 2-3
            if sample:   # the random numbers of the prior's sample, which observe does not return:
                skip_onehot_sample(prev["z"])  # the posteriors draw what a full prior step leaves them
            state = self._posterior(c, h, embeds[t], sample)                                    # Eq. 4
            if gate is not None:
                state["gate"] = gate
            posts.append(state)
        posts = _stack(posts)
        priors = {"c": posts["c"], "h": posts["h"],
                  "logits": self._logits(self.prior_net, torch.cat([posts["c"], posts["h"]], -1))}   # Eq. 6
        if self.use_context:
            z_prev = torch.stack(z_prev, 1).flatten(-2)
            priors["coarse_logits"] = posts["coarse_logits"] = self._coarse_logits(actions, posts["c"], z_prev)  # Eq. 5
            priors["gate"] = posts["gate"]
            if self.noise_free_changes:
                posts["gate_noise_free"] = self._gate_noise_free(actions, z_prev, torch.stack(c_prev, 1))
        return posts, priors

    @torch.no_grad()
    def _gate_noise_free(self, actions, z_prev_flat, c_prev) -> torch.Tensor:
        """The gates Λ_t without gate noise (Eq. 26) on the filtered trajectory's c_{t-1},
        z_{t-1} and a_{t-1} (all ``(B, T, ...)``): ``(B, T, C)``, no gradient. One batched call of
        g^g after the scan."""
        return self.cell.gates(self._cell_input(actions, z_prev_flat, c_prev)[0], noise=False)

    def imagine(self, actions: torch.Tensor, state: State, sample: bool = True,
                noise: bool | None = None, coarse: bool = True) -> State:
        """Open-loop prior roll-out from ``state`` (``(B, ...)``) for ``actions (B, T, A)``
        -> states ``(B, T, ...)``."""
        out = []
        for t in range(actions.shape[1]):
            state = self.img_step(state, actions[:, t], sample, noise, coarse)
            out.append(state)
        return _stack(out)


def _stack(states: list[State]) -> State:
    return {k: torch.stack([s[k] for s in states], 1) for k in states[0]}


def last_state(states: State) -> State:
    """The final step of a ``(B, T, ...)`` state dict, ``(B, ...)``; to carry over windows."""
    return {k: v[:, -1] for k, v in states.items()}
