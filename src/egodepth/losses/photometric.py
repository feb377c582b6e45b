"""Photometric reconstruction loss (paper eq. exp), masked by explainability E or attention alpha.

L_p = sum_s (1/|V_s|) sum_{p in V_s} M_s(p) * err_s(p), where err_s is the per-pixel L1 between
the target and the warped source s averaged over channels (optionally mixed with SSIM), V_s the
pixels whose reprojection lands inside source s, and M_s the mask (1 without one). Sources are
summed as in the paper and SfMLearner; pixels are averaged over the batch's valid ones.
"""

from __future__ import annotations

import torch
from kornia.metrics import ssim
from torch import Tensor


def _check_warped(tgt: Tensor, warped: Tensor) -> None:
    if tgt.dim() != 4:
        raise ValueError(f"tgt: expected [B,C,H,W], got {list(tgt.shape)}")
    b, c, h, w = tgt.shape
    if warped.dim() != 5 or warped.shape[0] != b or warped.shape[2:] != (c, h, w):
        raise ValueError(f"warped: expected [{b},S,{c},{h},{w}], got {list(warped.shape)}")


def photometric_error(tgt: Tensor, warped: Tensor, *, ssim_weight: float = 0.0) -> Tensor:
    """Per-pixel error of every warped source. tgt: [B,3,H,W], warped: [B,S,3,H,W] -> [B,S,1,H,W].

    err = (1 - w) * mean_c |tgt - warped| + w * (1 - SSIM) / 2 with w = ssim_weight (0 = the
    paper's pure L1; 0.85 = monodepth2's mix; kornia's 3x3 Gaussian-window SSIM).
    """
    _check_warped(tgt, warped)
    if not 0.0 <= ssim_weight <= 1.0:
        raise ValueError(f"ssim_weight: expected in [0, 1], got {ssim_weight}")
    b, s, c, h, w = warped.shape
    tgt_rep = tgt.unsqueeze(1).expand_as(warped)
    err = (tgt_rep - warped).abs().mean(2, keepdim=True)
    if ssim_weight > 0:
        flat_t = tgt_rep.reshape(b * s, c, h, w)
        flat_w = warped.reshape(b * s, c, h, w)
        dssim = ((1 - ssim(flat_t, flat_w, window_size=3)) / 2).clamp(0, 1)
        dssim = dssim.mean(1, keepdim=True).reshape(b, s, 1, h, w)
        err = (1 - ssim_weight) * err + ssim_weight * dssim
    return err


def reduce_photometric(error: Tensor, valid: Tensor, mask: Tensor | None = None,
                       *, over_valid: bool = True) -> Tensor:
    """Scalar loss from per-pixel errors: sum over sources of the masked mean over valid pixels
    (over_valid=False: over all pixels, out-of-view ones counting 0, as SfmLearner-Pytorch).

    error: [B,S,1,H,W], valid: [B,S,1,H,W] in {0,1}, mask: [B,S,1,H,W] or [B,S,H,W]
    (explainability, one per source), [B,1,1,H,W] or [B,1,H,W] (attention alpha of the target,
    shared by every source), or None.
    """
    if error.dim() != 5 or error.shape[2] != 1:
        raise ValueError(f"error: expected [B,S,1,H,W], got {list(error.shape)}")
    if valid.shape != error.shape:
        raise ValueError(f"valid: expected {list(error.shape)}, got {list(valid.shape)}")
    weighted = error * valid
    if mask is not None:
        if mask.dim() == 4:  # [B,S,h,w] or [B,1,h,w]: add the channel axis
            mask = mask.unsqueeze(2)
        b, s, _, h, w = error.shape
        if mask.dim() != 5 or mask.shape[0] != b or mask.shape[1] not in (1, s) \
                or mask.shape[2:] != (1, h, w):
            raise ValueError(f"mask: expected [{b},{s} or 1,1,{h},{w}], got {list(mask.shape)}")
        weighted = weighted * mask
    # |V_s|: valid pixels of source s over the batch; clamp so an all-invalid source gives 0.
    if over_valid:
        count = valid.sum((0, 2, 3, 4)).clamp(min=1.0)
    else:
        count = valid.new_full((valid.shape[1],), float(valid[:, 0].numel()))
    return (weighted.sum((0, 2, 3, 4)) / count).sum()


def distance_pairs(n_sources: int) -> list[list[int]]:
    """The sources' indices grouped by their time distance from the target, nearest first,
    for sources in the Batch order (offsets -h..-1, 1..h): [[h-1, h], [h-2, h+1], ...]."""
    if n_sources < 2 or n_sources % 2:
        raise ValueError(f"sources: expected an even number >= 2, got {n_sources}")
    h = n_sources // 2
    return [[h - k, h + k - 1] for k in range(1, h + 1)]


def min_reprojection(
    error: Tensor, valid: Tensor, identity_error: Tensor | None = None
) -> tuple[Tensor, Tensor, Tensor]:
    """monodepth2's per-pixel minimum reprojection error, optionally auto-masked.

    error, valid: [B,S,1,H,W] per source; identity_error: [B,S,1,H,W] the error of the
    unwarped sources, or None. A pixel keeps the smallest error over the sources it is valid
    in; with identity_error it is also dropped where some unwarped source matches at least as
    well (no parallax to learn from). Returns (error [B,1,1,H,W], valid [B,1,1,H,W], the
    chosen source's index [B,1,1,H,W]); error is 0 where not valid.
    """
    if error.dim() != 5 or error.shape[2] != 1:
        raise ValueError(f"error: expected [B,S,1,H,W], got {list(error.shape)}")
    if valid.shape != error.shape:
        raise ValueError(f"valid: expected {list(error.shape)}, got {list(valid.shape)}")
    big = torch.full_like(error, torch.finfo(error.dtype).max)
    best, index = torch.where(valid > 0, error, big).min(1, keepdim=True)
    keep = valid.amax(1, keepdim=True)
    if identity_error is not None:
        if identity_error.shape != error.shape:
            raise ValueError(
                f"identity_error: expected {list(error.shape)}, got {list(identity_error.shape)}"
            )
        keep = keep * (best < identity_error.min(1, keepdim=True).values).to(keep)
    return torch.where(keep > 0, best, torch.zeros_like(best)), keep, index


def photometric_loss(tgt: Tensor, warped: Tensor, valid: Tensor, mask: Tensor | None = None,
                     *, ssim_weight: float = 0.0) -> Tensor:
    """Paper eq. (exp). tgt: [B,3,H,W], warped: [B,S,3,H,W], valid: [B,S,1,H,W],
    mask: see `reduce_photometric`. Returns a scalar."""
    return reduce_photometric(photometric_error(tgt, warped, ssim_weight=ssim_weight), valid, mask)
