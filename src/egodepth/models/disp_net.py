"""DispNet: SfMLearner's DispNetS, optionally with attention gates on its skips (paper III-C).

Encoder: 7 stages (stride-2 conv + conv, ReLU), 32-64-128-256-512-512-512 channels, kernels
7-5-3-3-3-3-3 (times `width`). Every stage halves the size with ceil, so conv_l is at
ceil(H / 2^l). Decoder: for l = 7..1, upconv_l (x2 transposed conv) cropped to the skip's
size (SfmLearner-Pytorch's crop_like, which makes any input size work), concatenated with the
encoder skip conv_{l-1} (and the upsampled coarser disparity at 1/4, 1/2, 1/1), then iconv_l.
Disparities come out at 1/8, 1/4, 1/2 and 1/1 as disp = 10 * sigmoid + 0.01; depth = 1/disp.

Input normalisation: the network takes RGB in [0,1] and maps it to [-1,1] itself,
(img - 0.5) / 0.5, as SfmLearner-Pytorch's data transform does.

Attention gates (attention=True): one additive gate (attention_gate.py) on each of the six
encoder skips conv6 ... conv1, just before it is concatenated into the decoder. The gating
signal of the gate on skip conv_l is the coarser decoder feature that feeds upconv_{l+1}
(conv7 for l = 6, iconv_{l+2} below), as in Attention U-Net. The gated skip alpha * conv_l
replaces conv_l in the concatenation. `DispOutput.attention` holds the six alpha maps finest
first: attention[i] is at 1/2^(i+1) of the input size, i.e. [1/2, 1/4, 1/8, 1/16, 1/32, 1/64].

Which alpha masks the photometric loss at each disparity scale (`DispOutput.alpha_at_disp_scales`):
  disp 1/8 <- alpha of skip conv3 (attention[2]), disp 1/4 <- conv2 (attention[1]),
  disp 1/2 <- conv1 (attention[0]); disp 1/1 has no encoder skip in DispNetS, so it reuses
  the 1/2 alpha (attention[0]) upsampled bilinearly. Alpha is one map of the target image; the
  loss applies it to every source.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from egodepth.models.attention_gate import AttentionGate
from egodepth.models.blocks import (
    check_image,
    conv3x3,
    crop_like,
    downsample_conv,
    init_weights,
    normalize_image,
    scaled,
    upconv,
)

ENCODER_CHANNELS = (32, 64, 128, 256, 512, 512, 512)
ENCODER_KERNELS = (7, 5, 3, 3, 3, 3, 3)
DECODER_CHANNELS = (512, 512, 256, 128, 64, 32, 16)  # upconv7 ... upconv1
# Attention index feeding each disparity scale (finest first), see the module docstring.
_ALPHA_FOR_DISP_SCALE = (0, 0, 1, 2)


@dataclass
class DispOutput:
    """disps: 4 x [B,1,h,w], finest first (1/1, 1/2, 1/4, 1/8), in [0.01, 10.01].
    attention: the gates' alpha maps finest first, 6 x [B,1,h,w] at 1/2 ... 1/64; empty
    without gates. logits: the sigmoid's inputs of `disps`, same order (empty where a
    stand-in network gives disparities only): where the sigmoid is saturated they still
    carry a gradient (`loss.logit_barrier`)."""

    disps: list[Tensor]
    attention: list[Tensor] = field(default_factory=list)
    logits: list[Tensor] = field(default_factory=list)

    @property
    def depths(self) -> list[Tensor]:
        """1 / disp at every scale, finest first."""
        return [1.0 / d for d in self.disps]

    def alpha_at_disp_scales(self) -> list[Tensor]:
        """The photometric mask of each disparity scale: 4 x [B,1,h,w] matching `disps`
        (finest first); empty without gates. Mapping in the module docstring."""
        if not self.attention:
            return []
        out = []
        for disp, idx in zip(self.disps, _ALPHA_FOR_DISP_SCALE, strict=False):
            alpha = self.attention[idx]
            if alpha.shape[-2:] != disp.shape[-2:]:
                alpha = F.interpolate(alpha, size=disp.shape[-2:], mode="bilinear",
                                      align_corners=False)
            out.append(alpha)
        return out


class DispNet(nn.Module):
    """img [B,3,H,W] in [0,1], any H, W >= 1 -> DispOutput."""

    def __init__(self, *, width: float = 1.0, attention: bool = False,
                 alpha: float = 10.0, beta: float = 0.01):
        super().__init__()
        if width <= 0:
            raise ValueError(f"width: expected > 0, got {width}")
        self.width = width
        self.attention = attention
        self.alpha, self.beta = alpha, beta
        enc = [scaled(c, width) for c in ENCODER_CHANNELS]
        dec = [scaled(c, width) for c in DECODER_CHANNELS]

        ins = [3, *enc[:-1]]
        self.encoder = nn.ModuleList(
            downsample_conv(i, o, k) for i, o, k in zip(ins, enc, ENCODER_KERNELS, strict=True)
        )
        # upconvs[j] is upconv_{7-j}: its input is conv7 (j = 0) or iconv_{8-j}.
        up_ins = [enc[6], *dec[:-1]]
        self.upconvs = nn.ModuleList(upconv(i, o) for i, o in zip(up_ins, dec, strict=True))
        # iconv_{7-j} concatenates upconv_{7-j}, skip conv_{6-j} (none for iconv1) and, at the
        # three finest levels, the upsampled coarser disparity (1 channel).
        skips = [enc[5], enc[4], enc[3], enc[2], enc[1], enc[0], 0]
        extra = [0, 0, 0, 0, 1, 1, 1]
        self.iconvs = nn.ModuleList(
            conv3x3(d + s + e, d) for d, s, e in zip(dec, skips, extra, strict=True)
        )
        # Disparity heads on iconv4, iconv3, iconv2, iconv1 (coarsest first here).
        self.predict_disp = nn.ModuleList(
            nn.Conv2d(dec[j], 1, 3, padding=1) for j in (3, 4, 5, 6)
        )
        if attention:
            # gates[j] gates skip conv_{6-j}; its gating signal is upconv_{7-j}'s input.
            self.gates = nn.ModuleList(
                AttentionGate(skip_channels=skips[j], gate_channels=up_ins[j]) for j in range(6)
            )
        else:
            self.gates = None
        init_weights(self)

    def _disparity(self, s: Tensor) -> Tensor:
        """Sigmoid s in [0, 1] -> disparity in [beta, alpha + beta], linearly (SfMLearner)."""
        return self.alpha * s + self.beta

    def floor_level(self, tolerance: float = 0.01) -> float:
        """The disparity at sigmoid value `tolerance`: a disparity at or below it sits within
        `tolerance` of the range above the floor, where the sigmoid's gradient is gone (the
        floor collapse detector, `evaluation.motion.floor_fraction`)."""
        return float(self._disparity(torch.tensor(float(tolerance))))

    def forward(self, img: Tensor) -> DispOutput:
        check_image(img, "img")
        x = normalize_image(img)
        feats = []
        for stage in self.encoder:
            x = stage(x)
            feats.append(x)  # feats[i] = conv_{i+1}
        skips = [feats[5], feats[4], feats[3], feats[2], feats[1], feats[0], img]

        alphas: list[Tensor] = []
        disps: list[Tensor] = []  # coarsest first while decoding
        logits: list[Tensor] = []
        h = feats[6]
        for j in range(7):
            ref = skips[j]
            up = crop_like(self.upconvs[j](h), ref)
            parts = [up]
            if j < 6:
                skip = ref
                if self.gates is not None:
                    skip, a = self.gates[j](skip, h)
                    alphas.append(a)
                parts.append(skip)
            if j >= 4:
                prev = F.interpolate(disps[-1], scale_factor=2, mode="bilinear",
                                     align_corners=False)
                parts.append(crop_like(prev, ref))
            h = self.iconvs[j](torch.cat(parts, 1))
            if j >= 3:
                logits.append(self.predict_disp[j - 3](h))
                disps.append(self._disparity(torch.sigmoid(logits[-1])))
        return DispOutput(disps=disps[::-1], attention=alphas[::-1], logits=logits[::-1])
