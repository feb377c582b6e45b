"""Shading of ray hits: procedural value-noise textures faded by the pixel footprint, the
materials (road markings, facade windows, sidewalk grout, cars, foliage, glass) and sun plus
ambient light; the sky is a gradient with elevation.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from egodepth.synth import world as W
from egodepth.synth.raycast import KIND_BOX, KIND_CYL, KIND_ROAD, KIND_SKY, KIND_SPH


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
