"""A procedural street built along a vehicle trajectory; its traffic is in traffic.py.

Geometry is analytic so the renderer can intersect it exactly: the road is the plane
z = 0 (markings, parking strips and verges are texture, in road coordinates), everything
else is yaw-oriented boxes (facades, sidewalks with their curbs, cars, signs), vertical
cylinders (poles, trunks) and spheres (tree crowns). Moving vehicles are boxes whose pose
is a function of the frame index; their pixels form the moving-object mask.

Road layout (lateral offset d, metres, positive to the left of the direction of travel):
ego lane centred at d = -1.75, oncoming lane at +1.75, parking strips to |d| = 5.9,
curbs + sidewalks to |d| = 9, facades behind with a random setback.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

# the traffic lives in traffic.py; the names below stay importable from here
from egodepth.synth.traffic import (  # noqa: F401 (re-exported)
    _CAR_COLORS,
    LANE_OFFSET,
    PARKED_P,
    TRAFFIC_PRESETS,
    Traffic,
    Vehicle,
    _oncoming_scaled,
    _parked_probability,
    _with_lead_car,
    default_traffic,
    ego_arc_length,
)

# material ids: they select the procedural texture in shading.py
M_FACADE, M_SIDEWALK, M_CAR, M_GLASS, M_POLE, M_SIGN, M_TRUNK, M_FOLIAGE = range(1, 9)
# velodyne reflectance per material (index = material id, 0 = road)
REFLECTANCE = np.array([0.25, 0.35, 0.3, 0.6, 0.1, 0.5, 0.9, 0.2, 0.15], dtype=np.float32)

PARK_EDGE = 5.9
SIDEWALK_EDGE = 9.0
STEP = 0.5  # centreline sampling (m)


@dataclass
class Lighting:
    """Per-drive lighting: the renderer is Lambertian (view-independent), so static
    surfaces keep their brightness between frames (brightness constancy, paper eq. 3)."""

    sun_dir: np.ndarray  # [3] unit vector towards the sun, world frame
    sun_color: np.ndarray  # [3]
    ambient: np.ndarray  # [3]
    exposure: float
    sky_horizon: np.ndarray  # [3]
    sky_zenith: np.ndarray  # [3]
    road_tint: np.ndarray  # [3]


def random_lighting(rng: np.random.Generator) -> Lighting:
    az, el = rng.uniform(-np.pi, np.pi), np.deg2rad(rng.uniform(20, 60))
    warm = rng.uniform(0.0, 0.25)
    return Lighting(
        sun_dir=np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)]),
        sun_color=np.array([1.0, 1.0 - 0.3 * warm, 1.0 - 0.6 * warm]) * rng.uniform(0.6, 0.85),
        ambient=np.array([0.9, 0.95, 1.05]) * rng.uniform(0.3, 0.45),
        exposure=float(rng.uniform(0.85, 1.15)),
        sky_horizon=np.array([0.85, 0.88, 0.92]) * rng.uniform(0.85, 1.0),
        sky_zenith=np.array([0.35, 0.55, 0.85]) * rng.uniform(0.8, 1.0),
        road_tint=np.array([1.0, 1.0, 1.0]) + rng.uniform(-0.06, 0.06, 3),
    )


@dataclass
class Primitives:
    """Primitives of one frame in world coordinates (float64 arrays).

    boxes: [Nb,8] = cx, cy, cz, yaw, hx, hy, hz, texture seed; box_mat [Nb]; box_color [Nb,3];
    box_dyn [Nb] bool (moving). cyls: [Nc,6] = cx, cy, r, z0, z1, seed; cyl_mat, cyl_color.
    spheres: [Ns,5] = cx, cy, cz, r, seed; sph_mat, sph_color.
    """

    boxes: np.ndarray
    box_mat: np.ndarray
    box_color: np.ndarray
    box_dyn: np.ndarray
    cyls: np.ndarray
    cyl_mat: np.ndarray
    cyl_color: np.ndarray
    spheres: np.ndarray
    sph_mat: np.ndarray
    sph_color: np.ndarray


@dataclass
class Road:
    """The road centreline sampled every STEP metres: xy [N,2], unit tangent [N,2],
    left normal [N,2], arc length s [N]."""

    xy: np.ndarray
    tangent: np.ndarray
    normal: np.ndarray
    s: np.ndarray
    tree: cKDTree = field(repr=False)

    def at(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Point [..,2], tangent [..,2], normal [..,2] at arc lengths s (clamped)."""
        f = np.clip((np.asarray(s, dtype=np.float64) - self.s[0]) / STEP, 0, len(self.s) - 1.001)
        i = np.floor(f).astype(int)
        w = (f - i)[..., None]
        xy = self.xy[i] * (1 - w) + self.xy[i + 1] * w
        tg = self.tangent[i] * (1 - w) + self.tangent[i + 1] * w
        tg /= np.linalg.norm(tg, axis=-1, keepdims=True)
        nm = np.stack([-tg[..., 1], tg[..., 0]], -1)
        return xy, tg, nm

    def frame_coords(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Road coordinates (s along, d left) of world points pts [N,2]."""
        _, j = self.tree.query(pts)
        rel = pts - self.xy[j]
        return self.s[j] + (rel * self.tangent[j]).sum(-1), (rel * self.normal[j]).sum(-1)

    def clearance(self, pts: np.ndarray) -> np.ndarray:
        """Distance [N] from world points [N,2] to the nearest centreline sample."""
        return self.tree.query(pts)[0]


@dataclass
class World:
    """Static scene + moving vehicles along one drive (all world frame, metres)."""

    road: Road
    static: Primitives
    vehicles: list[Vehicle]
    lighting: Lighting
    texture_seed: int

    def primitives(self, frame: int) -> Primitives:
        """All primitives at `frame`, moving vehicles placed at their pose of that frame."""
        boxes, mats, cols = [], [], []
        for i in range(len(self.vehicles)):
            car = self.vehicle_boxes(i, frame)
            if car is None:
                continue
            b, m, col = car
            boxes.append(b)
            mats.append(m)
            cols.append(col)
        st = self.static
        if not boxes:
            return st
        nb = sum(len(b) for b in boxes)
        return Primitives(
            boxes=np.concatenate([st.boxes, *boxes]),
            box_mat=np.concatenate([st.box_mat, *mats]),
            box_color=np.concatenate([st.box_color, *cols]),
            box_dyn=np.concatenate([st.box_dyn, np.ones(nb, bool)]),
            cyls=st.cyls, cyl_mat=st.cyl_mat, cyl_color=st.cyl_color,
            spheres=st.spheres, sph_mat=st.sph_mat, sph_color=st.sph_color,
        )


    def vehicle_boxes(self, i: int, frame: int):
        """(boxes [2,8], materials [2], colours [2,3]) of vehicle i at `frame`, None where
        it is off the modelled road (and not drawn)."""
        v = self.vehicles[i]
        s = v.s[frame]
        if not (self.road.s[0] + 5 < s < self.road.s[-1] - 5):
            return None
        xy, tg, nm = self.road.at(np.array([s]))
        c = xy[0] + nm[0] * v.d
        yaw = np.arctan2(tg[0, 1], tg[0, 0]) + (np.pi if v.oncoming else 0.0)
        return _car_boxes(c, yaw, v.length, v.width, v.height, v.color, v.seed)


def _car_boxes(c, yaw, length, width, height, color, seed):
    """Body + cabin boxes of a car centred at ground point c [2] heading yaw."""
    body_h = 0.55 * height
    cab_h = height - body_h - 0.25
    fwd = np.array([np.cos(yaw), np.sin(yaw)])
    cab_c = c - fwd * 0.1 * length
    boxes = np.array([
        [c[0], c[1], 0.25 + body_h / 2, yaw, length / 2, width / 2, body_h / 2, seed],
        [cab_c[0], cab_c[1], 0.25 + body_h + cab_h / 2, yaw, 0.27 * length,
         0.45 * width, cab_h / 2, seed + 0.5],
    ])
    return boxes, np.array([M_CAR, M_GLASS]), np.stack([color, color * 0.3 + 0.05])


def _build_road(T_world_from_imu: np.ndarray) -> Road:
    """Centreline = the ego track resampled by arc length, shifted LANE_OFFSET to the left,
    extended straight 80 m behind and 220 m ahead so traffic and facades exist there."""
    p = T_world_from_imu[:, :2, 3]
    R = T_world_from_imu[:, :3, :3]
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1) if len(p) > 1 else np.zeros(0)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    keep = np.concatenate([[True], seg > 1e-3])
    s_k, p_k = s[keep], p[keep]
    head0 = R[0, :2, 0] / np.linalg.norm(R[0, :2, 0])
    head1 = R[-1, :2, 0] / np.linalg.norm(R[-1, :2, 0])
    total = s_k[-1]
    s_new = np.arange(-80.0, total + 220.0 + STEP, STEP)
    xy = np.empty((len(s_new), 2))
    inside = (s_new >= 0) & (s_new <= total)
    if len(s_k) > 1:
        xy[inside, 0] = np.interp(s_new[inside], s_k, p_k[:, 0])
        xy[inside, 1] = np.interp(s_new[inside], s_k, p_k[:, 1])
    else:
        xy[inside] = p_k[0]
    before, after = s_new < 0, s_new > total
    xy[before] = p_k[0] + s_new[before, None] * head0
    xy[after] = p_k[-1] + (s_new[after, None] - total) * head1
    # smooth kinks (stops, file trajectories) over ~5 m before taking tangents
    k = 11
    pad = np.concatenate([np.repeat(xy[:1], k // 2, 0), xy, np.repeat(xy[-1:], k // 2, 0)])
    ker = np.ones(k) / k
    xy_s = np.stack([np.convolve(pad[:, i], ker, "valid") for i in range(2)], -1)
    tg = np.gradient(xy_s, axis=0)
    tg /= np.maximum(np.linalg.norm(tg, axis=1, keepdims=True), 1e-9)
    nm = np.stack([-tg[:, 1], tg[:, 0]], -1)
    centre = xy + nm * LANE_OFFSET
    seg2 = np.linalg.norm(np.diff(centre, axis=0), axis=1)
    s_c = s_new[0] + np.concatenate([[0.0], np.cumsum(seg2)])
    # keep samples STEP apart in the centreline's own arc length (Road.at assumes it)
    s_u = np.arange(s_c[0], s_c[-1], STEP)
    cx = np.interp(s_u, s_c, centre[:, 0])
    cy = np.interp(s_u, s_c, centre[:, 1])
    c = np.stack([cx, cy], -1)
    tg = np.gradient(c, axis=0)
    tg /= np.maximum(np.linalg.norm(tg, axis=1, keepdims=True), 1e-9)
    nm = np.stack([-tg[:, 1], tg[:, 0]], -1)
    return Road(xy=c, tangent=tg, normal=nm, s=s_u, tree=cKDTree(c))


_FACADE_COLORS = np.array([
    [0.75, 0.68, 0.58], [0.62, 0.55, 0.50], [0.80, 0.78, 0.72], [0.55, 0.35, 0.28],
    [0.70, 0.60, 0.45], [0.50, 0.52, 0.55], [0.85, 0.80, 0.65], [0.60, 0.40, 0.35],
])


def build_world(T_world_from_imu: np.ndarray, rng: np.random.Generator,
                traffic: Traffic | None = None,
                traffic_rng: np.random.Generator | None = None) -> World:
    """The street along a drive. T_world_from_imu: [F,4,4]; rng drives every choice of the
    default world; traffic (default Traffic()) options beyond the defaults draw from
    traffic_rng only (required then), never from rng."""
    traffic = Traffic() if traffic is None else traffic
    if not traffic.is_default and traffic_rng is None:
        raise ValueError("traffic_rng: required when the traffic options are not the defaults")
    if traffic_rng is not None:
        # one stream per option: changing one option leaves the others' draws alone
        lead_rng, park_rng, oncoming_rng = (np.random.default_rng(traffic_rng.integers(2**63))
                                            for _ in range(3))
    road = _build_road(T_world_from_imu)
    s0, s1 = road.s[0], road.s[-1]
    boxes, bmat, bcol = [], [], []
    cyls, cmat, ccol = [], [], []
    sph, smat, scol = [], [], []

    def seed():
        return float(rng.uniform(0, 1000))

    def box_along(s_mid, d_mid, length, depth, z0, z1, mat, color, side):
        xy, tg, nm = road.at(np.array([s_mid]))
        c = xy[0] + nm[0] * d_mid
        yaw = np.arctan2(tg[0, 1], tg[0, 0])
        # the road may pass by again (loops, intersections): keep clear of it
        fw, lt = tg[0], nm[0]
        corners = np.array([c + a * fw * length / 2 + b * lt * depth / 2
                            for a in (-1, 0, 1) for b in (-1, 0, 1)])
        return c, yaw, corners

    # Sidewalks with curbs, both sides, 5 m pieces
    for side in (-1, 1):
        for s in np.arange(s0 + 2.5, s1 - 2.5, 5.0):
            d_mid = side * (PARK_EDGE + SIDEWALK_EDGE) / 2
            c, yaw, corners = box_along(s, d_mid, 5.3, SIDEWALK_EDGE - PARK_EDGE, 0, 0.15,
                                        M_SIDEWALK, None, side)
            if road.clearance(corners).min() < PARK_EDGE - 0.3:
                continue
            boxes.append([c[0], c[1], 0.075, yaw, 2.65, (SIDEWALK_EDGE - PARK_EDGE) / 2,
                          0.075, seed()])
            bmat.append(M_SIDEWALK)
            bcol.append(np.array([0.62, 0.6, 0.57]) * rng.uniform(0.9, 1.1))
    # Facades with gaps
    for side in (-1, 1):
        s = s0 + rng.uniform(0, 5)
        while s < s1:
            if rng.random() < 0.25:
                s += rng.uniform(3, 12)  # a gap between buildings
                continue
            width = rng.uniform(8, 25)
            depth = rng.uniform(8, 14)
            height = rng.uniform(5, 18)
            d_front = SIDEWALK_EDGE + rng.uniform(0.0, 3.0)
            c, yaw, corners = box_along(s + width / 2, side * (d_front + depth / 2), width,
                                        depth, 0, height, M_FACADE, None, side)
            if road.clearance(corners).min() >= SIDEWALK_EDGE - 0.2:
                boxes.append([c[0], c[1], height / 2, yaw, width / 2, depth / 2, height / 2,
                              seed()])
                bmat.append(M_FACADE)
                bcol.append(_FACADE_COLORS[rng.integers(len(_FACADE_COLORS))]
                            * rng.uniform(0.85, 1.1))
            s += width + rng.uniform(0, 1.0)
    # Poles with signs, trees, parked cars
    for side in (-1, 1):
        s = s0 + rng.uniform(0, 20)
        while s < s1:
            xy, tg, nm = road.at(np.array([s]))
            p = xy[0] + nm[0] * side * (PARK_EDGE + 0.5)
            if road.clearance(p[None])[0] > PARK_EDGE + 0.3:
                h = rng.uniform(4.5, 8.0)
                cyls.append([p[0], p[1], rng.uniform(0.07, 0.12), 0.0, h, seed()])
                cmat.append(M_POLE)
                ccol.append(np.array([0.45, 0.47, 0.5]) * rng.uniform(0.8, 1.2))
                if rng.random() < 0.6:
                    yaw = np.arctan2(tg[0, 1], tg[0, 0])
                    q = p - nm[0] * side * 0.0
                    boxes.append([q[0], q[1], rng.uniform(2.3, 3.2), yaw, 0.04,
                                  rng.uniform(0.3, 0.45), rng.uniform(0.3, 0.45), seed()])
                    bmat.append(M_SIGN)
                    bcol.append([[0.8, 0.1, 0.1], [0.1, 0.3, 0.8], [0.9, 0.9, 0.9],
                                 [0.9, 0.75, 0.1]][rng.integers(4)])
            s += rng.uniform(15, 40)
        s = s0 + rng.uniform(0, 15)
        while s < s1:
            xy, tg, nm = road.at(np.array([s]))
            p = xy[0] + nm[0] * side * rng.uniform(7.0, 8.2)
            r = rng.uniform(1.4, 2.8)
            if road.clearance(p[None])[0] > PARK_EDGE + r * 0.6 + 0.5:
                h = rng.uniform(2.2, 3.5)
                cyls.append([p[0], p[1], rng.uniform(0.12, 0.25), 0.0, h + r * 0.5, seed()])
                cmat.append(M_TRUNK)
                ccol.append(np.array([0.35, 0.25, 0.15]) * rng.uniform(0.8, 1.2))
                sph.append([p[0], p[1], h + r * 0.8, r, seed()])
                smat.append(M_FOLIAGE)
                scol.append(np.array([0.2, 0.42, 0.15]) * rng.uniform(0.7, 1.3))
            s += rng.uniform(8, 35)
        parked = _parked_cars(road, side, rng, PARKED_P)
        if traffic.parked != 1.0:
            # the default cars' draws are still made, so the rest of the street stays
            parked = _parked_cars(road, side, park_rng, _parked_probability(traffic.parked))
        for b, m, col in parked:
            boxes.extend(b)
            bmat.extend(m)
            bcol.extend(col)

    vehicles = default_traffic(road, T_world_from_imu, rng)
    if traffic.oncoming != 1.0:
        vehicles = _oncoming_scaled(road, T_world_from_imu, vehicles, traffic.oncoming,
                                    oncoming_rng)
    if traffic.lead_car > 0.0:
        vehicles = _with_lead_car(road, T_world_from_imu, vehicles, traffic.lead_car, lead_rng)
    static = Primitives(
        boxes=np.asarray(boxes, dtype=np.float64).reshape(-1, 8),
        box_mat=np.asarray(bmat, dtype=np.int64),
        box_color=np.asarray(bcol, dtype=np.float64).reshape(-1, 3),
        box_dyn=np.zeros(len(boxes), bool),
        cyls=np.asarray(cyls, dtype=np.float64).reshape(-1, 6),
        cyl_mat=np.asarray(cmat, dtype=np.int64),
        cyl_color=np.asarray(ccol, dtype=np.float64).reshape(-1, 3),
        spheres=np.asarray(sph, dtype=np.float64).reshape(-1, 5),
        sph_mat=np.asarray(smat, dtype=np.int64),
        sph_color=np.asarray(scol, dtype=np.float64).reshape(-1, 3),
    )
    return World(road=road, static=static, vehicles=vehicles, lighting=random_lighting(rng),
                 texture_seed=int(rng.integers(0, 2**20)))


def _parked_cars(road: Road, side: int, rng: np.random.Generator, p_car: float):
    """Parked cars along one side's parking strip: a list of _car_boxes triples. A slot
    holds a car with probability p_car (PARKED_P in a default world, where these are the
    draws every world has always made, in their order)."""
    s0, s1 = road.s[0], road.s[-1]
    out = []
    s = s0 + rng.uniform(0, 10)
    while s < s1:
        if rng.random() < p_car:
            length = rng.uniform(3.8, 4.8)
            xy, tg, nm = road.at(np.array([s + length / 2]))
            d = side * rng.uniform(4.5, 4.8)
            c = xy[0] + nm[0] * d
            if road.clearance(c[None])[0] > abs(d) - 0.3:
                yaw = np.arctan2(tg[0, 1], tg[0, 0]) + rng.normal(0, 0.03)
                out.append(_car_boxes(c, yaw, length, rng.uniform(1.7, 1.9),
                                      rng.uniform(1.4, 1.7),
                                      _CAR_COLORS[rng.integers(len(_CAR_COLORS))],
                                      float(rng.uniform(0, 1000))))
            s += length + rng.uniform(0.8, 2.5)
        else:
            s += rng.uniform(5, 25)
    return out
