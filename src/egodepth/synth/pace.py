"""Vehicles that move with the camera, and their pixels (egodepth_gt/pace_0C masks).

A car that keeps pace with the ego car stays where it is in the image: every source frame
shows it at the target's pixels, so the photometric loss is explained as well by an
infinitely far surface as by the car, and DispNet may paint a hole there (SfMLearner's
known failure on KITTI's cars ahead). These masks mark such pixels, so that eval-depth can
score them apart (its `pace` split).
"""

from __future__ import annotations

import numpy as np

from egodepth.synth.trajectory import DT
from egodepth.synth.world import World

# A vehicle moves with the camera at a frame when its speed relative to the camera is below
# this (m/s): the speed of its centre in the camera's own frame, so a lead car that follows
# the ego car through a bend counts, while a parked car (static, not a moving vehicle) never
# does. At 10 Hz, 1 m/s is 10 cm a frame: under a pixel of flow at 15 m for KITTI's rig.
PACE_SPEED_MPS = 1.0
# slack (m) of the inside test that assigns a back-projected pixel to a vehicle's boxes
_SURFACE_TOL = 0.05


def vehicle_centres(world: World) -> np.ndarray:
    """Centres [V,F,3] (world frame, metres) of the moving vehicles at each frame."""
    out = np.zeros((len(world.vehicles), len(world.vehicles[0].s) if world.vehicles else 0, 3))
    for i, v in enumerate(world.vehicles):
        xy, _, nm = world.road.at(v.s)
        out[i, :, :2] = xy + nm * v.d
        out[i, :, 2] = 0.25 + 0.5 * (v.height - 0.25)
    return out


def pace_vehicles(world: World, T_world_from_cam: np.ndarray) -> np.ndarray:
    """bool [V,F]: vehicle v moves with the camera at frame f (speed relative to the camera
    under PACE_SPEED_MPS; central differences at 10 Hz, one-sided at the drive's ends; a
    one-frame drive has no speed and no such vehicle).

    T_world_from_cam: [F,4,4] poses of the camera whose masks these are.
    """
    T = np.asarray(T_world_from_cam, dtype=np.float64)
    n_v, n_f = len(world.vehicles), len(T)
    if n_v == 0 or n_f < 2:
        return np.zeros((n_v, n_f), bool)
    c = vehicle_centres(world)  # [V,F,3]
    R, o = T[:, :3, :3], T[:, :3, 3]
    p_cam = np.einsum("fji,vfj->vfi", R, c - o[None])  # R^T (c - o)
    speed = np.linalg.norm(np.gradient(p_cam, DT, axis=1), axis=-1)
    return speed < PACE_SPEED_MPS


def pace_pixels(world: World, frame: int, T_world_from_cam: np.ndarray, K: np.ndarray,
                depth: np.ndarray, motion: np.ndarray, pace: np.ndarray,
                supersample: int = 1) -> np.ndarray:
    """bool [H,W]: the moving-vehicle pixels that belong to a vehicle moving with the camera.

    A rendered view's depth [H,W] and motion [H,W] (render.CameraRender) come from one ray
    per pixel (the centre-most of a supersampled pixel); each motion pixel's ray hit is
    back-projected and assigned to the vehicle whose boxes it lies on. T_world_from_cam:
    [4,4]; K: [3,3] at the view's size; pace: bool [V] (pace_vehicles at this frame).
    """
    out = np.zeros(motion.shape, bool)
    ids = np.flatnonzero(pace)
    if ids.size == 0 or not motion.any():
        return out
    rows, cols = np.nonzero(motion)
    off = (supersample // 2 + 0.5) / supersample - 0.5  # centre-most sub-ray, in pixels
    u, v = cols + off, rows + off
    z = depth[rows, cols].astype(np.float64)
    K = np.asarray(K, dtype=np.float64)
    xn = (u - K[0, 2]) / K[0, 0] - K[0, 1] * (v - K[1, 2]) / (K[0, 0] * K[1, 1])
    yn = (v - K[1, 2]) / K[1, 1]
    T = np.asarray(T_world_from_cam, dtype=np.float64)
    p = np.stack([xn * z, yn * z, z], -1) @ T[:3, :3].T + T[:3, 3]  # [N,3] world
    hit = np.zeros(len(p), bool)
    for i in ids:
        car = world.vehicle_boxes(int(i), frame)
        if car is None:
            continue
        for b in car[0]:
            cy, sy = np.cos(b[3]), np.sin(b[3])
            q = p - b[:3]
            lx, ly = cy * q[:, 0] + sy * q[:, 1], -sy * q[:, 0] + cy * q[:, 1]
            hit |= ((np.abs(lx) <= b[4] + _SURFACE_TOL) & (np.abs(ly) <= b[5] + _SURFACE_TOL)
                    & (np.abs(q[:, 2]) <= b[6] + _SURFACE_TOL))
    out[rows[hit], cols[hit]] = True
    return out
