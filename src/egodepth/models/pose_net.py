"""PoseNet with the optional explainability decoder (ExpNet), as SfMLearner's PoseExpNet.

Input: the target and its S sources stacked on channels, target first, then the sources in
the order given (SfMLearner and SfmLearner-Pytorch put the target first); each image is
mapped from [0,1] to [-1,1] inside, as DispNet does. Encoder: 7 stride-2 convs, 16-32-64-128-
256-256-256 channels (times `width`), kernels 7-5-3-3-3-3-3. Pose head: a 1x1 conv to
S * POSE_DIMS[rotation] channels, averaged over space and scaled by 0.01 (SfMLearner; the
translation and rotation scales can be set apart, see ModelConfig), so a fresh network
predicts near-identity motion.

mirrored (off in SfMLearner and the paper): PoseNet also reads every input flipped
left-right, the same motion seen in a mirror, and each pose is the mean of the plain reading
and the mirrored one mapped back (`geometry.pose.MIRROR_SIGNS`: tx, and the rotation's turn
and roll, change sign). The network is then mirror-equivariant by construction: a bias of its
own towards one side cancels, and a left turn and the mirrored right turn are one lesson.
It keeps the direction of time, so the forward motion keeps its sign. The mirror is a flip
about the image centre (mirroring exactly about the principal point, 1.8 px left of centre
at 208 px on KITTI, was measured and not adopted; docs/learning.md section 20).

input_norm="local_contrast" (off in SfMLearner and the paper): each frame as local contrast
over a square window (`local_contrast`) instead of [-1, 1], so the sun's shading of a street
is less of a cue to a turn (docs/learning.md sections 23-25).

ExpNet (explainability=True) shares the encoder and branches off at conv5 with five x2
transposed convs (256-128-64-32-16); masks come from upconv4, 3, 2, 1, i.e. at the same
1/8, 1/4, 1/2, 1/1 sizes as DispNet's disparities. Each mask is sigmoid of one logit per
source, as SfmLearner-Pytorch does; SfMLearner's 2-channel softmax is the same function of
the logit difference, so nothing is lost.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from egodepth.config import POSE_INPUT_NORMS
from egodepth.geometry.pose import MIRROR_SIGNS, POSE_DIMS, pose_vec_to_mat
from egodepth.models.blocks import (
    check_image,
    crop_like,
    init_weights,
    normalize_image,
    scaled,
    strided_conv,
    upconv,
)

ENCODER_CHANNELS = (16, 32, 64, 128, 256, 256, 256)
ENCODER_KERNELS = (7, 5, 3, 3, 3, 3, 3)
EXP_CHANNELS = (256, 128, 64, 32, 16)  # upconv5 ... upconv1
CONTRAST_WINDOW = 9  # pixels, for input_norm="local_contrast"
CONTRAST_FLOOR = 0.01  # the least spread it divides by (image units: about a sensor's noise)


@dataclass
class PoseOutput:
    """pose_vec: [B,S,POSE_DIMS[rotation]] = [t, r] for T_src_from_tgt of every source.
    exp_masks: 4 x [B,S,h,w] finest first (1/1, 1/2, 1/4, 1/8) in [0,1], or None.
    rotation: the parametrization of pose_vec.
    mirror_gap: [B,S,D] with `mirrored`, half the difference between the plain reading and
    the mirrored one mapped back (pose_vec +- mirror_gap are the two), else None."""

    pose_vec: Tensor
    exp_masks: list[Tensor] | None
    rotation: str = "euler"
    mirror_gap: Tensor | None = None

    def T_src_from_tgt(self, rotation: str | None = None) -> Tensor:
        """[B,S,4,4] in float32 (pose vectors from an autocast region are upcast first)."""
        return pose_vec_to_mat(self.pose_vec.float(), rotation or self.rotation)


def _window_mean(t: Tensor, window: int, dim: int) -> Tensor:
    """The mean of t over `window` neighbours along dim (dim < 0), the window cut at the ends
    (avg_pool's count_include_pad=False), from running sums: the cost does not grow with the
    window. The line's mean is taken out first so the float32 sums stay small and exact."""
    h, n = window // 2, t.shape[dim]
    offset = t.mean(dim, keepdim=True)
    sums = F.pad(t - offset, [0, 0] * (-1 - dim) + [h + 1, h]).cumsum(dim)
    total = sums.narrow(dim, window, n) - sums.narrow(dim, 0, n)
    i = torch.arange(n, device=t.device)
    count = (i + h).clamp(max=n - 1) - (i - h).clamp(min=0) + 1
    return total / count.to(t.dtype).view(n, *[1] * (-1 - dim)) + offset


def local_contrast(x: Tensor, window: int = CONTRAST_WINDOW,
                   floor: float = CONTRAST_FLOOR) -> Tensor:
    """x [N,C,H,W] -> each channel less its mean over a window x window neighbourhood, over
    that neighbourhood's standard deviation (at least `floor`). A gain that is constant over
    the window cancels, so a surface reads the same under any light; the windows shrink at
    the borders instead of padding, and a symmetric window keeps a left-right flip exact."""
    def mean(t: Tensor) -> Tensor:  # a row pass, then a column pass: the same window mean
        # (the border windows are rectangles too). Running sums instead of avg_pool2d's
        # passes, whose cost grows with the window: 2.3x faster at 9 pixels, 5.2x at 25, the
        # same means to 2e-7 (`python benchmarks/local_contrast.py`, 1 thread)
        return _window_mean(_window_mean(t, window, -1), window, -2)

    centred = x - mean(x)
    return centred / mean(centred.square()).add(floor**2).sqrt()


def mirror_image(x: Tensor) -> Tensor:
    """x [N,C,H,W] mirrored left-right about the image centre."""
    return x.flip(-1)


class PoseNet(nn.Module):
    """(tgt [B,3,H,W], srcs [B,S,3,H,W]) in [0,1] -> PoseOutput with S = num_sources."""

    def __init__(self, *, num_sources: int = 2, explainability: bool = False,
                 width: float = 1.0, rotation: str = "euler",
                 translation_scale: float = 0.01, rotation_scale: float = 0.01,
                 mirrored: bool = False, input_norm: str = "none",
                 contrast_window: int = CONTRAST_WINDOW):
        super().__init__()
        if num_sources < 1:
            raise ValueError(f"num_sources: expected >= 1, got {num_sources}")
        if width <= 0:
            raise ValueError(f"width: expected > 0, got {width}")
        if rotation not in POSE_DIMS:
            raise ValueError(f"rotation: expected one of {sorted(POSE_DIMS)}, got {rotation!r}")
        if translation_scale <= 0 or rotation_scale <= 0:
            raise ValueError(
                f"translation_scale, rotation_scale: expected > 0, got {translation_scale}, "
                f"{rotation_scale}"
            )
        if input_norm not in POSE_INPUT_NORMS:
            raise ValueError(f"input_norm: expected one of {POSE_INPUT_NORMS}, got {input_norm!r}")
        if contrast_window < 3 or contrast_window % 2 != 1:
            raise ValueError(
                f"contrast_window: expected an odd integer >= 3, got {contrast_window}")
        self.input_norm = input_norm
        self.contrast_window = contrast_window
        self.mirrored = mirrored
        self.num_sources = num_sources
        self.translation_scale = translation_scale
        self.rotation_scale = rotation_scale
        self.explainability = explainability
        self.width = width
        self.rotation = rotation
        self.pose_dims = POSE_DIMS[rotation]
        enc = [scaled(c, width) for c in ENCODER_CHANNELS]
        ins = [3 * (1 + num_sources), *enc[:-1]]
        self.encoder = nn.ModuleList(
            strided_conv(i, o, k) for i, o, k in zip(ins, enc, ENCODER_KERNELS, strict=True)
        )
        self.pose_pred = nn.Conv2d(enc[6], num_sources * self.pose_dims, 1)
        if explainability:
            dec = [scaled(c, width) for c in EXP_CHANNELS]
            self.exp_upconvs = nn.ModuleList(
                upconv(i, o, kernel_size=4) for i, o in zip([enc[4], *dec[:-1]], dec, strict=True)
            )
            # Mask heads on upconv4, 3, 2, 1 (coarsest first here).
            self.predict_mask = nn.ModuleList(
                nn.Conv2d(dec[j], num_sources, 3, padding=1) for j in (1, 2, 3, 4)
            )
        else:
            self.exp_upconvs = None
            self.predict_mask = None
        init_weights(self)

    def forward(self, tgt: Tensor, srcs: Tensor, *, with_masks: bool = True) -> PoseOutput:
        """with_masks=False skips the ExpNet decoder (the backward pass of the BF loss needs
        only poses)."""
        check_image(tgt, "tgt")
        b, _, h, w = tgt.shape
        s = self.num_sources
        if srcs.shape != (b, s, 3, h, w):
            raise ValueError(f"srcs: expected [{b},{s},3,{h},{w}], got {list(srcs.shape)}")
        x = self._normalized(self._stack(tgt, srcs))
        inp = x
        if self.mirrored:  # every input again, mirrored (normalising commutes)
            x = torch.cat([x, mirror_image(x)])
        feats = []
        for stage in self.encoder:
            x = stage(x)
            feats.append(x)
        pose = self.pose_pred(x).mean((2, 3)).reshape(-1, s, self.pose_dims)
        gap = None
        if self.mirrored:  # the mean of the plain reading and the mirrored one, mapped back
            # halves by reshape(2, -1, ...), not split(b) or chunk(2): the exporters cannot
            # prove those give two halves at every batch and fix the graph's batch at the
            # example's (onnxruntime then ran the exported PoseNet at batch 2 only)
            feats = [f.reshape(2, -1, *f.shape[1:])[0] for f in feats]
            plain, flipped = pose.reshape(2, -1, s, self.pose_dims).unbind(0)
            mirror = pose.new_tensor(MIRROR_SIGNS[self.rotation]) * flipped
            pose, gap = (plain + mirror) / 2, self._scaled((plain - mirror) / 2)
        pose_vec = self._scaled(pose)

        masks = None
        if self.explainability and with_masks:
            refs = [feats[3], feats[2], feats[1], feats[0], inp]  # sizes of conv4 ... input
            y = feats[4]
            masks = []
            for j, (up, ref) in enumerate(zip(self.exp_upconvs, refs, strict=True)):
                y = crop_like(up(y), ref)
                if j >= 1:
                    logit = self.predict_mask[j - 1](y)
                    masks.append(torch.sigmoid(logit.reshape(b, s, *logit.shape[-2:])))
            masks = masks[::-1]
        return PoseOutput(pose_vec=pose_vec, exp_masks=masks, rotation=self.rotation,
                          mirror_gap=gap)

    def _stack(self, tgt: Tensor, srcs: Tensor) -> Tensor:
        """tgt [B,3,H,W], srcs [B,S,3,H,W] -> the encoder's input [B,3(1+S),H,W], target first."""
        b, s, _, h, w = srcs.shape
        return torch.cat([tgt, srcs.reshape(b, s * 3, h, w)], 1)

    def _normalized(self, frames: Tensor) -> Tensor:
        """Stacked frames [N,3k,H,W] in [0,1] as the encoder takes them."""
        if self.input_norm == "local_contrast":
            return local_contrast(frames, window=self.contrast_window)
        return normalize_image(frames)

    def _scaled(self, pose: Tensor) -> Tensor:
        """The head's raw numbers [..., D] -> pose-vector units (the two output scales)."""
        return torch.cat(
            [self.translation_scale * pose[..., :3], self.rotation_scale * pose[..., 3:]], -1
        )
