"""Additive attention gate (paper III-C, eq. alpha; Oktay et al., Attention U-Net).

q = W_a^T relu(W_x^T x + W_g^T g + b_x + b_g) + b_a,  alpha = sigmoid(q),  x_hat = alpha * x.

W_x, W_g and W_a are 1x1 convolutions (the per-pixel linear maps of the equation). The gating
signal g comes from the coarser decoder stage; W_g is applied at g's resolution and the
result is upsampled bilinearly to the skip's size (1x1 conv and bilinear upsampling commute,
so this equals upsampling g first, at a fraction of the cost).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn


class AttentionGate(nn.Module):
    """alpha [B,1,h,w] in [0,1] from skip features x [B,Fx,h,w] and gating g [B,Fg,hg,wg]."""

    def __init__(
        self, *, skip_channels: int, gate_channels: int, inter_channels: int | None = None
    ):
        super().__init__()
        # F_int = F_x / 2 as in Oktay et al.'s grid attention block.
        inter = inter_channels if inter_channels is not None else max(1, skip_channels // 2)
        self.W_x = nn.Conv2d(skip_channels, inter, 1, bias=True)  # carries b_x
        self.W_g = nn.Conv2d(gate_channels, inter, 1, bias=True)  # carries b_g
        self.W_a = nn.Conv2d(inter, 1, 1, bias=True)  # carries b_a

    def forward(self, x: Tensor, g: Tensor) -> tuple[Tensor, Tensor]:
        """Returns (gated skip alpha * x [B,Fx,h,w], alpha [B,1,h,w])."""
        g_proj = F.interpolate(self.W_g(g), size=x.shape[-2:], mode="bilinear", align_corners=False)
        alpha = torch.sigmoid(self.W_a(F.relu(self.W_x(x) + g_proj)))
        return alpha * x, alpha
