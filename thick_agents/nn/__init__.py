"""Building blocks: MLP, conv encoder/decoder, distributions."""
from thick_agents.nn.conv import ConvDecoder, ConvEncoder
from thick_agents.nn.distributions import (
    balanced_kl,
    bernoulli_nll,
    categorical_kl,
    categorical_nll,
    gaussian_nll,
    heaviside_st,
    mse_nll,
    onehot_st,
)
from thick_agents.nn.mlp import MLP

__all__ = [
    "MLP", "ConvEncoder", "ConvDecoder", "onehot_st", "categorical_kl", "balanced_kl",
    "categorical_nll", "mse_nll", "gaussian_nll", "bernoulli_nll", "heaviside_st",
]
