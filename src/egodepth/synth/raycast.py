"""Exact ray casting of the world's analytic primitives, in PyTorch on the CPU.

Rays are grouped into tiles (16x16 pixels; 8 beams x 25 azimuth steps for the
velodyne). Each primitive's bounding corners are projected into a "culling camera"
(the camera itself, or one of four 90-degree virtual cameras around the velodyne); a tile
only tests the primitives whose projected box overlaps its own, so the work is about
rays x (primitives per tile), not rays x primitives. Tiles are processed in groups of
similar primitive count to keep padding small. Intersections are exact (slab test for
oriented boxes, quadratics for cylinders and spheres, the plane z = 0 for the road).

Coordinates are shifted to the ray origin before casting, so float32 keeps millimetres
far from the world origin.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from egodepth.synth import world as W

INF = float("inf")
KIND_SKY, KIND_ROAD, KIND_BOX, KIND_CYL, KIND_SPH = -1, 0, 1, 2, 3


@dataclass
class Hits:
    """Per-ray nearest hit: t [N] (inf = sky; t is in units of the ray direction's
    length), kind [N] (KIND_*), index [N] into that kind's primitive array."""

    t: Tensor
    kind: Tensor
    index: Tensor


def _corners(prims: W.Primitives, origin: np.ndarray):
    """Bounding corners [M,8,3] per primitive kind, relative to origin."""
    out = []
    b = prims.boxes
    if len(b):
        c, s = np.cos(b[:, 3]), np.sin(b[:, 3])
        sg = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], float)
        loc = sg[None] * b[:, None, 4:7]
        x = c[:, None] * loc[..., 0] - s[:, None] * loc[..., 1] + b[:, None, 0]
        y = s[:, None] * loc[..., 0] + c[:, None] * loc[..., 1] + b[:, None, 1]
        z = loc[..., 2] + b[:, None, 2]
        out.append(np.stack([x, y, z], -1) - origin)
    else:
        out.append(np.zeros((0, 8, 3)))
    cy = prims.cyls
    if len(cy):
        lo = np.stack([cy[:, 0] - cy[:, 2], cy[:, 1] - cy[:, 2], cy[:, 3]], -1)
        hi = np.stack([cy[:, 0] + cy[:, 2], cy[:, 1] + cy[:, 2], cy[:, 4]], -1)
        out.append(_aabb_corners(lo, hi) - origin)
    else:
        out.append(np.zeros((0, 8, 3)))
    sp = prims.spheres
    if len(sp):
        out.append(_aabb_corners(sp[:, :3] - sp[:, 3:4], sp[:, :3] + sp[:, 3:4]) - origin)
    else:
        out.append(np.zeros((0, 8, 3)))
    return out


def _aabb_corners(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    sel = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], bool)
    return np.where(sel[None], hi[:, None], lo[:, None])


def _screen_boxes(corners: np.ndarray, R_v_from_w: np.ndarray, max_t: float) -> np.ndarray:
    """[M,4] (umin, umax, vmin, vmax) of primitives in the culling camera; NaN = culled.

    A primitive that reaches behind the camera plane gets the whole plane (conservative)."""
    if len(corners) == 0:
        return np.zeros((0, 4))
    pc = corners @ R_v_from_w.T  # [M,8,3]
    z = pc[..., 2]
    near = 1e-3
    u = pc[..., 0] / np.maximum(z, near)
    v = pc[..., 1] / np.maximum(z, near)
    box = np.stack([u.min(1), u.max(1), v.min(1), v.max(1)], -1)
    behind = (z <= near).any(1)
    box[behind] = [-INF, INF, -INF, INF]
    dist = np.linalg.norm(corners, axis=-1).min(1)
    culled = (z <= near).all(1) | (dist > max_t * 1.01 + 20.0)
    box[culled] = np.nan
    return box


