"""Image augmentation shared by the TD-MPC backends: :class:`ShiftAug`, the random shift of
TD-MPC (2022) and TD-MPC2 (both references' ``RandomShiftsAug`` / ``ShiftAug``)."""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F


class ShiftAug(nn.Module):
    """Random shift by up to ``pad`` pixels (replicate padding, bilinear resample).

    Input and output: images ``[N, C, H, H]`` (square), any floating dtype; each image gets its
    own integer shift in ``[-pad, pad]`` pixels along each axis. ``pad <= 0`` is the identity.
    """

    def __init__(self, pad: int = 3):
        super().__init__()
        self.pad = int(pad)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.pad <= 0:
            return x
        n, _, h, w = x.shape
        if h != w:
            raise ValueError(f"ShiftAug expects square images, got {h}x{w}")
        x = F.pad(x, (self.pad,) * 4, mode="replicate")
        size = h + 2 * self.pad
        eps = 1.0 / size
        arange = torch.linspace(-1.0 + eps, 1.0 - eps, size, device=x.device, dtype=x.dtype)[:h]
        grid_x = arange.view(1, h, 1).expand(h, h, 1)
        base = torch.cat([grid_x, grid_x.transpose(0, 1)], dim=2).unsqueeze(0).expand(n, h, h, 2)
        shift = torch.randint(0, 2 * self.pad + 1, (n, 1, 1, 2), device=x.device).to(x.dtype)
        shift = shift * (2.0 / size)
        return F.grid_sample(x, base + shift, padding_mode="zeros", align_corners=False)
