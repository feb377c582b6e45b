"""PoseNet with the optional explainability decoder (ExpNet), as SfMLearner's PoseExpNet.

Input: the target and its S sources stacked on channels, target first, then the sources in
the order given (SfMLearner and SfmLearner-Pytorch put the target first); each image is
mapped from [0,1] to [-1,1] inside, as DispNet does. Encoder: 7 stride-2 convs, 16-32-64-128-
256-256-256 channels (times `width`), kernels 7-5-3-3-3-3-3. Pose head: a 1x1 conv to
S * POSE_DIMS[rotation] channels, averaged over space and scaled by 0.01 (SfMLearner; the
translation and rotation scales can be set apart, see ModelConfig), so a fresh network
predicts near-identity motion.

zero_reference (off in SfMLearner and the paper): PoseNet also answers the same target with
every source replaced by the target itself, whose true motion is the identity, and that
answer is subtracted (from the rotations, or from all six numbers). Whatever the network says
about the place alone then cancels, and a snippet without motion gives exactly the identity.
Both inputs go through the encoder as one batch of 2B (with batch_norm they share its
statistics).

reversed_rotation (off in SfMLearner and the paper): PoseNet also reads the snippet with its
sources in reverse order, whose slot s then holds the frame of forward slot S-1-s, and the
rotations are the mean of both readings (translations: the forward one). A network that
recalls a place's turn instead of measuring it gives the two readings opposite signs there.
It joins the same encoder batch; with zero_reference, each reading is taken less the
reference's answer for the slots it was read from.

mirrored (off in SfMLearner and the paper): PoseNet also reads every input flipped
left-right, the same motion seen in a mirror, and each pose is the mean of the plain reading
and the mirrored one mapped back (`geometry.pose.MIRROR_SIGNS`: tx, and the rotation's turn
and roll, change sign). The network is then mirror-equivariant by construction: a bias of its
own towards one side cancels, and a left turn and the mirrored right turn are one lesson.
Unlike reversed_rotation it keeps the direction of time, so the forward motion keeps its
sign. With the options above, each of their inputs is mirrored too. The mirror is exact
about the principal point: mirror_cx = K[0,2] / W mirrors each column u to 2 cx - u (a flip
and a sub-pixel shift); None flips about the image centre. KITTI's cameras and the synthetic
world have cx 1.8 px left of centre at 208 px, and mirroring about the centre then moves the
focus of expansion of straight driving by 3.7 px (docs/learning.md section 20).

pairs (off in SfMLearner and the paper; monodepth2 reads pairs): every source is read beside
the target on its own, an encoder pass of 6 channels per source, instead of the snippet
stacked on the channels in one pass; the head then gives one pose per pass (and ExpNet one
mask). The passes of a snippet share the weights and nothing else, so no pose can be read
off another, as a stacked PoseNet's constant speed is (docs/learning.md section 40: on
world 3 the lengths it reads are noisier than the speed changes they should follow; worse).

coordinates (off in SfMLearner and the paper): two more encoder inputs, each pixel's column
and row from -1 to 1, the columns about the mirror's axis; appended after the mirror, so a
mirrored image is the mirrored scene seen by the same camera and the mirror stays exact
(docs/learning.md section 26: not better).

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

from egodepth.config import POSE_INPUT_NORMS, SIDEWAYS, ZERO_REFERENCES
from egodepth.geometry.pose import (
    MIRROR_SIGNS,
    POSE_DIMS,
    circular_sideways,
    pose_vec_to_mat,
)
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


def _mean_rotations(pose: Tensor, other: Tensor) -> Tensor:
    """[..., D] pose vectors [t, r]: pose's translations, the mean of both rotations."""
    return torch.cat([pose[..., :3], (pose[..., 3:] + other[..., 3:]) / 2], -1)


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


def mirror_image(x: Tensor, cx: float | None = None) -> Tensor:
    """x [N,C,H,W] mirrored left-right: column u <- column 2 cx W - u (cx = K[0,2] / W), the
    view of a mirrored camera with the same principal point; cx None: about the centre (a flip).
    The flip plus a bilinear shift; border columns the shift brings in repeat the edge."""
    x = x.flip(-1)
    if cx is None:
        return x
    w = x.shape[-1]
    shift = (w - 1) - 2 * cx * w  # pixels: the flipped image sampled at u + shift
    theta = x.new_tensor([[1.0, 0.0, 2 * shift / (w - 1)], [0.0, 1.0, 0.0]])
    grid = F.affine_grid(theta.expand(x.shape[0], 2, 3), list(x.shape), align_corners=True)
    return F.grid_sample(x, grid, padding_mode="border", align_corners=True)


