"""One training step's forward: a Batch in, the paper's eq. (full) out.

L_total = L_p + lambda_smo L_smo + lambda_reg L_reg + lambda_bf L_bf, summed over scales as
SfMLearner does:
- L_p (eq. exp): at every disparity scale k the target, the sources and K are downsampled to
  that scale (area resampling; K via `scale_intrinsics`), the sources are inverse-warped with
  depth = 1/disp_k, and the L1 error is weighted by the mask of that scale and averaged over
  valid pixels; summed over sources and scales. (SfMLearner's choice; monodepth2 instead
  upsamples every disparity, and mask, to full resolution: loss.multiscale=upsample.)
  With loss.min_reprojection (off by default; monodepth2, not the paper) the sum over sources
  becomes the sum over time distances of the per-pixel minimum over the two sources at that
  distance (t-1 / t+1, t-2 / t+2), and loss.automask also drops pixels that an unwarped
  source matches at least as well (`losses.min_reprojection`).
- mask: ExpNet's E_k per source (baseline, bf) or the attention alpha of scale k
  (attention, bf_attention; `DispOutput.alpha_at_disp_scales`), one map of the target used for
  every source (paper III-C).
- L_smo (eq. smooth): edge-aware smoothness of disp_k against the target at scale k, weighted
  1/2^k as SfMLearner, summed over the 4 scales.
- L_reg: cross-entropy of the mask against 1 at every scale, summed (also for alpha: without
  it alpha = 0 is a trivial minimum of the masked loss).
- L_bf (eq. BF, bf variants): PoseNet run a second time with the roles swapped, see
  `DepthPoseSystem.backward_poses`.
- Not in the paper, off unless set: loss.disparity_anchor (the free disparity level under
  loss.normalize_depth), loss.disparity_ceiling (the same level, held only where a scene's
  nearest pixels near the cap), loss.logit_barrier (DispNet's sigmoid inputs kept where the
  sigmoid has a gradient), loss.lateral_weight ((tx/tz)^2, a prior against sideways motion),
  loss.turn_consistency (PoseNet's rotations follow a known extra turn of the sources) and
  loss.mirror_consistency (PoseNet's plain and mirrored readings agree).
- loss.true_depth (a diagnostic, synthetic data only): the target's true depth in DispNet's
  place and the true moving objects masked out, so that PoseNet alone learns and the terms
  that shape DispNet or its masks are left out (`DepthPoseSystem.true_disparities`);
  with loss.true_occlusion also each source's pixels a nearer surface hides there, with
  loss.true_residual_drop the share of them the true depth and motion explain worst;
  loss.true_depth_blur smooths the true disparity's edges as a learnt one's are.

Networks may run under autocast (bf16/fp16); their outputs are cast to float32 and warping and
losses run with autocast disabled (DESIGN: warping and losses in float32).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from egodepth.config import Config
from egodepth.data.batch import Batch
from egodepth.evaluation.derotate import derotated_poses
from egodepth.geometry import (
    hidden_in_source,
    inverse_warp,
    pose_vec_to_mat,
    rotate_views,
    scale_intrinsics,
)
from egodepth.losses import (
    backward_forward_loss,
    distance_pairs,
    edge_aware_smoothness,
    mask_regularizer,
    min_reprojection,
    normalize_disparity,
    photometric_error,
    reduce_photometric,
    second_order_smoothness,
)
from egodepth.models import DispNet, PoseNet

SKY_DEPTH = 1000.0  # metres, where the ground truth has none (the sky): far, not infinite


@dataclass
class StepOutput:
    """total: scalar eq. (full). terms: the unweighted terms that apply (photometric,
    smoothness, mask_reg, bf), each a scalar. disps: 4 x [B,1,h,w] float32, finest first.
    T_src_from_tgt: [B,S,4,4]. masks: finest-scale mask used [B,S,H,W] (alpha repeated over
    sources for the attention variants) or None. warped: [B,S,3,H,W] finest-scale warped
    sources. photo_error: [B,S,1,H,W] finest-scale unmasked per-pixel error (0 where invalid).
    valid: [B,S,1,H,W] finest-scale validity. attention: DispNet's alpha maps (finest first,
    empty without gates). T_tgt_from_src: [B,S,4,4] backward poses (bf variants) or None."""

    total: Tensor
    terms: dict[str, Tensor]
    disps: list[Tensor]
    T_src_from_tgt: Tensor
    masks: Tensor | None
    warped: Tensor
    photo_error: Tensor
    valid: Tensor
    attention: list[Tensor] = field(default_factory=list)
    T_tgt_from_src: Tensor | None = None


def _lateral_ratio(T: Tensor) -> Tensor:
    """Mean of (tx / tz)^2 over T [B,S,4,4]: sideways motion for the forward motion. The
    forward part is detached, so the term shrinks the sideways motion, never the forward."""
    t = T[..., :3, 3]
    tz = t[..., 2].detach()
    return (t[..., 0] ** 2 / (tz**2 + 1e-4)).mean()


def _yaw_matrices(angle: Tensor) -> Tensor:
    """[...] radians -> [...,4,4]: the camera turning about its y axis (down in KITTI's frame),
    as `data.transforms.yaw_matrix`: the euler pose vector [0, 0, 0, 0, angle, 0]."""
    vec = angle.new_zeros(*angle.shape, 6)
    vec[..., 4] = angle
    return pose_vec_to_mat(vec, "euler")


def turn_sources(srcs: Tensor, K: Tensor, angle: Tensor) -> Tensor:
    """srcs [B,S,3,H,W] with the camera of source s turned by angle [B,S] radians of yaw:
    `data.transforms.rotate_sources` for a batch (its pose becomes R(angle) T_src_from_tgt)."""
    b, s = srcs.shape[:2]
    R = _yaw_matrices(angle.reshape(-1))[:, :3, :3]
    turned = rotate_views(srcs.reshape(b * s, *srcs.shape[2:]), R, K.repeat_interleave(s, 0))
    return turned.reshape(srcs.shape)


def _rotation_gap(R_a: Tensor, R_b: Tensor) -> Tensor:
    """[...,3,3] x2 -> [...]: 2 sin(angle / 2) of the rotation between them, from the chordal
    distance ||R_a - R_b||_F / sqrt(2); about the angle for small ones and, unlike the skew
    part's sin(angle), growing up to 180 degrees (a loss on sin(angle) pushes a rotation that is
    already far off on towards 180 degrees; the first trial run diverged that way)."""
    return ((R_a - R_b).square().sum((-1, -2)) / 2 + 1e-12).sqrt()


def _networks_view(tgt: Tensor, srcs: Tensor, gain: Tensor | None) -> tuple[Tensor, Tensor]:
    """tgt [B,3,H,W] and srcs [B,S,3,H,W] under gain [B,1,H,W] (None: as they are), clipped
    to [0, 1] as an exposure would be."""
    if gain is None:
        return tgt, srcs
    return (tgt * gain).clamp(0, 1), (srcs * gain[:, None]).clamp(0, 1)


def _resize(x: Tensor, size: tuple[int, int]) -> Tensor:
    """[N,C,H,W] -> [N,C,h,w] by area averaging (SfmLearner-Pytorch's downscaling)."""
    if tuple(x.shape[-2:]) == tuple(size):
        return x
    return F.interpolate(x, size=size, mode="area")


def _metric_truth(batch: Batch, option: str) -> Tensor:
    """The target's true depth in metres [B,1,H,W], the sky SKY_DEPTH away, for the oracle
    masks of `option`, which also need the true motion."""
    if batch.gt_T_src_from_tgt is None:
        raise ValueError(f"{option}: the batch has no gt_T_src_from_tgt")
    depth = batch.gt_depth.float()
    return torch.where(depth > 0, depth, torch.full_like(depth, SKY_DEPTH))


class DepthPoseSystem(nn.Module):
    """DispNet + PoseNet + the loss of the configured variant (cfg.variant)."""

    def __init__(self, disp_net: DispNet, pose_net: PoseNet, cfg: Config):
        super().__init__()
        if cfg.uses_attention and not disp_net.attention:
            raise ValueError(f"disp_net: variant {cfg.variant!r} needs attention gates")
        if cfg.uses_explainability and not pose_net.explainability:
            raise ValueError(f"pose_net: variant {cfg.variant!r} needs the explainability decoder")
        if pose_net.num_sources != cfg.data.snippet_length - 1:
            raise ValueError(
                f"pose_net: num_sources={pose_net.num_sources} does not match "
                f"data.snippet_length={cfg.data.snippet_length}"
            )
        if not 1 <= cfg.loss.num_scales <= 4:
            raise ValueError(f"cfg.loss.num_scales: expected 1..4, got {cfg.loss.num_scales}")
        if cfg.loss.automask and not cfg.loss.min_reprojection:
            raise ValueError("cfg.loss.automask needs cfg.loss.min_reprojection=true")
        lw = cfg.loss
        if (lw.true_occlusion or lw.true_residual_drop > 0 or lw.true_depth_blur > 1) \
                and not lw.true_depth:
            raise ValueError("cfg.loss.true_occlusion, true_residual_drop and true_depth_blur "
                             "need cfg.loss.true_depth=true")
        if lw.true_depth_blur > 1 and lw.true_depth_blur % 2 == 0:
            raise ValueError(f"cfg.loss.true_depth_blur: expected an odd width, got "
                             f"{lw.true_depth_blur}")
        if cfg.loss.mirror_consistency > 0 and not pose_net.mirrored:
            raise ValueError("cfg.loss.mirror_consistency needs cfg.model.pose_mirrored=true")
        self.disp_net = disp_net
        self.pose_net = pose_net
        self.cfg = cfg
        self.rotation = cfg.model.rotation

    def backward_poses(self, tgt: Tensor, srcs: Tensor) -> Tensor:
        """T_tgt_from_src [B,S,4,4] for the BF loss (paper III-B: "changing the order of the
        concatenation").

        For each source s the PoseNet input is the forward one with the target and source s
        swapped: target slot <- I_s, source slot s <- I_t, the other slots unchanged; output
        slot s is then T_{I_t from I_s} = T_tgt_from_src for that source, the other slots
        are discarded. The layout (target first, S source slots) stays PoseNet's.
        With loss.bf_input=mirror the source slots are then put in reverse order and the
        answer read from slot S-1-s. Sources come symmetric about the target (offsets
        -h..-1, 1..h), so I_t then sits in the slot of offset -o_s, its true offset from
        I_s. Why: slot s always holds a frame at offset o_s, and a PoseNet trained forwards
        answers a swapped input with slot s's usual motion, not its inverse (measured on
        trained checkpoints, docs/learning.md section 9); L_bf then has to teach it the
        reverse and pulls the forward translations with it. Mirrored, a forward-trained
        PoseNet already answers with nearly the inverse translation.
        The S backward inputs run as one PoseNet call of batch B*S, without ExpNet.
        tgt: [B,3,H,W], srcs: [B,S,3,H,W].
        """
        b, s = srcs.shape[:2]
        swap = torch.eye(s, dtype=torch.bool, device=srcs.device).view(1, s, s, 1, 1, 1)
        # sw_srcs[b, k, j] = tgt if j == k else srcs[b, j]: [B,S(swap),S(slot),3,H,W]
        sw_srcs = torch.where(swap, tgt[:, None, None], srcs[:, None])
        idx = torch.arange(s, device=srcs.device)
        read = idx
        if self.cfg.loss.bf_input == "mirror":
            sw_srcs = sw_srcs.flip(2)
            read = s - 1 - idx
        out = self.pose_net(
            srcs.reshape(b * s, *srcs.shape[2:]),
            sw_srcs.reshape(b * s, s, *srcs.shape[2:]),
            with_masks=False,
        )
        T_all = out.T_src_from_tgt(self.rotation).reshape(b, s, s, 4, 4)
        return T_all[:, idx, read]

    def turn_consistency(self, tgt: Tensor, srcs: Tensor, K: Tensor, T_fwd: Tensor) -> Tensor:
        """The extra-turn consistency term (loss.turn_consistency): each source s is turned by
        a known yaw d_s = rate x o_s (o_s its frame offset, rate drawn per snippet in
        +-loss.turn_consistency_deg a frame; a homography, exact for any depth, as
        `data.augment.yaw_rate_deg`), PoseNet reads the turned snippet, and its rotation there
        is compared with R(d_s) R_s, R_s its rotation on the snippet as it is (detached: the
        answer to the plain snippet is the reference, the turned reading learns to follow).
        Returns the sum over sources of the rotation gap (2 sin(angle / 2), about the angle in
        radians), averaged over the batch. tgt [B,3,H,W], srcs [B,S,3,H,W], K [B,3,3],
        T_fwd [B,S,4,4].
        """
        b, s = srcs.shape[:2]
        half = s // 2
        offsets = torch.tensor([o for o in range(-half, half + 1) if o != 0],
                               dtype=torch.float32, device=srcs.device)
        rate = (torch.rand(b, 1, device=srcs.device) * 2 - 1) * math.radians(
            self.cfg.loss.turn_consistency_deg)
        angle = rate * offsets
        out = self.pose_net(tgt, turn_sources(srcs, K, angle), with_masks=False)
        R_turned = out.T_src_from_tgt(self.rotation)[..., :3, :3]
        R_expected = _yaw_matrices(angle)[..., :3, :3] @ T_fwd[..., :3, :3].detach()
        return _rotation_gap(R_turned, R_expected).sum(-1).mean()

    def _disparity_anchor(self, disps: list[Tensor]) -> Tensor:
        """(log mean disparity - log of the anchor level)^2, averaged over images and
        summed over scales; the mean arithmetic or geometric (loss.disparity_anchor_mean).
        With loss.normalize_depth every other term ignores the disparity's overall level;
        the anchor holds it away from the cap, where DispNet's sigmoid has no gradient left."""
        level = self.disp_net.beta + self.disp_net.alpha * self.cfg.loss.disparity_anchor_level
        if self.cfg.loss.disparity_anchor_mean == "geometric":
            log_means = [d.log().mean((1, 2, 3)) for d in disps]
        else:
            log_means = [d.mean((1, 2, 3)).log() for d in disps]
        return sum(((m - math.log(level)) ** 2).mean() for m in log_means)

    def _disparity_ceiling(self, disps: list[Tensor]) -> Tensor:
        """A one-sided anchor: relu(log q - log ceiling)^2 per image, q its
        loss.disparity_ceiling_quantile disparity and ceiling beta + level * alpha; averaged
        over images, summed over scales. Its value is the top pixels' excess but its gradient
        goes through the geometric mean only (q / geometric mean is detached), so it scales
        the whole map, which normalize_depth does not see, and only while the nearest pixels
        have no room left: an image with room feels nothing."""
        lw = self.cfg.loss
        ceiling = self.disp_net.beta + self.disp_net.alpha * lw.disparity_ceiling_level
        total = disps[0].new_zeros(())
        for d in disps:
            log_d = d.flatten(1).log()
            level = log_d.mean(1)
            top = torch.quantile(log_d.detach(), lw.disparity_ceiling_quantile, dim=1)
            excess = level + (top - level.detach()) - math.log(ceiling)
            total = total + F.relu(excess).pow(2).mean()
        return total

    def _logit_barrier(self, logits: list[Tensor]) -> Tensor:
        """relu(|z| - loss.logit_barrier_level)^2 averaged over pixels, summed over scales."""
        level = self.cfg.loss.logit_barrier_level
        return sum(F.relu(z.abs() - level).pow(2).mean() for z in logits)

    def _smoothness(self, disp: Tensor, img: Tensor) -> Tensor:
        lw = self.cfg.loss
        if lw.smooth_normalize:
            disp = normalize_disparity(disp)
        if lw.smoothness == "second_order":
            return second_order_smoothness(disp)
        return edge_aware_smoothness(disp, img, normalize=False)

    def true_disparities(self, batch: Batch, sizes: list[tuple[int, int]]
                         ) -> tuple[list[Tensor], list[Tensor] | None]:
        """loss.true_depth: the target's true disparity at each of `sizes` (finest first),
        under loss.normalize_depth divided as DispNet's is, by the image's mean depth (over
        the pixels with ground truth: the sky, SKY_DEPTH away, would otherwise set the unit);
        and the static mask 1 - moving_mask at each size [B,1,1,h,w] (None without one),
        [B,S,1,h,w] where loss.true_occlusion or loss.true_residual_drop mask per source.
        What this loss teaches PoseNet given a perfect DispNet and perfect masks
        (docs/learning.md section 41)."""
        if batch.gt_depth is None:
            raise ValueError("loss.true_depth: the batch has no gt_depth (the prepared data "
                             "of a synthetic world have it)")
        depth = batch.gt_depth.float()
        known = depth > 0
        if self.cfg.loss.normalize_depth:
            mean = (depth * known).sum((2, 3), keepdim=True) / known.sum((2, 3), keepdim=True)
            depth = depth / mean.clamp_min(1e-6)
            sky = SKY_DEPTH / mean.clamp_min(1e-6)
        else:
            sky = torch.full_like(depth, SKY_DEPTH)
        disp = 1.0 / torch.where(known, depth, sky.expand_as(depth))
        if self.cfg.loss.true_depth_blur > 1:  # a box over the disparity, edges smoothed
            k = self.cfg.loss.true_depth_blur
            disp = F.avg_pool2d(disp, k, stride=1, padding=k // 2, count_include_pad=False)
        disps = [_resize(disp, size) for size in sizes]
        if batch.moving_mask is None:
            return disps, None
        static = (1.0 - batch.moving_mask.float()).unsqueeze(1)  # [B,1,1,H,W]
        if self.cfg.loss.true_occlusion:
            static = static * (1.0 - self._true_hidden(batch))
        if self.cfg.loss.true_residual_drop > 0:
            static = static * self._true_residual_keep(batch)
        return disps, [F.interpolate(static.flatten(0, 1), size=size, mode="nearest")
                       .reshape(*static.shape[:3], *size) for size in sizes]

    def _true_residual_keep(self, batch: Batch) -> Tensor:
        """loss.true_residual_drop = q: [B,S,1,H,W] 0 on the q of each source's in-view pixels
        whose L1 at the true depth and motion is largest (what no depth and no pose explain:
        occlusions, resampling at edges), 1 elsewhere."""
        depth = _metric_truth(batch, "loss.true_residual_drop")
        b, s, _, h, w = batch.srcs.shape
        warped, valid = inverse_warp(batch.srcs.float().reshape(b * s, 3, h, w),
                                     depth.repeat_interleave(s, 0),
                                     batch.gt_T_src_from_tgt.float().reshape(b * s, 4, 4),
                                     batch.K.float().repeat_interleave(s, 0))
        error = (warped - batch.tgt.float().repeat_interleave(s, 0)).abs().mean(1)
        error = torch.where(valid[:, 0] > 0, error, torch.nan).flatten(1)
        limit = torch.nanquantile(error, 1.0 - self.cfg.loss.true_residual_drop, dim=1)
        keep = ~(error > limit[:, None])  # nan (out of view) compares false: kept
        return keep.float().reshape(b, s, 1, h, w)

    def _true_hidden(self, batch: Batch) -> Tensor:
        """loss.true_occlusion: [B,S,1,H,W] 1 where a nearer surface hides a target pixel in
        that source, from the true depth (metric, the sky SKY_DEPTH away) and true motion."""
        depth = _metric_truth(batch, "loss.true_occlusion")
        b, s = batch.gt_T_src_from_tgt.shape[:2]
        hidden = hidden_in_source(depth.repeat_interleave(s, 0),
                                  batch.gt_T_src_from_tgt.float().reshape(b * s, 4, 4),
                                  batch.K.float().repeat_interleave(s, 0))
        return hidden.reshape(b, s, 1, *depth.shape[-2:])

    def _min_reprojection_loss(self, error: Tensor, valid: Tensor, mask: Tensor | None,
                               tgt: Tensor, srcs: Tensor) -> Tensor:
        """monodepth2's variant of L_p at one scale: the per-pixel minimum over the two
        sources at each time distance, one before the target and one after (auto-masked if
        configured, weighted by the chosen source's mask), summed over the distances.
        monodepth2's sources are t-1 and t+1, so for 3-frame snippets this is its minimum.
        Over all four sources of a 5-frame snippet t-1 or t+1 wins nearly every pixel (half
        the parallax and the occlusions of t-2, t+2), and t±2's poses get almost no gradient:
        PoseNet trained so on world 3 with the true depth read their translations at 5-18 %
        of their length, t±1's at 96-114 % (docs/learning.md section 42)."""
        identity = None
        if self.cfg.loss.automask:
            identity = photometric_error(tgt, srcs, ssim_weight=self.cfg.loss.ssim_weight)
        loss = error.new_zeros(())
        for pair in distance_pairs(error.shape[1]):
            best, keep, index = min_reprojection(
                error[:, pair], valid[:, pair], None if identity is None else identity[:, pair])
            m = mask
            if m is not None and m.shape[1] > 1:  # one explainability mask per source
                m = m[:, pair].gather(1, index)
            loss = loss + reduce_photometric(best, keep, m)
        return loss

    def scale_masks(self, disp_out, pose_out) -> list[Tensor] | None:
        """The photometric mask of every scale, finest first, float32: the attention alpha of
        the target [B,1,1,h,w] (shared by every source) or ExpNet's [B,S,1,h,w]; or None."""
        if self.cfg.uses_attention:
            return [a.float().unsqueeze(1) for a in disp_out.alpha_at_disp_scales()]
        if pose_out.exp_masks is not None:
            return [m.float().unsqueeze(2) for m in pose_out.exp_masks]
        return None

    def photometric(self, tgt: Tensor, srcs: Tensor, K: Tensor, disps: list[Tensor],
                    T_src_from_tgt: Tensor, scale_masks: list[Tensor] | None,
                    *, per_snippet: bool = False, normalize: bool | None = None
                    ) -> tuple[Tensor, Tensor, tuple]:
        """L_p summed over the scales, the masks' L_reg, and the finest scale's (warped,
        error * valid, valid, mask), all float32. per_snippet: L_p as the sum of each
        snippet's own L_p (its own valid-pixel means), so that one snippet's loss does not
        depend on the others in the batch (test-time refinement); training averages over
        the batch as SfMLearner does. normalize: divide the depth by its mean
        (None: loss.normalize_depth; false for disparities already in that unit)."""
        b, s, _, H, W = srcs.shape
        lw = self.cfg.loss
        photo = tgt.new_zeros(())
        reg = tgt.new_zeros(())
        finest = None
        upsample = lw.multiscale == "upsample"
        normalize = lw.normalize_depth if normalize is None else normalize
        for k in range(lw.num_scales):
            disp = disps[k]
            h, w = disp.shape[-2:]
            tgt_p = _resize(tgt, (h, w))  # the target L_p compares with
            disp_warp = disp
            if upsample and k > 0:  # warp at the input size: a coarse scale's L_p
                # then sees the same pixels as the finest (monodepth2, section 3.3)
                disp_warp = F.interpolate(disp, size=(H, W), mode="bilinear",
                                          align_corners=False)
                h, w = H, W
                tgt_p = tgt
            srcs_k = _resize(srcs.reshape(b * s, 3, H, W), (h, w))
            K_k = scale_intrinsics(K, w / W, h / H)
            depth = 1.0 / disp_warp
            if normalize:
                depth = depth / depth.mean((2, 3), keepdim=True)
            depth = depth.repeat_interleave(s, 0)  # [B*S,1,h,w], b-major as srcs_k
            warped, valid = inverse_warp(
                srcs_k, depth, T_src_from_tgt.reshape(b * s, 4, 4), K_k.repeat_interleave(s, 0)
            )
            warped = warped.reshape(b, s, 3, h, w)
            valid = valid.reshape(b, s, 1, h, w)
            srcs_k = srcs_k.reshape(b, s, 3, h, w)
            error = photometric_error(tgt_p, warped, ssim_weight=lw.ssim_weight)
            mask = None
            if scale_masks is not None:
                mask = scale_masks[k]
                if mask.shape[-2:] != disp.shape[-2:]:
                    raise ValueError(f"mask at scale {k}: expected "
                                     f"{list(disp.shape[-2:])}, got {list(mask.shape)}")
                reg = reg + mask_regularizer(mask)
                if mask.shape[-2:] != (h, w):
                    mask = F.interpolate(mask.flatten(0, 1), size=(h, w), mode="bilinear",
                                         align_corners=False).reshape(*mask.shape[:3], h, w)
            parts = [slice(i, i + 1) for i in range(b)] if per_snippet else [slice(None)]
            for j in parts:
                m = None if mask is None else mask[j]
                if lw.min_reprojection:
                    photo = photo + self._min_reprojection_loss(
                        error[j], valid[j], m, tgt_p[j], srcs_k[j])
                else:
                    photo = photo + reduce_photometric(error[j], valid[j], m,
                                                       over_valid=lw.photometric_over_valid)
            if k == 0:
                finest = (warped, error * valid, valid, mask)
        return photo, reg, finest

    def _disp_terms(self, photo: Tensor, disps: list[Tensor], disp_out, tgt: Tensor
                    ) -> tuple[dict[str, Tensor], Tensor]:
        """L_p and the terms that shape DispNet (smoothness, anchor, ceiling, barrier), and
        their weighted sum."""
        lw = self.cfg.loss
        smooth = sum(self._smoothness(disps[k], _resize(tgt, disps[k].shape[-2:]))
                     / lw.smooth_scale_decay**k for k in range(lw.num_scales))
        terms = {"photometric": photo, "smoothness": smooth}
        total = photo + lw.smooth_weight * smooth
        if lw.disparity_anchor > 0:
            terms["disparity_anchor"] = self._disparity_anchor(disps)
            total = total + lw.disparity_anchor * terms["disparity_anchor"]
        if lw.disparity_ceiling > 0:
            terms["disparity_ceiling"] = self._disparity_ceiling(disps)
            total = total + lw.disparity_ceiling * terms["disparity_ceiling"]
        if lw.logit_barrier > 0 and disp_out.logits:
            terms["logit_barrier"] = self._logit_barrier([z.float() for z in disp_out.logits])
            total = total + lw.logit_barrier * terms["logit_barrier"]
        return terms, total

    def forward(self, batch: Batch) -> StepOutput:
        tgt, srcs, K = batch.tgt, batch.srcs, batch.K
        if tgt.dim() != 4 or tgt.shape[1] != 3:
            raise ValueError(f"batch.tgt: expected [B,3,H,W], got {list(tgt.shape)}")
        b, _, H, W = tgt.shape
        if srcs.dim() != 5 or srcs.shape[0] != b or srcs.shape[2:] != (3, H, W):
            raise ValueError(f"batch.srcs: expected [{b},S,3,{H},{W}], got {list(srcs.shape)}")
        if K.shape != (b, 3, 3):
            raise ValueError(f"batch.K: expected [{b},3,3], got {list(K.shape)}")
        s = srcs.shape[1]

        # what the networks see (augment.relight, PoseNet's augment.mover_probability); the
        # loss below compares tgt and srcs
        tgt_in, srcs_in = _networks_view(tgt, srcs, batch.net_gain)
        pose_tgt_in, pose_srcs_in = tgt_in, srcs_in
        if batch.pose_frames is not None:
            pose_tgt_in, pose_srcs_in = _networks_view(
                batch.pose_frames[:, 0], batch.pose_frames[:, 1:], batch.net_gain)
        true_depth = self.cfg.loss.true_depth
        disp_out = None if true_depth else self.disp_net(tgt_in)
        pose_out = self.pose_net(pose_tgt_in, pose_srcs_in)
        if self.cfg.loss.pose_passes > 1:
            vec = derotated_poses(self.pose_net, pose_tgt_in, pose_srcs_in, K,
                                  pose_out.pose_vec, passes=self.cfg.loss.pose_passes,
                                  translation=self.cfg.model.pose_pass_translation)
            pose_out = replace(pose_out, pose_vec=vec)
        T_bwd = self.backward_poses(pose_tgt_in, pose_srcs_in) if self.cfg.uses_bf else None

        with torch.autocast(device_type=tgt.device.type, enabled=False):
            tgt32, srcs32, K32 = tgt.float(), srcs.float(), K.float()
            T_fwd = pose_out.T_src_from_tgt(self.rotation)
            lw = self.cfg.loss
            if true_depth:  # no DispNet: none of the terms that shape it or its masks
                # DispNet's output sizes: each of its stages halves with ceil
                sizes = [(-(-H // 2**k), -(-W // 2**k)) for k in range(lw.num_scales)]
                disps, scale_masks = self.true_disparities(batch, sizes)
                attention = []
                photo, reg, finest = self.photometric(tgt32, srcs32, K32, disps, T_fwd,
                                                      scale_masks, normalize=False)
                terms = {"photometric": photo}
                total = photo
            else:
                disps = [d.float() for d in disp_out.disps]
                attention = [a.float() for a in disp_out.attention]
                scale_masks = self.scale_masks(disp_out, pose_out)
                photo, reg, finest = self.photometric(tgt32, srcs32, K32, disps, T_fwd,
                                                      scale_masks)
                terms, total = self._disp_terms(photo, disps, disp_out, tgt32)
            if lw.lateral_weight > 0:
                terms["lateral"] = _lateral_ratio(T_fwd)
                total = total + lw.lateral_weight * terms["lateral"]
            if lw.turn_consistency > 0 and self.training:
                terms["turn"] = self.turn_consistency(pose_tgt_in.float(),
                                                      pose_srcs_in.float(), K32, T_fwd)
                total = total + lw.turn_consistency * terms["turn"]
            if lw.mirror_consistency > 0:
                # sum over sources and pose numbers, mean over the batch
                terms["mirror"] = pose_out.mirror_gap.float().abs().sum((-1, -2)).mean()
                total = total + lw.mirror_consistency * terms["mirror"]
            if scale_masks is not None and not true_depth:  # true masks are not learnt
                terms["mask_reg"] = reg
                total = total + lw.mask_reg_weight * reg
            if T_bwd is not None:
                T_bwd = T_bwd.float()
                terms["bf"] = backward_forward_loss(
                    T_fwd, T_bwd, translation_weight=lw.bf_translation_weight
                )
                total = total + lw.bf_weight * terms["bf"]

        warped0, error0, valid0, mask0 = finest
        masks = None
        if mask0 is not None:
            masks = mask0[:, :, 0].expand(b, s, *mask0.shape[-2:])
        return StepOutput(
            total=total,
            terms=terms,
            disps=disps,
            T_src_from_tgt=T_fwd,
            masks=masks,
            warped=warped0,
            photo_error=error0,
            valid=valid0,
            attention=attention,
            T_tgt_from_src=T_bwd,
        )
