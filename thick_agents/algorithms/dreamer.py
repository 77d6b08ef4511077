"""DreamerV2 (flat RSSM, V^lambda critic) and THICK Dreamer (C-RSSM + high level, Eqs. 19-21)."""
from __future__ import annotations

from thick_agents.algorithms.base import WorldModelAgent


class DreamerV2(WorldModelAgent):
    """DreamerV2 (Hafner et al., 2021): actor-critic in the imagination of a flat RSSM
    (the C-RSSM with its context switched off), trained on V^lambda (Eq. 33)."""

    THICK = False


class ThickDreamer(WorldModelAgent):
    """THICK Dreamer (Sec. 2.3.1): DreamerV2 on a THICK world model whose critic targets
    mix V^lambda with the long-horizon value of temporal abstract predictions,
    V = psi V^lambda + (1 - psi) V^long (Eqs. 19-20), with two critics (Eq. 21)."""

    THICK = True
