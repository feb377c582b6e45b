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

import functools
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


def _hash_table(seed: int) -> Tensor:
    """65536 random lattice values for `value_noise`, fixed by the seed."""
    return torch.from_numpy(np.random.default_rng(seed).random(1 << 16, dtype=np.float32))


_HASH_MUL = (73856093, 19349663, 83492791)


def value_noise(p: Tensor, table: Tensor) -> Tensor:
    """Smooth value noise in [0,1] at points p [N,3] (lattice spacing 1). A lattice point's
    value is table[hash(i, j, k) mod 2^16]: non-repeating at street scale, and cheaper
    than a full integer hash."""
    # NumPy float32 arithmetic is the same IEEE arithmetic as torch's, with less per-call
    # overhead (about a third faster here); [3,N] rows keep the per-axis work contiguous
    pn = p.numpy()
    pt = np.stack([pn[:, 0], pn[:, 1], pn[:, 2]])
    f0 = np.floor(pt)
    f = pt - f0
    w = f * f * (3 - 2 * f)
    mul = np.array(_HASH_MUL, dtype=np.int64)[:, None]
    # only the hash's low 16 bits index the table; they depend only on each product's low
    # 16 bits (and & distributes over ^), so each axis is masked first and the eight
    # corner hashes are formed in int32 (the same indices as the 64-bit hash, less work)
    h0 = f0.astype(np.int64) * mul  # i * C
    h1 = ((h0 + mul) & 0xFFFF).astype(np.int32)  # (i + 1) * C
    h0 = (h0 & 0xFFFF).astype(np.int32)
    hx, hy, hz = (h0[0], h1[0]), (h0[1], h1[1]), (h0[2], h1[2])
    wx = (1 - w[0], w[0])
    wy = (1 - w[1], w[1])
    wz = (1 - w[2], w[2])
    tab = table.numpy()
    out = np.zeros(len(pn), dtype=np.float32)
    for cx in (0, 1):
        for cy in (0, 1):
            hxy = hx[cx] ^ hy[cy]
            wxy = wx[cx] * wy[cy]
            for cz in (0, 1):
                out += wxy * wz[cz] * np.take(tab, hxy ^ hz[cz])
    return torch.from_numpy(out)


def fbm(p: Tensor, footprint: Tensor, table: Tensor, freqs=(0.7, 2.3, 7.0)) -> Tensor:
    """Octaves of value noise in [0,1], each faded out once its wavelength nears the
    pixel footprint (metres) so distant texture does not alias and flicker.

    An octave's noise is evaluated only where its fade is above 0: elsewhere it contributes
    exactly 0.5 whatever the noise. Skipping those rows took a 416x128 frame from 69.5 to
    62.7 ms on 1 thread (one run, both versions) and changes no pixel (tested)."""
    out = torch.zeros(len(footprint))
    norm = 0.0
    for k, fr in enumerate(freqs):
        amp = 0.5**k
        fade = (1.6 - 2.0 * footprint * fr).clamp(0, 1)
        noise = torch.full_like(fade, 0.5)
        rows = _rows(fade > 0)
        if len(rows) == len(fade):
            noise = value_noise(p * fr + 17.3 * k, table)
        elif len(rows):
            noise.index_copy_(0, rows, value_noise(p.index_select(0, rows) * fr + 17.3 * k, table))
        out += amp * (0.5 + fade * (noise - 0.5))
        norm += amp
    return out / norm


def _rows(mask: Tensor) -> Tensor:
    """Indices [M] of the true entries of mask [N]."""
    return torch.nonzero(mask)[:, 0]


_FBM_FREQS = (0.7, 2.3, 7.0)
_FINE_FREQS = (3.0,)


