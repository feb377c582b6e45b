"""Pinhole camera: intrinsics under resize and crop, backprojection and projection."""

from __future__ import annotations

import torch
from torch import Tensor


def _check_K(K: Tensor, name: str = "K") -> None:
    if K.shape[-2:] != (3, 3):
        raise ValueError(f"{name}: expected [...,3,3], got {list(K.shape)}")


def scale_intrinsics(K: Tensor, sx: float, sy: float) -> Tensor:
    """Intrinsics after resizing the image by (sx, sy) = (new_w / w, new_h / h).

    K: [...,3,3]. Pixel centres sit at integer coordinates, so the principal point maps as
    c' = (c + 0.5) * s - 0.5 (SfMLearner uses c * s, which is off by (s - 1) / 2 pixels).
    """
    _check_K(K)
    K = K.clone()
    K[..., 0, 0] *= sx
    K[..., 0, 2] = (K[..., 0, 2] + 0.5) * sx - 0.5
    K[..., 1, 1] *= sy
    K[..., 1, 2] = (K[..., 1, 2] + 0.5) * sy - 0.5
    return K


def crop_intrinsics(K: Tensor, x0: float, y0: float) -> Tensor:
    """Intrinsics after cropping the image at top-left corner (x0, y0). K: [...,3,3]."""
    _check_K(K)
    K = K.clone()
    K[..., 0, 2] -= x0
    K[..., 1, 2] -= y0
    return K


def pixel_grid(h: int, w: int, *, device=None, dtype=torch.float32) -> Tensor:
    """Homogeneous pixel coordinates [3, H*W]: rows u (column), v (row), 1."""
    v, u = torch.meshgrid(
        torch.arange(h, device=device, dtype=dtype),
        torch.arange(w, device=device, dtype=dtype),
        indexing="ij",
    )
    return torch.stack([u.reshape(-1), v.reshape(-1), torch.ones_like(u).reshape(-1)])


def backproject(depth: Tensor, K: Tensor) -> Tensor:
    """Camera points of every pixel: X = D(p) K^-1 p.

    depth: [B,1,H,W], K: [B,3,3] -> points [B,3,H*W].
    """
    if depth.dim() != 4 or depth.shape[1] != 1:
        raise ValueError(f"depth: expected [B,1,H,W], got {list(depth.shape)}")
    _check_K(K)
    b, _, h, w = depth.shape
    grid = pixel_grid(h, w, device=depth.device, dtype=depth.dtype)
    rays = torch.linalg.inv(K.to(depth.dtype)) @ grid  # [B,3,HW]
    return rays * depth.reshape(b, 1, h * w)


def project(points: Tensor, K: Tensor, eps: float = 1e-6) -> tuple[Tensor, Tensor]:
    """Pixel coordinates of camera points.

    points: [B,3,N], K: [B,3,3] -> (uv [B,2,N], z [B,1,N]). z is returned so callers can
    reject points behind the camera; uv divides by max(z, eps).
    """
    if points.dim() != 3 or points.shape[1] != 3:
        raise ValueError(f"points: expected [B,3,N], got {list(points.shape)}")
    _check_K(K)
    p = K.to(points.dtype) @ points
    z = p[:, 2:3]
    return p[:, :2] / z.clamp(min=eps), z