def _tile_groups(sc: np.ndarray, n_p: int, group_cost: float) -> list[tuple[int, int]]:
    """Split tiles sorted by primitive count sc [T] (ascending) into groups [(a, b)] that
    minimise the padded ray-primitive tests (a group of tiles a..b-1 tests sc[b-1] slots
    per ray) plus group_cost per group; tiles with no primitive are skipped. Dynamic
    programming over the distinct counts (a few dozen), so it costs little per call."""
    first = int(np.searchsorted(sc, 1))
    if first == len(sc):
        return []
    vals, starts = np.unique(sc[first:], return_index=True)
    ends = np.append(starts[1:], len(sc) - first) + first
    starts = starts + first
    best = [0.0] + [INF] * len(vals)
    back = [0] * (len(vals) + 1)
    for i in range(1, len(vals) + 1):
        hi = float(vals[i - 1]) * n_p
        e = int(ends[i - 1])
        for j in range(i):
            c = best[j] + group_cost + (e - int(starts[j])) * hi
            if c < best[i]:
                best[i], back[i] = c, j
    out = []
    i = len(vals)
    while i > 0:
        j = back[i]
        out.append((int(starts[j]), int(ends[i - 1])))
        i = j
    return out[::-1]


def _tile_planes(tile_uv: np.ndarray) -> np.ndarray:
    """Unit inward normals [T,4,3] of each tile's frustum side planes (through the origin)
    in the culling camera: a ray of the tile, (u, v, 1) * z with u in [umin, umax] and
    v in [vmin, vmax], has n . p >= 0 for all four."""
    umin, umax, vmin, vmax = (tile_uv[:, i] for i in range(4))
    one, zero = np.ones_like(umin), np.zeros_like(umin)
    n = np.stack([np.stack([one, zero, -umin], -1), np.stack([-one, zero, umax], -1),
                  np.stack([zero, one, -vmin], -1), np.stack([zero, -one, vmax], -1)], 1)
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


# a primitive counts as outside a tile's frustum only when all its corners are this far
# (metres) outside one side plane: far above float32 rounding of rays and slab tests,
# so the culling never drops a primitive a ray of the tile could hit
_FRUSTUM_MARGIN = 1e-3


def _in_frustum(pc: np.ndarray, planes: np.ndarray) -> Tensor:
    """[T,M] bool: False where primitive m's bounding corners pc [M,8,3] (culling camera,
    a parallelepiped in `_corners` order) all lie outside one of tile t's side planes
    [T,4,3]. Tighter than the screen-box overlap for long slanted primitives (facades and
    sidewalks along the street). Over the 8 corners, max n . p = n . centre +
    sum_a |n . half_edge_a|, so the whole table is four small matrix products."""
    n = planes.reshape(-1, 3)  # [T*4,3]
    centre = 0.5 * (pc[:, 0] + pc[:, 7])
    side = n @ centre.T  # [T*4,M]
    for corner in (4, 2, 1):  # the corners one edge away from corner 0
        side += np.abs(n @ (0.5 * (pc[:, corner] - pc[:, 0])).T)
    out = (side.reshape(len(planes), 4, -1) < -_FRUSTUM_MARGIN).any(1)
    return torch.from_numpy(~out)


def _params(prims: W.Primitives, origin: np.ndarray):
    """Intersection parameters relative to origin, float32 tensors."""
    b = prims.boxes
    c, s = np.cos(b[:, 3]), np.sin(b[:, 3])
    cx, cy, cz = b[:, 0] - origin[0], b[:, 1] - origin[1], b[:, 2] - origin[2]
    # ray origin (0) in box-local coordinates: R^T (0 - c)
    box_p = np.stack([c, s, -(c * cx + s * cy), -(-s * cx + c * cy), -cz,
                      b[:, 4], b[:, 5], b[:, 6]], -1)
    cyl = prims.cyls
    cyl_p = np.stack([cyl[:, 0] - origin[0], cyl[:, 1] - origin[1], cyl[:, 2],
                      cyl[:, 3] - origin[2], cyl[:, 4] - origin[2]], -1)
    sp = prims.spheres
    sph_p = np.concatenate([sp[:, :3] - origin, sp[:, 3:4]], -1)
    return [torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32).reshape(len(x), c))
            for x, c in ((box_p, 8), (cyl_p, 5), (sph_p, 4))]