class PoseNet(nn.Module):
    """(tgt [B,3,H,W], srcs [B,S,3,H,W]) in [0,1] -> PoseOutput with S = num_sources."""

    def __init__(self, *, num_sources: int = 2, explainability: bool = False,
                 width: float = 1.0, rotation: str = "euler",
                 translation_scale: float = 0.01, rotation_scale: float = 0.01,
                 zero_init_head: bool = False, batch_norm: bool = False,
                 zero_reference: str = "none", reversed_rotation: bool = False,
                 mirrored: bool = False, mirror_cx: float | None = None,
                 sideways: str = "free", input_norm: str = "none",
                 contrast_floor: float = CONTRAST_FLOOR,
                 contrast_window: int = CONTRAST_WINDOW, coordinates: bool = False,
                 pairs: bool = False):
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
        if zero_reference not in ZERO_REFERENCES:
            raise ValueError(
                f"zero_reference: expected one of {ZERO_REFERENCES}, got {zero_reference!r}"
            )
        if sideways not in SIDEWAYS:
            raise ValueError(f"sideways: expected one of {SIDEWAYS}, got {sideways!r}")
        self.sideways = sideways
        if input_norm not in POSE_INPUT_NORMS:
            raise ValueError(f"input_norm: expected one of {POSE_INPUT_NORMS}, got {input_norm!r}")
        self.input_norm = input_norm
        if contrast_floor <= 0:
            raise ValueError(f"contrast_floor: expected > 0, got {contrast_floor}")
        self.contrast_floor = contrast_floor
        if contrast_window < 3 or contrast_window % 2 != 1:
            raise ValueError(
                f"contrast_window: expected an odd integer >= 3, got {contrast_window}")
        self.contrast_window = contrast_window
        self.coordinates = coordinates
        if pairs and reversed_rotation:
            raise ValueError("reversed_rotation: a pair read backwards is the same pair")
        self.pairs = pairs
        self.zero_reference = zero_reference
        self.reversed_rotation = reversed_rotation
        self.mirrored = mirrored
        if mirror_cx is not None and not 0 < mirror_cx < 1:
            raise ValueError(f"mirror_cx: expected a fraction of the width in (0, 1), "
                             f"got {mirror_cx}")
        self.mirror_cx = mirror_cx
        self.num_sources = num_sources
        self.translation_scale = translation_scale
        self.rotation_scale = rotation_scale
        self.explainability = explainability
        self.width = width
        self.rotation = rotation
        self.pose_dims = POSE_DIMS[rotation]
        enc = [scaled(c, width) for c in ENCODER_CHANNELS]
        per_pass = 1 if pairs else num_sources  # poses (and masks) one encoder pass gives
        ins = [3 * (1 + per_pass) + 2 * coordinates, *enc[:-1]]
        self.encoder = nn.ModuleList(
            strided_conv(i, o, k, batch_norm=batch_norm)
            for i, o, k in zip(ins, enc, ENCODER_KERNELS, strict=True)
        )
        self.pose_pred = nn.Conv2d(enc[6], per_pass * self.pose_dims, 1)
        if explainability:
            dec = [scaled(c, width) for c in EXP_CHANNELS]
            self.exp_upconvs = nn.ModuleList(
                upconv(i, o, kernel_size=4) for i, o in zip([enc[4], *dec[:-1]], dec, strict=True)
            )
            # Mask heads on upconv4, 3, 2, 1 (coarsest first here).
            self.predict_mask = nn.ModuleList(
                nn.Conv2d(dec[j], per_pass, 3, padding=1) for j in (1, 2, 3, 4)
            )
        else:
            self.exp_upconvs = None
            self.predict_mask = None
        init_weights(self)
        if zero_init_head:
            # Every pose starts at the identity, so large output scales do not begin with
            # random motions that the depth would have to explain.
            nn.init.zeros_(self.pose_pred.weight)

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
        rows = b * s if self.pairs else b  # encoder rows per reading (not len(x): an
        # int would fix the exported graph's batch size)
        extra = []  # inputs that join the encoder batch, in this order
        if self.reversed_rotation:
            extra.append(self._normalized(self._stack(tgt, srcs.flip(1))))
        if self.zero_reference != "none":
            extra.append(self._normalized(self._stack(tgt, tgt.unsqueeze(1).expand_as(srcs))))
        n = 1 + len(extra)  # readings before mirroring
        several = n > 1 or self.mirrored
        x = torch.cat([x, *extra]) if extra else x
        if self.mirrored:  # every input again, mirrored (normalising commutes)
            x = torch.cat([x, mirror_image(x, self.mirror_cx)])
        if self.coordinates:  # after the mirror: a mirrored image is seen by the same camera
            x = torch.cat([x, self._coordinates(x)], 1)
        feats = []
        for stage in self.encoder:
            x = stage(x)
            feats.append(x)
        # [readings x B, S, D]: a pair's row is (reading, b, s), so either input lines up
        pose = self.pose_pred(x).mean((2, 3)).reshape(-1, s, self.pose_dims)
        answers = []
        if several:  # (kept off the plain path, so an exported graph keeps a free batch size)
            feats = [f[:rows] for f in feats]
            pose, *answers = pose.split(b)
        gap = None
        if self.mirrored:  # the mean of the plain reading and the mirrored one, mapped back
            signs = pose.new_tensor(MIRROR_SIGNS[self.rotation])
            everything = [pose, *answers]
            mirrored = [signs * r for r in everything[n:]]
            plain = self._combine(everything[0], everything[1:n])
            mirror = self._combine(mirrored[0], mirrored[1:])
            pose, gap = (plain + mirror) / 2, self._scaled((plain - mirror) / 2)
        else:
            pose = self._combine(pose, answers)
        pose_vec = self._scaled(pose)
        if self.sideways == "circular":
            pose_vec = circular_sideways(pose_vec, self.rotation)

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

    def _coordinates(self, x: Tensor) -> Tensor:
        """[N,2,H,W] for x [N,C,H,W]: each pixel's column and row over half the width and
        height, about the mirror's axis (column mirror_cx W as mirror_image takes it, else the
        centre) and the middle row, so that mirroring the image negates the columns it sees."""
        n, _, h, w = x.shape
        axis = (w - 1) / 2 if self.mirror_cx is None else self.mirror_cx * w
        cols = (torch.arange(w, device=x.device, dtype=x.dtype) - axis) * (2 / w)
        rows = (torch.arange(h, device=x.device, dtype=x.dtype) - (h - 1) / 2) * (2 / h)
        grid = torch.stack([cols.expand(h, w), rows.unsqueeze(1).expand(h, w)])
        return grid.expand(n, 2, h, w)

    def _stack(self, tgt: Tensor, srcs: Tensor) -> Tensor:
        """tgt [B,3,H,W], srcs [B,S,3,H,W] -> the encoder's input for one reading: [B,3(1+S),
        H,W], the target first; with pairs [B*S,6,H,W], the target beside each source."""
        b, s, _, h, w = srcs.shape
        if self.pairs:
            return torch.cat([tgt.unsqueeze(1).expand_as(srcs), srcs], 2).reshape(b * s, 6, h, w)
        return torch.cat([tgt, srcs.reshape(b, s * 3, h, w)], 1)

    def _normalized(self, frames: Tensor) -> Tensor:
        """Stacked frames [N,3k,H,W] in [0,1] as the encoder takes them."""
        if self.input_norm == "local_contrast":
            return local_contrast(frames, window=self.contrast_window, floor=self.contrast_floor)
        return normalize_image(frames)

    def _combine(self, pose: Tensor, answers: list[Tensor]) -> Tensor:
        """One reading [B,S,D] with its reversed reading and its reference (answers, in the
        order of the encoder batch) -> the head's numbers for the snippet (linear in all)."""
        answers = list(answers)
        if self.reversed_rotation:
            backwards = answers.pop(0).flip(1)  # slot s <- the reading of the same frame
            pose = _mean_rotations(pose, backwards)
        if self.zero_reference != "none":
            still = answers.pop(0)
            if self.reversed_rotation:  # each reading less the reference of its own slots
                still = _mean_rotations(still, still.flip(1))
            first = 0 if self.zero_reference == "all" else 3
            pose = torch.cat([pose[..., :first], pose[..., first:] - still[..., first:]], -1)
        return pose

    def _scaled(self, pose: Tensor) -> Tensor:
        """The head's raw numbers [..., D] -> pose-vector units (the two output scales)."""
        return torch.cat(
            [self.translation_scale * pose[..., :3], self.rotation_scale * pose[..., 3:]], -1
        )
