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
  sigmoid has a gradient) and loss.mirror_consistency (PoseNet's plain and mirrored readings
  agree).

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
from egodepth.geometry import inverse_warp, scale_intrinsics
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

# loss.disparity_ceiling's quantile: an image's nearest pixels, less a few outliers
CEILING_QUANTILE = 0.99
# loss.logit_barrier's band: the sigmoid's gradient at 12 is 2.5e-5 of its peak; a healthy
# run's logits reach ~9 on its spikiest batches (docs/learning.md section 39)
LOGIT_BAND = 12.0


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


def _resize(x: Tensor, size: tuple[int, int]) -> Tensor:
    """[N,C,H,W] -> [N,C,h,w] by area averaging (SfmLearner-Pytorch's downscaling)."""
    if tuple(x.shape[-2:]) == tuple(size):
        return x
    return F.interpolate(x, size=size, mode="area")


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
        The source slots are then put in reverse order and the answer read from slot S-1-s.
        Sources come symmetric about the target (offsets
        -h..-1, 1..h), so I_t then sits in the slot of offset -o_s, its true offset from
        I_s. Why: slot s always holds a frame at offset o_s, and a PoseNet trained forwards
        answers a swapped input with slot s's usual motion, not its inverse (measured on
        trained checkpoints, docs/learning.md section 9); L_bf then has to teach it the
        reverse and pulls the forward translations with it. Mirrored, a forward-trained
        PoseNet already answers with nearly the inverse translation (swapping in place was
        measured and not adopted).
        The S backward inputs run as one PoseNet call of batch B*S, without ExpNet.
        tgt: [B,3,H,W], srcs: [B,S,3,H,W].
        """
        b, s = srcs.shape[:2]
        swap = torch.eye(s, dtype=torch.bool, device=srcs.device).view(1, s, s, 1, 1, 1)
        # sw_srcs[b, k, j] = tgt if j == k else srcs[b, j]: [B,S(swap),S(slot),3,H,W]
        sw_srcs = torch.where(swap, tgt[:, None, None], srcs[:, None])
        idx = torch.arange(s, device=srcs.device)
        sw_srcs = sw_srcs.flip(2)
        read = s - 1 - idx
        out = self.pose_net(
            srcs.reshape(b * s, *srcs.shape[2:]),
            sw_srcs.reshape(b * s, s, *srcs.shape[2:]),
            with_masks=False,
        )
        T_all = out.T_src_from_tgt(self.rotation).reshape(b, s, s, 4, 4)
        return T_all[:, idx, read]

    def _disparity_anchor(self, disps: list[Tensor]) -> Tensor:
        """(log mean disparity - log of the anchor level)^2, averaged over images and
        summed over scales. With loss.normalize_depth every other term ignores the
        disparity's overall level; the anchor holds it away from the cap, where DispNet's
        sigmoid has no gradient left."""
        level = self.disp_net.beta + self.disp_net.alpha * self.cfg.loss.disparity_anchor_level
        log_means = [d.mean((1, 2, 3)).log() for d in disps]
        return sum(((m - math.log(level)) ** 2).mean() for m in log_means)

    def _disparity_ceiling(self, disps: list[Tensor]) -> Tensor:
        """A one-sided anchor: relu(log q - log ceiling)^2 per image, q its
        CEILING_QUANTILE disparity and ceiling beta + level * alpha; averaged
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
            top = torch.quantile(log_d.detach(), CEILING_QUANTILE, dim=1)
            excess = level + (top - level.detach()) - math.log(ceiling)
            total = total + F.relu(excess).pow(2).mean()
        return total

    def _logit_barrier(self, logits: list[Tensor]) -> Tensor:
        """relu(|z| - LOGIT_BAND)^2 averaged over pixels, summed over scales."""
        return sum(F.relu(z.abs() - LOGIT_BAND).pow(2).mean() for z in logits)

    def _smoothness(self, disp: Tensor, img: Tensor, weight: Tensor | None = None) -> Tensor:
        lw = self.cfg.loss
        if lw.smooth_normalize:
            disp = normalize_disparity(disp)
        if lw.smoothness == "second_order":
            return second_order_smoothness(disp)
        return edge_aware_smoothness(disp, img, normalize=False, weight=weight)

    def _smoothness_weights(self, disps: list[Tensor]) -> list[Tensor | None]:
        """Per scale: 1 + (loss.automask_smoothness - 1) x the pixels the auto-mask dropped
        at every time distance (at the disparity's size), or None (one weight)."""
        gain = self.cfg.loss.automask_smoothness
        dropped = getattr(self, "_dropped", [])
        if gain == 1.0 or len(dropped) != len(disps):
            return [None] * len(disps)
        return [1.0 + (gain - 1.0) * F.adaptive_avg_pool2d(d, disp.shape[-2:])
                for d, disp in zip(dropped, disps)]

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
        kept = []
        for pair in distance_pairs(error.shape[1]):
            best, keep, index = min_reprojection(
                error[:, pair], valid[:, pair], None if identity is None else identity[:, pair])
            kept.append(keep)
            m = mask
            if m is not None and m.shape[1] > 1:  # one explainability mask per source
                m = m[:, pair].gather(1, index)
            loss = loss + reduce_photometric(best, keep, m)
        # the pixels every distance drops, [B,1,h,w], for the smoothness's weight
        self._dropped.append(1.0 - torch.stack(kept).amax(0)[:, 0].detach())
        return loss

    def _automask_per_pair(self, valid: Tensor, error: Tensor, identity: Tensor) -> Tensor:
        """valid [B,S,1,h,w] less, for both sources of each time distance, the pixels where
        the pair's best warped error is no better than its best unwarped one (monodepth2's
        auto-mask rule, without its minimum in the loss)."""
        keep = valid.clone()
        kept = []
        for pair in distance_pairs(error.shape[1]):
            big = torch.where(valid[:, pair] > 0, error[:, pair],
                              torch.full_like(error[:, pair], torch.finfo(error.dtype).max))
            k = (big.amin(1, keepdim=True) < identity[:, pair].amin(1, keepdim=True)).to(keep)
            keep[:, pair] = keep[:, pair] * k
            kept.append(k)
        self._dropped.append(1.0 - torch.stack(kept).amax(0)[:, 0].detach())
        return keep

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
        self._dropped = []  # filled by _min_reprojection_loss, one map a scale (and part)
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
                if lw.min_reprojection and getattr(self, "step", 0) >= lw.min_reprojection_from_step:
                    photo = photo + self._min_reprojection_loss(
                        error[j], valid[j], m, tgt_p[j], srcs_k[j])
                else:
                    keep = valid[j]
                    if lw.automask:  # H6: monodepth2's per-pixel rule, on the sum
                        identity = photometric_error(tgt_p[j], srcs_k[j],
                                                     ssim_weight=lw.ssim_weight)
                        keep = self._automask_per_pair(keep, error[j], identity)
                    photo = photo + reduce_photometric(error[j], keep, m,
                                                       over_valid=lw.photometric_over_valid)
            if k == 0:
                finest = (warped, error * valid, valid, mask)
        return photo, reg, finest

    def _disp_terms(self, photo: Tensor, disps: list[Tensor], disp_out, tgt: Tensor
                    ) -> tuple[dict[str, Tensor], Tensor]:
        """L_p and the terms that shape DispNet (smoothness, anchor, ceiling, barrier), and
        their weighted sum."""
        lw = self.cfg.loss
        weights = self._smoothness_weights(disps)
        smooth = sum(self._smoothness(disps[k], _resize(tgt, disps[k].shape[-2:]), weights[k])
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

        disp_out = self.disp_net(tgt)
        pose_out = self.pose_net(tgt, srcs)
        if self.cfg.loss.pose_passes > 1:
            vec = derotated_poses(self.pose_net, tgt, srcs, K, pose_out.pose_vec,
                                  passes=self.cfg.loss.pose_passes)
            pose_out = replace(pose_out, pose_vec=vec)
        T_bwd = self.backward_poses(tgt, srcs) if self.cfg.uses_bf else None

        with torch.autocast(device_type=tgt.device.type, enabled=False):
            tgt32, srcs32, K32 = tgt.float(), srcs.float(), K.float()
            T_fwd = pose_out.T_src_from_tgt(self.rotation)
            lw = self.cfg.loss
            disps = [d.float() for d in disp_out.disps]
            attention = [a.float() for a in disp_out.attention]
            scale_masks = self.scale_masks(disp_out, pose_out)
            photo, reg, finest = self.photometric(tgt32, srcs32, K32, disps, T_fwd, scale_masks)
            terms, total = self._disp_terms(photo, disps, disp_out, tgt32)
            if lw.mirror_consistency > 0:
                # sum over sources and pose numbers, mean over the batch
                terms["mirror"] = pose_out.mirror_gap.float().abs().sum((-1, -2)).mean()
                total = total + lw.mirror_consistency * terms["mirror"]
            if self._dropped:  # a diagnostic, not in the total
                terms["automask_dropped"] = self._dropped[0].mean()
            if scale_masks is not None:
                terms["mask_reg"] = reg
                total = total + lw.mask_reg_weight * reg
            if T_bwd is not None:
                T_bwd = T_bwd.float()
                terms["bf"] = backward_forward_loss(T_fwd, T_bwd)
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