def _hit_boxes(d: Tensor, p: Tensor) -> Tensor:
    """d [T,P,1,3] rays, p [T,1,K,8] boxes -> t [T,P,K] (inf = miss)."""
    c, s = p[..., 0], p[..., 1]
    dx, dy, dz = d[..., 0], d[..., 1], d[..., 2]
    # the z slab does not depend on the box's yaw: its reciprocal is taken once per ray
    dl = (c * dx + s * dy, -s * dx + c * dy, dz)
    tnear = None
    tfar = None
    for a in range(3):
        inv = torch.reciprocal(dl[a])  # 1/0 = inf: the slab test still works
        o, h = p[..., 2 + a], p[..., 5 + a]
        t1 = (-h - o) * inv
        t2 = (h - o) * inv
        lo, hi = torch.minimum(t1, t2), torch.maximum(t1, t2)
        tnear = lo if tnear is None else torch.maximum(tnear, lo)
        tfar = hi if tfar is None else torch.minimum(tfar, hi)
    ok = (tnear <= tfar) & (tnear > 1e-4)
    return tnear.masked_fill_(~ok, INF)


def _hit_cyls(d: Tensor, p: Tensor) -> Tensor:
    """Vertical cylinders (side surface only): p [T,1,K,5] = cx, cy, r, z0, z1."""
    dx, dy, dz = d[..., 0], d[..., 1], d[..., 2]
    cx, cy, r = p[..., 0], p[..., 1], p[..., 2]
    a = dx * dx + dy * dy
    bh = dx * cx + dy * cy  # -b/2
    cc = cx * cx + cy * cy - r * r
    disc = bh * bh - a * cc
    t = (bh - disc.clamp(min=0).sqrt()) / a.clamp(min=1e-12)
    z = t * dz
    ok = (disc >= 0) & (t > 1e-4) & (z >= p[..., 3]) & (z <= p[..., 4])
    return torch.where(ok, t, torch.full_like(t, INF))


def _hit_spheres(d: Tensor, p: Tensor) -> Tensor:
    """Spheres: p [T,1,K,4] = cx, cy, cz, r."""
    a = (d * d).sum(-1)
    bh = (d[..., 0] * p[..., 0] + d[..., 1] * p[..., 1] + d[..., 2] * p[..., 2])
    cc = (p[..., :3] ** 2).sum(-1) - p[..., 3] ** 2
    disc = bh * bh - a * cc
    t = (bh - disc.clamp(min=0).sqrt()) / a
    ok = (disc >= 0) & (t > 1e-4)
    return torch.where(ok, t, torch.full_like(t, INF))


_HIT = (_hit_boxes, _hit_cyls, _hit_spheres)
# NaN parameters: every comparison in the hit tests is false, so no ray hits them
_NAN = float("nan")
_DUMMY = {
    KIND_BOX: torch.tensor([1.0, 0.0, _NAN, _NAN, _NAN, 1.0, 1.0, 1.0]),
    KIND_CYL: torch.tensor([_NAN, _NAN, 1.0, 0.0, 1.0]),
    KIND_SPH: torch.tensor([_NAN, _NAN, _NAN, 1.0]),
}


