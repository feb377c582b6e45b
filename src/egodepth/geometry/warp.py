"""Inverse warping (paper eq. 1-2): reconstruct the target view from a source view.

Hand-written rather than kornia's `warp_frame_depth` because it also returns the validity
mask the photometric loss needs, and because it is faster on the training shapes:
`benchmarks/warp.py` measures both.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

from egodepth.geometry.camera import backproject, project


def inverse_warp(
    src_image: Tensor,
    tgt_depth: Tensor,
    T_src_from_tgt: Tensor,
    K: Tensor,
    *,
    padding_mode: str = "zeros",
) -> tuple[Tensor, Tensor]:
    """Sample the source image at p_s ~ K T_src_from_tgt D_t(p_t) K^-1 p_t (bilinear).

    src_image: [B,C,H,W], tgt_depth: [B,1,H,W], T_src_from_tgt: [B,4,4], K: [B,3,3].
    Returns (warped [B,C,H,W], valid [B,1,H,W]); valid is 1 where p_s lies inside the
    source image and in front of the camera. Runs in float32 whatever the input dtype
    (autocast off), since sub-pixel coordinates lose too much in half precision.
    """
    if src_image.dim() != 4:
        raise ValueError(f"src_image: expected [B,C,H,W], got {list(src_image.shape)}")
    b, _, h, w = src_image.shape
    if tgt_depth.shape != (b, 1, h, w):
        raise ValueError(f"tgt_depth: expected [{b},1,{h},{w}], got {list(tgt_depth.shape)}")
    if T_src_from_tgt.shape != (b, 4, 4):
        raise ValueError(f"T_src_from_tgt: expected [{b},4,4], got {list(T_src_from_tgt.shape)}")
    if K.shape != (b, 3, 3):
        raise ValueError(f"K: expected [{b},3,3], got {list(K.shape)}")

    dtype = torch.promote_types(tgt_depth.dtype, torch.float32)
    with torch.autocast(device_type=src_image.device.type, enabled=False):
        points = backproject(tgt_depth.to(dtype), K.to(dtype))  # [B,3,HW]
        T = T_src_from_tgt.to(dtype)
        points_src = T[:, :3, :3] @ points + T[:, :3, 3:4]
        uv, z = project(points_src, K.to(dtype))
        # align_corners=True puts -1 / +1 on the centres of the border pixels, matching
        # the integer-centred pixel coordinates of K.
        grid = torch.stack([2 * uv[:, 0] / (w - 1) - 1, 2 * uv[:, 1] / (h - 1) - 1], -1)
        grid = grid.reshape(b, h, w, 2)
        warped = F.grid_sample(
            src_image.to(dtype), grid, mode="bilinear", padding_mode=padding_mode,
            align_corners=True,
        )
        # a 1e-3 px tolerance keeps border pixels of an identity warp valid despite rounding
        u, v = uv[:, 0], uv[:, 1]
        inside = (u > -1e-3) & (u < w - 1 + 1e-3) & (v > -1e-3) & (v < h - 1 + 1e-3)
        valid = (inside & (z[:, 0] > 1e-3)).reshape(b, 1, h, w)
    return warped, valid.to(dtype)


def rotate_views(images: Tensor, R: Tensor, K: Tensor) -> Tensor:
    """The views [N,C,H,W] as cameras turned by R [N,3,3] (X_new = R X_old) would see them.

    A pure rotation maps pixels by the homography K R K^-1 whatever the depth, so the new view
    is exact but for the band it turns into, which repeats the border pixels. K: [N,3,3].
    """
    n = images.shape[0]
    if R.shape != (n, 3, 3):
        raise ValueError(f"R: expected [{n},3,3], got {list(R.shape)}")
    # I_new(p) = I_old(K R^-1 K^-1 p): warp the old view with T_old_from_new = R^T
    T = torch.eye(4, dtype=R.dtype, device=R.device).repeat(n, 1, 1)
    T[:, :3, :3] = R.transpose(-1, -2)
    ones = images.new_ones(n, 1, *images.shape[-2:])
    turned, _ = inverse_warp(images, ones, T, K, padding_mode="border")
    return turned
