"""Building blocks shared by DispNet and PoseNet, as in SfMLearner / SfmLearner-Pytorch."""

from __future__ import annotations

import torch
from torch import Tensor, nn


def scaled(channels: int, width: float) -> int:
    """Channel count under the width multiplier (width 1.0 = the paper's networks)."""
    return max(1, round(channels * width))


def downsample_conv(in_ch: int, out_ch: int, kernel_size: int) -> nn.Sequential:
    """DispNetS encoder stage: a stride-2 conv then a stride-1 conv, both ReLU."""
    pad = (kernel_size - 1) // 2
    return nn.Sequential(
        nn.Conv2d(in_ch, out_ch, kernel_size, stride=2, padding=pad),
        nn.ReLU(inplace=True),
        nn.Conv2d(out_ch, out_ch, kernel_size, padding=pad),
        nn.ReLU(inplace=True),
    )


def strided_conv(in_ch: int, out_ch: int, kernel_size: int) -> nn.Sequential:
    """PoseNet encoder stage: one stride-2 conv with ReLU."""
    conv = nn.Conv2d(in_ch, out_ch, kernel_size, stride=2, padding=(kernel_size - 1) // 2)
    return nn.Sequential(conv, nn.ReLU(inplace=True))


def conv3x3(in_ch: int, out_ch: int) -> nn.Sequential:
    """DispNetS iconv: 3x3 conv with ReLU."""
    return nn.Sequential(nn.Conv2d(in_ch, out_ch, 3, padding=1), nn.ReLU(inplace=True))


def upconv(in_ch: int, out_ch: int, kernel_size: int = 3) -> nn.Sequential:
    """x2 transposed conv with ReLU. Output is exactly 2x the input (k=3 with
    output_padding=1 as DispNetS, k=4 without as SfmLearner-Pytorch's ExpNet)."""
    if kernel_size == 3:
        layer = nn.ConvTranspose2d(in_ch, out_ch, 3, stride=2, padding=1, output_padding=1)
    else:
        layer = nn.ConvTranspose2d(in_ch, out_ch, 4, stride=2, padding=1)
    return nn.Sequential(layer, nn.ReLU(inplace=True))


def crop_like(x: Tensor, ref: Tensor) -> Tensor:
    """Crop x [B,C,h,w] to ref's spatial size (top-left), SfmLearner-Pytorch's crop_like.

    Encoder stages halve with ceil, so a x2 upsampling is never smaller than its skip.
    """
    h, w = ref.shape[-2:]
    if x.shape[-2] < h or x.shape[-1] < w:
        raise ValueError(f"x: expected at least {h}x{w}, got {list(x.shape)}")
    return x[..., :h, :w]


def normalize_image(img: Tensor) -> Tensor:
    """[0,1] RGB -> [-1,1], SfmLearner-Pytorch's Normalize(mean=0.5, std=0.5), done inside
    the networks so every caller (trainer, inference, ONNX) feeds plain [0,1] images."""
    return (img - 0.5) / 0.5


def init_weights(module: nn.Module) -> None:
    """Xavier-uniform weights and zero biases, SfmLearner-Pytorch's init_weights."""
    for m in module.modules():
        if isinstance(m, (nn.Conv2d, nn.ConvTranspose2d)):
            nn.init.xavier_uniform_(m.weight)
            if m.bias is not None:
                nn.init.zeros_(m.bias)


def check_image(img: Tensor, name: str) -> None:
    if not isinstance(img, torch.Tensor) or img.dim() != 4 or img.shape[1] != 3:
        shape = list(img.shape) if isinstance(img, torch.Tensor) else type(img).__name__
        raise ValueError(f"{name}: expected [B,3,H,W], got {shape}")
