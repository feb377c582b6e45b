"""Rendering the synthetic world: a pinhole camera's image, depth and motion mask here.

The ray casting is `raycast`, the shading of the hits `shading`, the velodyne scan
`velodyne`; every name other modules use is still imported from here.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import torch

from egodepth.synth import world as W
from egodepth.synth.raycast import (
    INF,
    KIND_BOX,
    KIND_CYL,
    KIND_ROAD,
    KIND_SKY,
    KIND_SPH,
    Hits,
    _hit_boxes,
    _params,
    cast,
)
from egodepth.synth.shading import _hash_table, fbm, shade, value_noise
from egodepth.synth.velodyne import render_velodyne, velodyne_rays

# what other modules import from here, some of it from the modules this one is split into
__all__ = [
    "INF",
    "KIND_BOX",
    "KIND_CYL",
    "KIND_ROAD",
    "KIND_SKY",
    "KIND_SPH",
    "CameraRender",
    "Hits",
    "_hash_table",
    "_hit_boxes",
    "_params",
    "_tile_pixels",
    "cast",
    "fbm",
    "render_camera",
    "render_velodyne",
    "shade",
    "value_noise",
    "velodyne_rays",
]


def _tile_pixels(w: int, h: int, tile: int) -> tuple[np.ndarray, int, int]:
    """Pixel indices [T,P] of tiles covering a WxH image (edge tiles repeat pixels)."""
    ty, tx = -(-h // tile), -(-w // tile)
    yy = np.minimum(np.arange(ty * tile), h - 1).reshape(ty, tile)
    xx = np.minimum(np.arange(tx * tile), w - 1).reshape(tx, tile)
    idx = yy[:, None, :, None] * w + xx[None, :, None, :]  # [ty,tx,tile,tile]
    return idx.reshape(ty * tx, tile * tile), ty, tx


@functools.lru_cache(maxsize=8)
def _camera_layout(k: tuple[float, ...], ws: int, hs: int, tile: int):
    """Pixel indices flat [T*P] (a tensor, not to be written), camera-frame rays d_cam
    [T,P,3] (z = 1) and tile_uv [T,4] of a pinhole camera with intrinsics k (K [3,3]
    flattened) at ws x hs. Independent of the pose: computed once per camera, not per
    frame."""
    Ks = np.array(k).reshape(3, 3)
    idx, _, _ = _tile_pixels(ws, hs, tile)
    u = (idx % ws).astype(np.float64)
    v = (idx // ws).astype(np.float64)
    xn = (u - Ks[0, 2]) / Ks[0, 0] - Ks[0, 1] * (v - Ks[1, 2]) / (Ks[0, 0] * Ks[1, 1])
    yn = (v - Ks[1, 2]) / Ks[1, 1]
    tile_uv = np.stack([xn.min(1), xn.max(1), yn.min(1), yn.max(1)], -1)
    d_cam = np.stack([xn, yn, np.ones_like(xn)], -1)  # z = 1: hit t is the depth
    for arr in (d_cam, tile_uv):
        arr.setflags(write=False)
    return torch.from_numpy(idx.reshape(-1)), d_cam, tile_uv


@dataclass
class CameraRender:
    """One rendered view. image [H,W,3] float32 in [0,1]; depth [H,W] float32 metres
    (z in the camera frame; 0 = sky, no depth); motion [H,W] bool (moving vehicle)."""

    image: np.ndarray
    depth: np.ndarray
    motion: np.ndarray


def render_camera(
    world: W.World,
    frame: int,
    T_world_from_cam: np.ndarray,
    K: np.ndarray,
    size: tuple[int, int],
    *,
    prims: W.Primitives | None = None,
    supersample: int = 1,
    tile: int = 16,
) -> CameraRender:
    """Render the world at `frame` seen by a pinhole camera.

    T_world_from_cam: [4,4] (OpenCV axes); K: [3,3] at `size` = (W, H), pixel centres at
    integer coordinates. supersample s renders s x s rays per pixel and averages colours
    (depth and mask come from the centre-most ray).
    """
    w, h = size
    if supersample < 1:
        raise ValueError(f"supersample: expected >= 1, got {supersample}")
    if prims is None:
        prims = world.primitives(frame)
    s = supersample
    ws, hs = w * s, h * s
    Ks = np.array(K, dtype=np.float64).copy()
    Ks[0, 0] *= s
    Ks[1, 1] *= s
    Ks[0, 2] = (Ks[0, 2] + 0.5) * s - 0.5
    Ks[1, 2] = (Ks[1, 2] + 0.5) * s - 0.5
    flat, d_cam, tile_uv = _camera_layout(tuple(Ks.reshape(-1).tolist()), ws, hs, tile)
    R = T_world_from_cam[:3, :3]
    dirs = torch.from_numpy((d_cam @ R.T).astype(np.float32))
    origin = T_world_from_cam[:3, 3].astype(np.float64)
    hits = cast(prims, origin, dirs, tile_uv, R.T)
    # edge tiles repeat pixels: scatter writes identical values, any one wins
    npx = ws * hs
    t_img = torch.full((npx,), INF)
    kind_img = torch.full((npx,), KIND_SKY, dtype=torch.int64)
    idx_img = torch.zeros(npx, dtype=torch.int64)
    t_img.index_copy_(0, flat, hits.t)
    kind_img.index_copy_(0, flat, hits.kind)
    idx_img.index_copy_(0, flat, hits.index)
    d_img = torch.zeros((npx, 3), dtype=torch.float32)
    d_img.index_copy_(0, flat, dirs.reshape(-1, 3))
    color = shade(world, prims, origin, d_img, t_img, kind_img, idx_img, Ks[0, 0])
    image = color.reshape(hs, ws, 3)
    depth = torch.where(torch.isfinite(t_img), t_img, torch.zeros_like(t_img)).reshape(hs, ws)
    dyn = torch.from_numpy(prims.box_dyn) if len(prims.box_dyn) else torch.zeros(1, dtype=bool)
    motion = (kind_img == KIND_BOX) & dyn[idx_img.clamp(max=max(len(prims.box_dyn) - 1, 0))]
    motion = motion.reshape(hs, ws)
    if s > 1:
        image = image.reshape(h, s, w, s, 3).mean((1, 3))
        c = s // 2
        depth = depth[c::s, c::s]
        motion = motion[c::s, c::s]
    return CameraRender(image=image.clamp(0, 1).numpy().astype(np.float32),
                        depth=depth.numpy().astype(np.float32), motion=motion.numpy())
