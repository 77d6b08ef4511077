"""THICK toolkit: hierarchical world models (Gumbsch et al., ICLR 2024) for Gymnasium.

Importing ``thick_agents`` registers the ``thick/*`` environments.
"""
from __future__ import annotations

import envs as _envs  # noqa: F401  (registers thick/* ids)

__version__ = "0.1.0"
__all__ = ["__version__"]
