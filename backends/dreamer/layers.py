"""The 2023 DreamerV3 building blocks: LayerNorm dense layers, the LayerNorm GRU, 4x4 stride-2 CNNs.

OUR OWN CODE, because torchrl has nothing equal: torchrl 0.15's DreamerV3 modules
(:class:`DreamerV3MLP`, :class:`RSSMPriorV3` / :class:`RSSMPosteriorV3`,
:class:`DreamerV3ImageEncoder` / ``Decoder``) follow the 2024 reference (RMSNorm, block GRU, odd
kernels only), whereas the DreamSmooth runs used the 2023 reference (danijar/dreamerv3, June 2023),
whose layers are, per ``nets.py`` / ``configs.yaml`` of that version:

- hidden layer = linear (no bias when normalised) -> LayerNorm (eps 1e-3, in float32) -> SiLU;
  weights truncated-normal with fan-average variance (``winit: normal, fan: avg``);
- output layers (distribution heads, latent logits, decoder input) = linear with bias,
  fan-average *uniform* init scaled by ``outscale`` (0 gives the zero-initialised reward and critic);
- GRU: ``[r, c, u] = LN(W [h, x])``; ``h' = s(u - 1) tanh(s(r) c) + (1 - s(u - 1)) h``;
- image encoder: ``x / 255 - 0.5``, 4 x 4 convolutions with stride 2 ('same' padding), LayerNorm over
  channels and SiLU, depth doubling per stage down to 4 x 4; decoder: linear to a 4 x 4 map, 4 x 4
  transposed convolutions with stride 2 (the last without norm/activation), output ``+ 0.5``.

``arch='torchrl'`` in the config selects torchrl's modules instead (see networks.py).
"""

from __future__ import annotations

import math

import torch
from torch import nn
from torch.nn import functional as F

#: LayerNorm epsilon of the 2023 reference (``jax.nn.standardize(..., epsilon=1e-3)``).
NORM_EPS = 1e-3
_TRUNC_STD = 0.87962566103423978  # std of a standard normal truncated to [-2, 2]


def _fans(weight: torch.Tensor) -> tuple[int, int]:
    """(fan_in, fan_out) of a Linear [out, in] or Conv2d [out, in, k, k] weight; for a
    ConvTranspose2d [in, out, k, k] the two are swapped, which the fan *average* does not see."""
    space = math.prod(weight.shape[2:])
    return weight.shape[1] * space, weight.shape[0] * space


@torch.no_grad()
def init_weight(weight: torch.Tensor, dist: str, scale: float = 1.0) -> None:
    """Fan-average init of the reference: ``dist='normal'`` truncated normal at +-2 std with
    variance ``scale / fan_avg``; ``dist='uniform'`` on ``+-sqrt(3 scale / fan_avg)``; zeros if
    ``scale == 0``."""
    fan_in, fan_out = _fans(weight)
    var = scale / ((fan_in + fan_out) / 2)
    if scale == 0.0:
        weight.zero_()
    elif dist == "normal":
        std = math.sqrt(var) / _TRUNC_STD
        nn.init.trunc_normal_(weight, 0.0, std, -2 * std, 2 * std)
    elif dist == "uniform":
        limit = math.sqrt(3 * var)
        nn.init.uniform_(weight, -limit, limit)
    else:
        raise ValueError(f"dist must be 'normal' or 'uniform', got {dist!r}")


