"""Weight initialisation of every dense and convolutional layer (the ``init`` field).

``"tf"``: Keras' defaults, which the authors' release and DreamerV2 build on -- Glorot-uniform
weights, U(±√(6 / (fan_in + fan_out))) with the fans of a conv kernel counting its k x k taps, and
zero biases. ``"torch"``: torch's own defaults (Kaiming-uniform with a = √5, biases U(±1/√fan_in)),
left as constructed. LayerNorm starts at scale 1, shift 0 in both. ``nn.GRUCell`` (``gru: torch``)
keeps torch's initialisation either way.
"""
from __future__ import annotations

from torch import nn

_LAYERS = (nn.Linear, nn.Conv2d, nn.ConvTranspose2d)


def initialise(module: nn.Module, scheme: str) -> nn.Module:
    """Re-initialise the dense and conv layers of ``module`` by ``scheme`` (``"tf"`` or ``"torch"``,
    which leaves them); returns ``module``."""
    if scheme not in ("tf", "torch"):
        raise ValueError(f"init must be 'tf' or 'torch', got {scheme!r}")
    if scheme == "tf":
        for m in module.modules():
            if isinstance(m, _LAYERS):
                nn.init.xavier_uniform_(m.weight)
                if m.bias is not None:
                    nn.init.zeros_(m.bias)
    return module