def cast(
    prims: W.Primitives,
    origin: np.ndarray,
    dirs: Tensor,
    tile_uv: np.ndarray,
    R_v_from_w: np.ndarray,
    *,
    max_t: float = INF,
    group_cost: float = 12000.0,
) -> Hits:
    """Nearest hits of tiled rays from a common origin.

    prims: the frame's primitives (world); origin: [3] world ray origin; dirs: [T,P,3]
    float32 world-aligned directions; tile_uv: [T,4] (umin, umax, vmin, vmax) of each
    tile's rays in the culling camera whose rotation is R_v_from_w [3,3]. max_t: hits
    farther than this count as misses. group_cost: the fixed cost of one tile group, in
    ray-primitive tests (see `_tile_groups`). Returns Hits with [T*P] fields.
    """
    n_t, n_p, _ = dirs.shape
    best_t = torch.full((n_t, n_p), INF)
    best_kind = torch.full((n_t, n_p), KIND_SKY, dtype=torch.int64)
    best_idx = torch.zeros((n_t, n_p), dtype=torch.int64)
    # road plane z = 0, i.e. z = -origin_z relative to the origin
    dz = dirs[..., 2]
    t_road = torch.where(dz < -1e-9, (-float(origin[2])) / torch.where(dz < -1e-9, dz, -1.0),
                         torch.full_like(dz, INF))
    road = t_road < max_t
    best_t = torch.where(road, t_road, best_t)
    best_kind = torch.where(road, torch.full_like(best_kind, KIND_ROAD), best_kind)

    params = _params(prims, origin)
    tiles = torch.from_numpy(tile_uv.astype(np.float32))
    planes = _tile_planes(tile_uv)
    for kind, (corners, par, hit) in enumerate(zip(_corners(prims, origin), params, _HIT,
                                                   strict=True), start=KIND_BOX):
        if len(par) == 0:
            continue
        sb = _screen_boxes(corners, R_v_from_w, max_t)
        alive = ~np.isnan(sb[:, 0])
        if not alive.any():
            continue
        ids = np.nonzero(alive)[0]
        sbt = torch.from_numpy(sb[ids].astype(np.float32))
        overlap = ((sbt[None, :, 0] <= tiles[:, None, 1]) & (sbt[None, :, 1] >= tiles[:, None, 0])
                   & (sbt[None, :, 2] <= tiles[:, None, 3])
                   & (sbt[None, :, 3] >= tiles[:, None, 2]))  # [T,M]
        # for a primitive wholly in front of the camera the side-plane test is the
        # screen-box test; it only tightens those reaching behind (whole-plane boxes)
        behind = np.nonzero(np.isinf(sb[ids, 0]))[0]
        if len(behind):
            cols = torch.from_numpy(behind)
            overlap[:, cols] &= _in_frustum(corners[ids[behind]] @ R_v_from_w.T, planes)
        tt, pp = overlap.nonzero(as_tuple=True)  # sorted by tile, then primitive
        counts = torch.bincount(tt, minlength=n_t)
        order = torch.argsort(counts, stable=True)
        # per tile, its overlapping primitives in index order, then padding slots that
        # point at a dummy primitive no ray hits (built from the overlapping pairs: an
        # argsort of the whole [T,M] table was a large part of the velodyne's time)
        starts = torch.cumsum(counts, 0) - counts
        lists = torch.full((n_t, max(int(counts.max()), 1)), len(ids), dtype=torch.int64)
        lists[tt, torch.arange(len(tt)) - starts[tt]] = pp
        par_alive = torch.cat([par[torch.from_numpy(ids)], _DUMMY[kind][None]])
        ids_pad = torch.from_numpy(np.append(ids, 0))
        sc = counts[order].numpy()
        for a, b in _tile_groups(sc, n_p, group_cost):
            g = order[a:b]
            k = int(sc[b - 1])
            # index_select / index_copy_: much cheaper than advanced indexing on the CPU
            sel = lists.index_select(0, g)[:, :k]  # [G,K]
            pg = par_alive.index_select(0, sel.reshape(-1)).reshape(len(g), 1, k, -1)
            t = hit(dirs.index_select(0, g)[:, :, None], pg)  # [G,P,K]
            tmin, kmin = t.min(-1)
            bt = best_t.index_select(0, g)
            better = (tmin < bt) & (tmin < max_t)
            gidx = ids_pad.index_select(0, sel.gather(1, kmin).reshape(-1)).reshape(kmin.shape)
            best_t.index_copy_(0, g, torch.where(better, tmin, bt))
            best_kind.index_copy_(0, g, torch.where(better, torch.full_like(kmin, kind),
                                                    best_kind.index_select(0, g)))
            best_idx.index_copy_(0, g, torch.where(better, gidx, best_idx.index_select(0, g)))
    return Hits(t=best_t.reshape(-1), kind=best_kind.reshape(-1), index=best_idx.reshape(-1))