def shade(world, prims, origin, d, t, kind, idx, focal) -> Tensor:
    """Colour [N,3] of rays d [N,3] hitting at t [N] primitives (kind, idx) [N].

    Rows are selected with index tensors (index_select / index_copy_) and masks applied
    with torch.where: boolean-mask indexing was most of the shading time."""
    n = len(t)
    lt = world.lighting
    color = torch.zeros((n, 3))
    dn = d / d.norm(dim=1, keepdim=True)
    # sky: gradient with elevation only (at infinity, so constant under translation)
    sky = kind == KIND_SKY
    si = _rows(sky)
    if len(si):
        el = dn.index_select(0, si)[:, 2].clamp(0, 1)[:, None] ** 0.6
        hz = torch.tensor(lt.sky_horizon, dtype=torch.float32)
        zn = torch.tensor(lt.sky_zenith, dtype=torch.float32)
        color.index_copy_(0, si, hz * (1 - el) + zn * el)
    hi = _rows(~sky)
    if len(hi) == 0:
        return color
    nh = len(hi)
    th = t.index_select(0, hi)
    dh = d.index_select(0, hi)
    rel = dh * th[:, None]
    pw = rel.double() + torch.from_numpy(origin)[None]  # world point
    k = kind.index_select(0, hi)
    j = idx.index_select(0, hi)
    normal = torch.zeros((nh, 3))
    normal[:, 2] = 1.0
    albedo = torch.zeros((nh, 3))
    mat = torch.zeros(nh, dtype=torch.int64)
    tex = torch.zeros((nh, 3))  # texture coordinates (surface-fixed)
    seed_off = torch.zeros(nh)
    along = torch.zeros(nh)  # facade: horizontal coordinate on the face
    height = pw[:, 2].float()
    seed = world.texture_seed

    # road: texture in world xy; markings in road coordinates
    r = _rows(k == KIND_ROAD)
    if len(r):
        pr = pw.index_select(0, r)
        s_r, d_r = world.road.frame_coords(np.ascontiguousarray(pr[:, :2].numpy()))
        s_r = torch.from_numpy(s_r).float()
        d_r = torch.from_numpy(d_r).float()
        base = torch.tensor([0.33, 0.33, 0.34]) * torch.tensor(lt.road_tint, dtype=torch.float32)
        alb = base.expand(len(r), 3)
        ad = d_r.abs()
        verge = ad > W.PARK_EDGE + 0.2
        alb = torch.where(verge[:, None], torch.tensor([0.32, 0.36, 0.2]), alb)
        dash = (ad < 0.08) & (torch.remainder(s_r, 9.0) < 3.0)
        edge = (ad - 3.5).abs() < 0.07
        alb = torch.where((dash | edge)[:, None], torch.tensor([0.85, 0.85, 0.8]), alb)
        albedo.index_copy_(0, r, alb)
        # world xy are large: fold them so float32 keeps texture detail
        tex.index_copy_(0, r, torch.cat([torch.remainder(pr[:, :2], 4096.0).float(),
                                         torch.zeros(len(r), 1)], 1))

    r = _rows(k == KIND_BOX)
    if len(r):
        jt = j.index_select(0, r)
        jj = jt.numpy()
        b = torch.from_numpy(prims.boxes[jj])
        # cos/sin once per box, gathered per pixel; taken on the same strided column
        # layout as a per-pixel gather would be, so torch runs the same (scalar) kernel
        yaw = torch.from_numpy(prims.boxes)[:, 3]
        c, s = torch.cos(yaw).index_select(0, jt), torch.sin(yaw).index_select(0, jt)
        q = pw.index_select(0, r) - b[:, :3]
        lx = c * q[:, 0] + s * q[:, 1]
        ly = -s * q[:, 0] + c * q[:, 1]
        lz = q[:, 2]
        loc = torch.stack([lx, ly, lz], -1)
        rel_l = (loc / b[:, 4:7]).abs()
        face = rel_l.argmax(1)
        sign = torch.sign(torch.gather(loc, 1, face[:, None]))
        nl = torch.zeros_like(loc).scatter_(1, face[:, None], sign)
        nw = torch.stack([c * nl[:, 0] - s * nl[:, 1], s * nl[:, 0] + c * nl[:, 1], nl[:, 2]], -1)
        normal.index_copy_(0, r, nw.float())
        albedo.index_copy_(0, r, torch.from_numpy(prims.box_color[jj]).float())
        mat.index_copy_(0, r, torch.from_numpy(prims.box_mat[jj]))
        tex.index_copy_(0, r, loc.float())
        seed_off.index_copy_(0, r, b[:, 7].float())
        along.index_copy_(0, r, torch.where(face == 0, ly, lx).float() + b[:, 4 + 1].float() * 0)
        height.index_copy_(0, r, (lz + b[:, 2]).float())
    r = _rows(k == KIND_CYL)
    if len(r):
        jj = j.index_select(0, r).numpy()
        cy = torch.from_numpy(prims.cyls[jj])
        q = pw.index_select(0, r) - torch.stack(
            [cy[:, 0], cy[:, 1], torch.zeros(len(cy), dtype=cy.dtype)], -1)
        nrm = torch.stack([q[:, 0], q[:, 1], torch.zeros(len(q), dtype=q.dtype)], -1)
        normal.index_copy_(0, r, (nrm / nrm.norm(dim=1, keepdim=True).clamp(min=1e-9)).float())
        albedo.index_copy_(0, r, torch.from_numpy(prims.cyl_color[jj]).float())
        mat.index_copy_(0, r, torch.from_numpy(prims.cyl_mat[jj]))
        ang = torch.atan2(q[:, 1], q[:, 0])
        tex.index_copy_(0, r, torch.stack([(ang * cy[:, 2] * 4).float(), (ang * 0.5).float(),
                                           q[:, 2].float()], -1))
        seed_off.index_copy_(0, r, cy[:, 5].float())
    r = _rows(k == KIND_SPH)
    if len(r):
        jj = j.index_select(0, r).numpy()
        sp = torch.from_numpy(prims.spheres[jj])
        q = pw.index_select(0, r) - sp[:, :3]
        normal.index_copy_(0, r, (q / sp[:, 3:4]).float())
        albedo.index_copy_(0, r, torch.from_numpy(prims.sph_color[jj]).float())
        mat.index_copy_(0, r, torch.from_numpy(prims.sph_mat[jj]))
        tex.index_copy_(0, r, q.float())
        seed_off.index_copy_(0, r, sp[:, 4].float())

    cos_inc = (normal * dn.index_select(0, hi)).sum(1).abs().clamp(min=0.15)
    footprint = th / (focal * cos_inc)
    ptex = tex + seed_off[:, None] * 7.31
    table = _hash_table(seed)
    noise = fbm(ptex, footprint, table, _FBM_FREQS)
    fine = fbm(ptex * 3.7 + 11.0, footprint * 3.7, table, _FINE_FREQS)
    hue = value_noise(ptex * 0.15 + 3.0, table)[:, None]
    # materials are disjoint: facade and sidewalk rules run on their own rows only
    pattern = torch.ones(nh)
    r = _rows(mat == W.M_FACADE)
    if len(r):
        # facades: a window grid in face coordinates (storeys 3 m)
        a = along.index_select(0, r) + seed_off.index_select(0, r)
        z = height.index_select(0, r)
        cell_a = torch.remainder(a, 3.2)
        cell_z = torch.remainder(z, 3.0)
        win = (cell_a > 0.8) & (cell_a < 2.4) & (cell_z > 0.9) & (cell_z < 2.4) & (z > 1.0)
        frame = ((cell_a > 0.65) & (cell_a < 2.55) & (cell_z > 0.75) & (cell_z < 2.55)
                 & (z > 1.0) & ~win)
        alb = albedo.index_select(0, r)
        alb = torch.where(win[:, None], torch.tensor([0.16, 0.2, 0.26])
                          + 0.25 * noise.index_select(0, r)[:, None], alb)
        alb = torch.where(frame[:, None], alb * 0.5 + 0.35, alb)
        albedo.index_copy_(0, r, alb)
        vertical = normal.index_select(0, r)[:, 2].abs() < 0.5
        pattern.index_copy_(0, r, torch.where(vertical, 1.0, 0.6))
    r = _rows(mat == W.M_SIDEWALK)
    if len(r):
        g = torch.remainder(tex.index_select(0, r)[:, :2]
                            + seed_off.index_select(0, r)[:, None], 0.6)
        grout = ((g < 0.04).any(1)) & (normal.index_select(0, r)[:, 2] > 0.5)
        pattern.index_copy_(0, r, torch.where(grout, 0.65, 1.0))
    cm = mat == W.M_CAR
    pattern = torch.where(cm & (height < 0.45), torch.full_like(pattern, 0.25), pattern)
    strength = torch.full((nh,), 0.55)
    strength = torch.where(mat == W.M_FOLIAGE, torch.full_like(strength, 1.1), strength)
    # dirt and reflections: moving cars need texture too
    strength = torch.where(cm, torch.full_like(strength, 1.0), strength)
    strength = torch.where(mat == W.M_GLASS, torch.full_like(strength, 0.3), strength)
    tone = (1.0 + strength * (noise - 0.5) * 1.6 + 0.35 * (fine - 0.5)).clamp(0.2, 1.8)
    # a slow colour drift so no two patches look alike
    alb = albedo * tone[:, None] * pattern[:, None] * (0.85 + 0.3 * hue)
    sun = torch.tensor(lt.sun_dir, dtype=torch.float32)
    lam = (normal * sun).sum(1).clamp(min=0)[:, None]
    light = (torch.tensor(lt.ambient, dtype=torch.float32)
             + lam * torch.tensor(lt.sun_color, dtype=torch.float32))
    color.index_copy_(0, hi, (alb * light * lt.exposure * 1.5).clamp(0, 1))
    return color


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