def layer_norm(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
    """LayerNorm over the last dim, statistics in float32, output in ``x``'s dtype (the reference's
    ``Norm``: standardise in float32, cast back). torch's kernel accumulates a bfloat16 input in
    float32 itself, so no explicit up-cast (a copy per layer) is needed."""
    return F.layer_norm(x, x.shape[-1:], weight, bias, NORM_EPS)


class Dense(nn.Module):
    """Hidden layer ``silu(LN(x W))`` (no bias: the norm has one), truncated-normal init.
    ``act=False`` leaves out the SiLU (the GRU's gates)."""

    def __init__(self, in_dim: int, out_dim: int, act: bool = True):
        super().__init__()
        self.linear = nn.Linear(in_dim, out_dim, bias=False)
        init_weight(self.linear.weight, "normal")
        self.norm = nn.LayerNorm(out_dim, eps=NORM_EPS)
        self.act = act

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = layer_norm(self.linear(x), self.norm.weight, self.norm.bias)
        return F.silu(x) if self.act else x


def out_linear(in_dim: int, out_dim: int, outscale: float = 1.0, parts: int = 1) -> nn.Linear:
    """Output layer of a head: linear with bias, uniform fan-average init scaled by ``outscale``.
    ``parts`` > 1 initialises equal row blocks as separate layers (the reference has one output
    layer per quantity, e.g. the actor's mean and std), so that fused outputs keep their scale."""
    layer = nn.Linear(in_dim, out_dim)
    for block in layer.weight.data.chunk(parts, 0):
        init_weight(block, "uniform", outscale)
    nn.init.zeros_(layer.bias)
    return layer


class MLP(nn.Module):
    """``layers`` Dense layers of ``units`` then an optional output layer (``out_dim=None``: none).
    Input ``[..., in_dim]`` -> ``[..., out_dim or units]``; head outputs are cast to float32."""

    def __init__(self, in_dim: int, out_dim: int | None, layers: int, units: int, outscale: float = 1.0, parts: int = 1):
        super().__init__()
        dims = [in_dim] + [units] * layers
        self.hidden = nn.Sequential(*[Dense(a, b) for a, b in zip(dims[:-1], dims[1:])])
        self.out = out_linear(dims[-1], out_dim, outscale, parts) if out_dim is not None else None

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.hidden(x)
        return self.out(x).float() if self.out is not None else x


class LayerNormGRU(nn.Module):
    """The 2023 reference GRU cell: one normalised linear map of ``[deter, x]`` to the three gates,
    the update gate biased by -1 (``sigmoid(u - 1)``) so that a fresh cell mostly keeps its state.
    ``x [..., in_dim], deter [..., deter] -> deter [..., deter]``."""

    def __init__(self, in_dim: int, deter: int):
        super().__init__()
        self.gates = Dense(deter + in_dim, 3 * deter, act=False)

    def forward(self, x: torch.Tensor, deter: torch.Tensor) -> torch.Tensor:
        reset, cand, update = self.gates(torch.cat([deter.to(x.dtype), x], -1)).chunk(3, -1)
        cand = torch.tanh(torch.sigmoid(reset) * cand)
        update = torch.sigmoid(update - 1.0)
        return update * cand + (1.0 - update) * deter


class _ChannelNorm(nn.LayerNorm):
    """LayerNorm over the channels of a ``[N, C, H, W]`` map, per pixel (reference: NHWC, last axis)."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return layer_norm(x.movedim(1, -1), self.weight, self.bias).movedim(-1, 1)


def _stages(size: int, minres: int) -> int:
    stages = int(round(math.log2(size) - math.log2(minres)))
    if size != minres * 2**stages:
        raise ValueError(f"image size {size} must be minres ({minres}) times a power of 2")
    return stages


class ConvEncoder(nn.Module):
    """``[..., C, H, W]`` uint8 (or float in [0, 1]) -> ``[..., depth * 2^(S-1) * minres^2]``;
    S = log2(H / minres) stages of 4 x 4 stride-2 conv -> channel LayerNorm -> SiLU."""

    def __init__(self, in_channels: int, image_size: int, depth: int, minres: int = 4):
        super().__init__()
        layers, ch = [], in_channels
        for i in range(_stages(image_size, minres)):
            conv = nn.Conv2d(ch, depth * 2**i, 4, 2, padding=1, bias=False)
            init_weight(conv.weight, "normal")
            layers += [conv, _ChannelNorm(depth * 2**i, eps=NORM_EPS), nn.SiLU()]
            ch = depth * 2**i
        self.net = nn.Sequential(*layers)
        self.out_dim = ch * minres * minres

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        x = image.float() / 255.0 if not image.is_floating_point() else image
        batch = x.shape[:-3]
        x = self.net(x.reshape(-1, *x.shape[-3:]) - 0.5)
        return x.reshape(*batch, -1)


class ConvDecoder(nn.Module):
    """``[..., feat]`` -> image means ``[..., C, H, W]`` (about [0, 1]): linear to a minres x minres
    map of ``depth * 2^(S-1)`` channels, S 4 x 4 stride-2 transposed convs (norm + SiLU except the
    last), ``+ 0.5``."""

    def __init__(self, feat_dim: int, image_shape: tuple[int, int, int], depth: int, minres: int = 4):
        super().__init__()
        channels, size = image_shape[0], image_shape[1]
        stages = _stages(size, minres)
        self.minres, ch = minres, depth * 2 ** (stages - 1)
        self.inp = out_linear(feat_dim, ch * minres * minres)
        layers = []
        for i in range(stages):
            last = i == stages - 1
            out = channels if last else ch // 2
            conv = nn.ConvTranspose2d(ch, out, 4, 2, padding=1, bias=last)
            init_weight(conv.weight, "uniform" if last else "normal")
            if last:
                nn.init.zeros_(conv.bias)
            layers += [conv] if last else [conv, _ChannelNorm(out, eps=NORM_EPS), nn.SiLU()]
            ch = out
        self.net = nn.Sequential(*layers)
        self.image_shape = tuple(image_shape)

    def forward(self, feat: torch.Tensor) -> torch.Tensor:
        batch = feat.shape[:-1]
        x = self.inp(feat.reshape(-1, feat.shape[-1]))
        x = self.net(x.reshape(x.shape[0], -1, self.minres, self.minres))
        return (x.float() + 0.5).reshape(*batch, *self.image_shape)
