"""DreamerV2-style convolutional image encoder and decoder for 32x32 or 64x64 RGB.

Encoder: stride-2 convolutions with kernel 4 and ``depth * 2**i`` channels, ELU
(64x64: 4 layers 64->31->14->6->2; 32x32: 3 layers 32->15->6->2), flattened.
Decoder: a Linear to ``32*depth`` channels at 1x1, then stride-2 transposed convolutions
(64x64: kernels 5,5,6,6 -> 5,13,30,64; 32x32: kernels 5,6,6 -> 5,14,32), giving the mean
of a unit-variance Gaussian over pixels scaled to [-0.5, 0.5].
"""
from __future__ import annotations

import torch
from torch import nn

_ENC_LAYERS = {64: 4, 32: 3}
_DEC_KERNELS = {64: (5, 5, 6, 6), 32: (5, 6, 6)}


def preprocess_image(image: torch.Tensor) -> torch.Tensor:
    """uint8 ``(..., H, W, 3)`` -> float ``(..., H, W, 3)`` in [-0.5, 0.5]."""
    return image.float() / 255.0 - 0.5


class ConvEncoder(nn.Module):
    """Image ``(..., H, W, 3)`` float in [-0.5, 0.5] -> embedding ``(..., out_dim)``."""

    def __init__(self, depth: int = 48, image_size: int = 64):
        super().__init__()
        if image_size not in _ENC_LAYERS:
            raise ValueError(f"image_size must be one of {sorted(_ENC_LAYERS)}, got {image_size}")
        n = _ENC_LAYERS[image_size]
        mods: list[nn.Module] = []
        cin = 3
        for i in range(n):
            cout = depth * 2 ** i
            mods += [nn.Conv2d(cin, cout, 4, 2), nn.ELU()]
            cin = cout
        self.net = nn.Sequential(*mods)
        self.image_size = image_size
        self.out_dim = cin * 2 * 2

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        lead = image.shape[:-3]
        x = image.reshape(-1, *image.shape[-3:]).permute(0, 3, 1, 2)
        x = self.net(x.contiguous(memory_format=torch.channels_last))
        return x.reshape(*lead, self.out_dim)


class ConvDecoder(nn.Module):
    """Features ``(..., in_dim)`` -> image mean ``(..., H, W, 3)`` (pixel scale [-0.5, 0.5])."""

    def __init__(self, in_dim: int, depth: int = 48, image_size: int = 64):
        super().__init__()
        if image_size not in _DEC_KERNELS:
            raise ValueError(f"image_size must be one of {sorted(_DEC_KERNELS)}, got {image_size}")
        kernels = _DEC_KERNELS[image_size]
        self.width = 32 * depth
        self.fc = nn.Linear(in_dim, self.width)
        mods: list[nn.Module] = []
        cin = self.width
        for i, k in enumerate(kernels):
            last = i == len(kernels) - 1
            cout = 3 if last else depth * 2 ** (len(kernels) - i - 2)
            mods.append(nn.ConvTranspose2d(cin, cout, k, 2))
            if not last:
                mods.append(nn.ELU())
            cin = cout
        self.net = nn.Sequential(*mods)
        self.image_size = image_size

    def forward(self, feat: torch.Tensor) -> torch.Tensor:
        lead = feat.shape[:-1]
        x = self.fc(feat.reshape(-1, feat.shape[-1]))
        # The first transposed convolution sees a 1x1 input, so it is a plain matrix product:
        # out[n, o, i, j] = b[o] + sum_c x[n, c] W[c, o, i, j]. One GEMM is ~5-10x faster on CPU
        # than the deconvolution kernel (forward and backward); same weights, same result.
        first = self.net[0]
        cout, k = first.out_channels, first.kernel_size[0]
        w = first.weight.permute(0, 2, 3, 1).reshape(self.width, k * k * cout)    # (C, i, j, o)
        x = torch.addmm(first.bias.repeat(k * k), x, w).view(-1, k, k, cout)
        # NHWC storage viewed as NCHW (channels-last): the remaining deconvolutions run in
        # channels-last, and the final NCHW -> NHWC permute is then free.
        x = self.net[1:](x.permute(0, 3, 1, 2))
        return x.permute(0, 2, 3, 1).reshape(*lead, self.image_size, self.image_size, 3)
