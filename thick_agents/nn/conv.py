"""DreamerV2-style convolutional image encoder and decoder for 32x32 or 64x64 RGB.

Encoder: stride-2 convolutions with kernel 4 and ``depth * 2**i`` channels, ELU
(64x64: 4 layers 64->31->14->6->2; 32x32: 3 layers 32->15->6->2), flattened.
Decoder: a Linear to ``32*depth`` channels at 1x1, then stride-2 transposed convolutions
(64x64: kernels 5,5,6,6 -> 5,13,30,64; 32x32: kernels 5,6,6 -> 5,14,32), giving the mean
of a unit-variance Gaussian over pixels scaled to [-0.5, 0.5].

Speed (same maths): the decoder's kernel-6 transposed convolutions with at most
``SUBPIXEL_MAX_CHANNELS`` output channels run forward as the equivalent sub-pixel convolution
(:class:`SubpixelDeconv`) and backward with the transposed convolution's own kernels.
"""
from __future__ import annotations

import contextlib

import torch
import torch.nn.functional as F
from torch import nn

from thick_agents.nn.activation import ELU

_ENC_LAYERS = {64: 4, 32: 3}
_DEC_KERNELS = {64: (5, 5, 6, 6), 32: (5, 6, 6)}
# Up to this many output channels the sub-pixel form of a kernel-6 deconvolution is faster on CPU
# (measured, 2 cores, fwd + bwd: 16 -> 3 channels 82 -> 35 ms, 32 -> 16 72 -> 31 ms, 64 -> 32 181 ->
# 165 ms at 800 images); above it (96 -> 48) oneDNN's deconvolution wins (1.80 s against 1.99 s).
SUBPIXEL_MAX_CHANNELS = 32


@contextlib.contextmanager
def plain_deconvolutions():
    """Within this block every decoder runs its transposed convolutions as ``nn.ConvTranspose2d``
    (e.g. to count the FLOPs of the maths, or to compare both paths)."""
    global SUBPIXEL_MAX_CHANNELS
    saved, SUBPIXEL_MAX_CHANNELS = SUBPIXEL_MAX_CHANNELS, 0
    try:
        yield
    finally:
        SUBPIXEL_MAX_CHANNELS = saved


def subpixel_weight(weight: torch.Tensor) -> torch.Tensor:
    """The 3x3 convolution kernel ``(4 * Cout, Cin, 3, 3)``, output channels ordered (r, u, o),
    equivalent to a ``ConvTranspose2d`` weight ``(Cin, Cout, 6, 6)`` with stride 2.

    With stride 2 an output pixel (2m + r, 2n + u) of the transposed convolution only meets the
    kernel taps i = r + 2s, j = u + 2t (s, t in {0, 1, 2}) and the inputs (m - s, n - t):
    out[o, 2m+r, 2n+u] = b[o] + sum_{c,s,t} W[c, o, r+2s, u+2t] x[c, m-s, n-t], i.e. a plain 3x3
    correlation of the input padded by 2 with the flipped taps, one output channel per (r, u, o).
    """
    cin, cout = weight.shape[:2]
    k = weight.view(cin, cout, 3, 2, 3, 2).flip(2, 4)             # (c, o, a, r, b, u) with a = 2 - s
    return k.permute(3, 5, 1, 0, 2, 4).reshape(4 * cout, cin, 3, 3)


class SubpixelDeconv(torch.autograd.Function):
    """``ConvTranspose2d(Cin, Cout, 6, stride=2)`` of a channels-last ``x (N, Cin, H, W)`` with its
    ``weight`` and ``bias``, returned NHWC ``(N, 2H + 4, 2W + 4, Cout)``.

    Forward: the sub-pixel convolution of :func:`subpixel_weight` (one 3x3 convolution with
    4 * Cout channels, then the pixel shuffle), which oneDNN runs 2-4x faster than the transposed
    convolution for few output channels; equal up to float rounding (~1e-6). Backward: the
    transposed convolution's own gradient kernels (``aten.convolution_backward``) on the
    channels-last gradient, so the gradients are those of ``ConvTranspose2d`` for this output."""

    @staticmethod
    def forward(ctx, x, weight, bias):
        cout = weight.shape[1]
        y = F.conv2d(x, subpixel_weight(weight), bias.repeat(4), padding=2)     # (N, 4 Cout, H + 2, W + 2)
        n, _, h, w = y.shape
        y = y.permute(0, 2, 3, 1).reshape(n, h, w, 2, 2, cout)                     # (N, m, n, r, u, o)
        ctx.save_for_backward(x, weight)
        return y.permute(0, 1, 3, 2, 4, 5).reshape(n, 2 * h, 2 * w, cout)         # (N, 2m + r, 2n + u, o)

    @staticmethod
    def backward(ctx, grad):
        x, weight = ctx.saved_tensors
        go = grad.permute(0, 3, 1, 2).contiguous(memory_format=torch.channels_last)
        return torch.ops.aten.convolution_backward(go, x, weight, [weight.shape[1]], [2, 2], [0, 0], [1, 1], True,
                                                   [0, 0], 1, list(ctx.needs_input_grad))


def preprocess_image(image: torch.Tensor) -> torch.Tensor:
    """uint8 ``(..., H, W, 3)`` -> float ``(..., H, W, 3)`` in [-0.5, 0.5]."""
    return image.float() / 255.0 - 0.5


class ConvEncoder(nn.Module):
    """Image ``(..., H, W, 3)`` float in [-0.5, 0.5] -> embedding ``(..., out_dim)``."""

    def __init__(self, depth: int, image_size: int):
        super().__init__()
        if image_size not in _ENC_LAYERS:
            raise ValueError(f"image_size must be one of {sorted(_ENC_LAYERS)}, got {image_size}")
        n = _ENC_LAYERS[image_size]
        mods: list[nn.Module] = []
        cin = 3
        for i in range(n):
            cout = depth * 2 ** i
            mods += [nn.Conv2d(cin, cout, 4, 2), ELU()]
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

    def __init__(self, in_dim: int, depth: int, image_size: int):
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
                mods.append(ELU())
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
        x = x.permute(0, 3, 1, 2)
        for layer in self.net[1:]:
            if _subpixel(layer):
                x = SubpixelDeconv.apply(x, layer.weight, layer.bias).permute(0, 3, 1, 2)
            else:
                x = layer(x)
        return x.permute(0, 2, 3, 1).reshape(*lead, self.image_size, self.image_size, 3)


def _subpixel(layer: nn.Module) -> bool:
    """Whether ``layer`` runs as a :class:`SubpixelDeconv` (a kernel-6, stride-2, unpadded
    transposed convolution with at most ``SUBPIXEL_MAX_CHANNELS`` outputs)."""
    return (isinstance(layer, nn.ConvTranspose2d) and layer.kernel_size == (6, 6) and layer.stride == (2, 2)
            and layer.padding == (0, 0) and layer.output_padding == (0, 0) and layer.groups == 1
            and layer.dilation == (1, 1) and layer.out_channels <= SUBPIXEL_MAX_CHANNELS)
