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

from thick_agents.nn.distributions import onehot_st
from thick_agents.nn.mlp import MLP
from thick_agents.world_model.gatel0rd import GateL0RDCell

State = dict[str, torch.Tensor]


class CRSSM(nn.Module):
    """Context-specific RSSM.

    Components: coarse dynamics g (GateL0RD, Eq. 2), precise dynamics f (GRU, Eq. 3),
    posterior q(z | c, h, i) (Eq. 4), coarse prior p^c(ẑ | a, c, z_{t-1}) (Eq. 5) and precise
    prior p^h(ẑ | c, h) (Eq. 6).
    """

    def __init__(self, embed_dim: int, action_dim: int, context_dim: int = 16, deter_dim: int = 256,
                 stoch_categoricals: int = 32, stoch_classes: int = 32, hidden_dim: int = 256,
                 gate_noise: float = 0.1, gate_layers: int = 0, use_context: bool = True):
        super().__init__()
        self.use_context = use_context
        self.C = context_dim if use_context else 0
        self.H = deter_dim
        self.n_cat, self.n_cls = stoch_categoricals, stoch_classes
        self.Z = stoch_categoricals * stoch_classes
        self.A = action_dim
        z_out = self.Z
        if use_context:
            self.cell = GateL0RDCell(action_dim + self.Z, self.C, gate_noise, gate_layers, hidden_dim)
            self.coarse_prior_net = MLP(action_dim + self.C + self.Z, z_out, 1, hidden_dim)
        self.gru_in = MLP(action_dim + self.C + self.Z, None, 1, hidden_dim)
        self.gru = nn.GRUCell(hidden_dim, deter_dim)
        self.prior_net = MLP(self.C + deter_dim, z_out, 1, hidden_dim)
        self.post_net = MLP(self.C + deter_dim + embed_dim, z_out, 1, hidden_dim)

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
        return self.cell(torch.cat([action, z_prev.flatten(-2)], -1), c_prev, noise)

    def coarse_prior(self, action: torch.Tensor, c: torch.Tensor, z_prev: torch.Tensor) -> torch.Tensor:
        """p^c(ẑ_t | a_{t-1}, c_t, z_{t-1}) logits ``(..., n_cat, n_cls)`` (Eq. 5)."""
        return self._logits(self.coarse_prior_net, torch.cat([action, c, z_prev.flatten(-2)], -1))

    # ------------------------------------------------------------------------ one step
    def img_step(self, state: State, action: torch.Tensor, sample: bool = True,
                 noise: bool | None = None, coarse: bool = True) -> State:
        """Prior step: from s_{t-1} and a_{t-1} ``(B, A)`` to the imagined s_t with ẑ_t ~ p^h.
        ``coarse=False`` skips the coarse prior p^c (Eq. 5), which only the world-model loss
        needs, not imagination (behaviour, planning)."""
        z_prev = state["z"].flatten(-2)
        out: State = {}
        if self.use_context:
            # one concatenation [a, z, c] for g (its input [x, c_prev] with x = [a, z], Eq. 2)
            c, gate = self.cell.forward_xc(torch.cat([action, z_prev, state["c"]], -1), state["c"], noise)
            acz = torch.cat([action, c, z_prev], -1)                  # shared by p^c and f
            if coarse:
                out["coarse_logits"] = self._logits(self.coarse_prior_net, acz)          # Eq. 5
            out["gate"] = gate
        else:
            c = state["c"]
            acz = torch.cat([action, c, z_prev], -1)
        x = self.gru_in(acz)
        h = self.gru(x, state["h"])                                                     # Eq. 3
        logits = self._logits(self.prior_net, torch.cat([c, h], -1))                   # Eq. 6
        out.update(c=c, h=h, logits=logits, z=onehot_st(logits, sample))
        return out

    def obs_step(self, state: State, action: torch.Tensor, embed: torch.Tensor,
                 is_first: torch.Tensor | None = None, sample: bool = True,
                 noise: bool | None = None) -> tuple[State, State]:
        """Filter step. ``action (B, A)`` = a_{t-1}, ``embed (B, E)``, ``is_first (B,)`` resets the
        previous state and action to zero. Returns ``(posterior s_t, prior s_t)``."""
        if is_first is not None:
            keep = (~is_first.bool()).to(action.dtype)
            # only c, h and z of the previous state enter the prior step, so only they are reset
            state = {k: state[k] * keep.view(-1, *([1] * (state[k].dim() - 1))) for k in ("c", "h", "z")}
            action = action * keep[:, None]
        prior = self.img_step(state, action, sample, noise)
        logits = self._logits(self.post_net, torch.cat([prior["c"], prior["h"], embed], -1))  # Eq. 4
        post = {"c": prior["c"], "h": prior["h"], "logits": logits, "z": onehot_st(logits, sample)}
        if self.use_context:
            post["gate"] = prior["gate"]
            post["coarse_logits"] = prior["coarse_logits"]
        return post, prior

    # ----------------------------------------------------------------------- sequences
    def observe(self, embed: torch.Tensor, actions: torch.Tensor, is_first: torch.Tensor,
                state: State | None = None, sample: bool = True,
                noise: bool | None = None) -> tuple[State, State]:
        """Filter a sequence. ``embed (B, T, E)``, ``actions (B, T, A)`` (a_{t-1} at index t),
        ``is_first (B, T)``; ``state`` the state before step 0 (zeros when None).
        Returns ``(posts, priors)``, dicts of ``(B, T, ...)`` tensors."""
        B, T = embed.shape[:2]
        if state is None:
            state = self.initial(B, embed.device)
        posts, priors = [], []
        for t in range(T):  # the RSSM scan: the only loop over time
            state, prior = self.obs_step(state, actions[:, t], embed[:, t], is_first[:, t], sample, noise)
            posts.append(state)
            priors.append(prior)
        return _stack(posts), _stack(priors)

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
