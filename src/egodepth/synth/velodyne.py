"""The simulated velodyne: KITTI's HDL-64E ray pattern, its tiles in four 90-degree culling
sectors (computed once per azimuth step), and one scan per frame, cast with `raycast.cast`.
"""

from __future__ import annotations

import functools

import numpy as np
import torch

from egodepth.synth import world as W
from egodepth.synth.raycast import KIND_BOX, KIND_CYL, KIND_SPH, cast


def velodyne_rays(azimuth_step_deg: float = 0.08, beams: int = 64,
                  elev_top: float = 2.0, elev_bottom: float = -24.8) -> np.ndarray:
    """Unit ray directions [beams, n_az, 3] in the velodyne frame (x fwd, y left, z up),
    KITTI's HDL-64E field of view; azimuth counter-clockwise from +x."""
    if not (0.0 < azimuth_step_deg <= 10.0):
        raise ValueError(f"azimuth_step_deg: expected in (0, 10], got {azimuth_step_deg}")
    n_az = int(round(360.0 / azimuth_step_deg))
    n_az -= n_az % 4  # four culling sectors
    az = np.deg2rad(-180.0 + (np.arange(n_az) + 0.5) * 360.0 / n_az)
    el = np.deg2rad(np.linspace(elev_top, elev_bottom, beams))
    ce = np.cos(el)[:, None]
    return np.stack([ce * np.cos(az)[None], ce * np.sin(az)[None],
                     np.sin(el)[:, None].repeat(n_az, 1)], -1)


@functools.lru_cache(maxsize=4)
def _velodyne_layout(azimuth_step_deg: float):
    """Per culling sector: (R_c_from_velo [3,3], rays rr [T,P,3] float64 in the velodyne
    frame, tile_uv [T,4], first [U] indices of the unique rays in rr.reshape(-1, 3),
    those rays [U,3]).

    Depends only on the scanner geometry, so it is computed once per azimuth step
    instead of per scan (it was a fifth of the scan time)."""
    rays = velodyne_rays(azimuth_step_deg)  # [B,A,3]
    beams, n_az, _ = rays.shape
    q = n_az // 4
    tb, ta = 8, 25
    out = []
    for sec in range(4):
        # virtual camera looking along the sector's middle azimuth (OpenCV axes)
        phi = -np.pi + (sec + 0.5) * np.pi / 2
        fwd = np.array([np.cos(phi), np.sin(phi), 0.0])
        right = np.array([np.sin(phi), -np.cos(phi), 0.0])
        down = np.array([0.0, 0.0, -1.0])
        R_c_from_velo = np.stack([right, down, fwd])
        r = rays[:, sec * q:(sec + 1) * q]  # [B,q,3]
        nb, na = -(-beams // tb), -(-q // ta)
        bi = np.minimum(np.arange(nb * tb), beams - 1)
        ai = np.minimum(np.arange(na * ta), q - 1)
        rr = r[bi][:, ai].reshape(nb, tb, na, ta, 3).transpose(0, 2, 1, 3, 4)
        rr = np.ascontiguousarray(rr.reshape(nb * na, tb * ta, 3))
        pc = rr @ R_c_from_velo.T
        u, v = pc[..., 0] / pc[..., 2], pc[..., 1] / pc[..., 2]
        tile_uv = np.stack([u.min(1), u.max(1), v.min(1), v.max(1)], -1)
        # unique rays only (edge tiles repeat beams / azimuths)
        key = (bi.reshape(nb, tb)[:, None, :, None] * 100000
               + ai.reshape(na, ta)[None, :, None, :] + sec * q)
        key = np.broadcast_to(key, (nb, na, tb, ta)).reshape(-1)
        _, first = np.unique(key, return_index=True)
        unique = rr.reshape(-1, 3)[first]
        for arr in (rr, tile_uv, first, unique):
            arr.setflags(write=False)
        out.append((R_c_from_velo, rr, tile_uv, first, unique))
    return out


def render_velodyne(
    world: W.World,
    frame: int,
    T_world_from_velo: np.ndarray,
    *,
    prims: W.Primitives | None = None,
    azimuth_step_deg: float = 0.08,
    max_range: float = 120.0,
) -> np.ndarray:
    """Simulated 64-beam scan at `frame` (one instant, no rolling sweep).

    Returns [N,4] float32 x, y, z, reflectance in the velodyne frame, one point per beam
    and azimuth that hits something within max_range.
    """
    if not (0.0 < azimuth_step_deg <= 10.0):
        raise ValueError(f"azimuth_step_deg: expected in (0, 10], got {azimuth_step_deg}")
    if prims is None:
        prims = world.primitives(frame)
    R_wv = T_world_from_velo[:3, :3]
    out_pts = []
    for R_c_from_velo, rr, tile_uv, first, unique in _velodyne_layout(
            float(azimuth_step_deg)):
        dirs = torch.from_numpy((rr @ R_wv.T).astype(np.float32))
        hits = cast(prims, T_world_from_velo[:3, 3], dirs, tile_uv,
                    R_c_from_velo @ R_wv.T, max_t=max_range)
        t = hits.t.numpy()[first]
        ok = np.nonzero(np.isfinite(t))[0]
        sel_rays = first[ok]
        xyz = np.take(unique, ok, axis=0) * t[ok, None]
        kind = np.take(hits.kind.numpy(), sel_rays)
        idx = np.take(hits.index.numpy(), sel_rays)
        mats = np.zeros(len(kind), dtype=np.int64)
        for kk, arr in ((KIND_BOX, prims.box_mat), (KIND_CYL, prims.cyl_mat),
                        (KIND_SPH, prims.sph_mat)):
            sel = np.nonzero(kind == kk)[0]
            if len(sel):
                mats[sel] = np.take(arr, np.take(idx, sel))
        pts = np.empty((len(ok), 4), dtype=np.float32)
        pts[:, :3] = xyz
        pts[:, 3] = W.REFLECTANCE[mats]
        out_pts.append(pts)
    return np.concatenate(out_pts, 0)
