"""Vehicle trajectories for the synthetic world, and their KITTI oxts encoding.

World frame: x east, y north, z up, the ground is the plane z = 0 (the frame KITTI's
`convertOxtsToPose` produces, up to its origin). Vehicle (IMU) frame: x forward, y left,
z up. Orientation follows the oxts convention R = Rz(yaw) @ Ry(pitch) @ Rx(roll), pitch
positive = front down. Poses are float64 arrays [F,4,4] of T_world_from_imu.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from egodepth.errors import InputError

EARTH_RADIUS = 6378137.0  # metres, as in KITTI's devkit (latToScale / latlonToMercator)
GRAVITY = 9.81
IMU_HEIGHT = 0.93  # metres above the road: puts the velodyne at KITTI's 1.73 m
DT = 0.1  # 10 Hz, KITTI's frame rate (rounded)
# Where 2011_09_26 was recorded (the first oxts record of the sample drive 0001).
LAT0, LON0, ALT0 = 49.015003823272, 8.4342971002335, 116.43032836914


def rot_rpy(roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """R = Rz(yaw) @ Ry(pitch) @ Rx(roll): [...] angles -> [...,3,3]."""
    cr, sr, cp, sp, cy, sy = (np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch),
                              np.cos(yaw), np.sin(yaw))
    R = np.empty(np.shape(roll) + (3, 3))
    R[..., 0, 0] = cy * cp
    R[..., 0, 1] = cy * sp * sr - sy * cr
    R[..., 0, 2] = cy * sp * cr + sy * sr
    R[..., 1, 0] = sy * cp
    R[..., 1, 1] = sy * sp * sr + cy * cr
    R[..., 1, 2] = sy * sp * cr - cy * sr
    R[..., 2, 0] = -sp
    R[..., 2, 1] = cp * sr
    R[..., 2, 2] = cp * cr
    return R


def rpy_from_rot(R: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Inverse of `rot_rpy` for |pitch| < pi/2. R: [...,3,3] -> (roll, pitch, yaw)."""
    pitch = -np.arcsin(np.clip(R[..., 2, 0], -1.0, 1.0))
    roll = np.arctan2(R[..., 2, 1], R[..., 2, 2])
    yaw = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    return roll, pitch, yaw


def make_poses(x, y, z, roll, pitch, yaw) -> np.ndarray:
    """[F] arrays -> T_world_from_imu [F,4,4]."""
    T = np.tile(np.eye(4), (len(x), 1, 1))
    T[:, :3, :3] = rot_rpy(np.asarray(roll), np.asarray(pitch), np.asarray(yaw))
    T[:, 0, 3], T[:, 1, 3], T[:, 2, 3] = x, y, z
    return T


def procedural_trajectory(frames: int, rng: np.random.Generator) -> np.ndarray:
    """A drive of `frames` poses at 10 Hz: speed 0-15 m/s with stops, straights and turns
    (radius 30-150 m), slight pitch and roll coupled to braking and cornering.

    Returns T_world_from_imu [F,4,4], starting at the world origin.
    """
    n = frames
    # Piecewise targets, followed with bounded acceleration, so stops and starts look real.
    target_v = np.empty(n)
    kappa_t = np.empty(n)
    i = 0
    while i < n:
        seg = int(rng.integers(25, 80))
        target_v[i:i + seg] = 0.0 if rng.random() < 0.12 and i > 0 else rng.uniform(4.0, 15.0)
        i += seg
    i = 0
    while i < n:
        seg = int(rng.integers(20, 70))
        turn = rng.random() < 0.45
        kappa_t[i:i + seg] = (rng.choice([-1, 1]) / rng.uniform(30.0, 150.0)) if turn else 0.0
        i += seg
    v = np.empty(n)
    kappa = np.empty(n)
    acc = np.zeros(n)
    v_cur, k_cur = rng.uniform(5.0, 12.0), 0.0
    for i in range(n):
        dv = np.clip(target_v[i] - v_cur, -4.0 * DT, 2.5 * DT)
        v_cur += dv
        acc[i] = dv / DT
        k_cur += np.clip(kappa_t[i] - k_cur, -0.004, 0.004)
        v[i], kappa[i] = v_cur, k_cur
    yaw0 = rng.uniform(-np.pi, np.pi)
    yaw = yaw0 + np.concatenate([[0.0], np.cumsum(v[:-1] * kappa[:-1] * DT)])
    x = np.concatenate([[0.0], np.cumsum(v[:-1] * np.cos(yaw[:-1]) * DT)])
    y = np.concatenate([[0.0], np.cumsum(v[:-1] * np.sin(yaw[:-1]) * DT)])
    t = np.arange(n) * DT
    ph = rng.uniform(0, 2 * np.pi, 4)
    # braking pitches the nose down (positive pitch), cornering rolls outwards
    pitch = 0.004 * np.sin(1.3 * t + ph[0]) - 0.004 * acc
    roll = 0.004 * np.sin(0.9 * t + ph[1]) - 0.02 * v * v * kappa / GRAVITY
    z = IMU_HEIGHT + 0.01 * np.sin(2.1 * t + ph[2])
    return make_poses(x, y, z, roll, pitch, yaw)


def read_kitti_poses(path: Path) -> np.ndarray:
    """A KITTI pose file (12 floats a line, T_first_from_frame) -> [N,4,4] float64."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: trajectory file not found")
    try:
        rows = np.loadtxt(path, dtype=np.float64, ndmin=2)
    except ValueError as exc:
        raise InputError(f"{path}: expected 12 floats a line (KITTI poses): {exc}") from None
    if rows.ndim != 2 or rows.shape[1] != 12 or len(rows) == 0:
        raise InputError(f"{path}: expected 12 floats a line (KITTI poses), got {rows.shape}")
    T = np.tile(np.eye(4), (len(rows), 1, 1))
    T[:, :3, :] = rows.reshape(-1, 3, 4)
    return T


def trajectory_from_kitti_poses(
    cam0_poses: np.ndarray, T_cam0_from_imu: np.ndarray, start: int, frames: int
) -> np.ndarray:
    """Drive along a real KITTI odometry trajectory (poses of the rectified cam 0).

    The vehicle poses T_world_from_imu follow the file's motion (x, y, heading; pitch and
    roll clipped to 3 degrees) on our flat ground: height is held at IMU_HEIGHT because the
    world's road is the plane z = 0. cam0_poses: [N,4,4]; T_cam0_from_imu: [4,4].
    """
    if start + frames > len(cam0_poses):
        raise InputError(
            f"trajectory has {len(cam0_poses)} poses, need {start + frames} "
            f"(frames {start}..{start + frames - 1})"
        )
    seg = cam0_poses[start:start + frames]
    T_imu = seg @ T_cam0_from_imu  # T_cam0first_from_imu_i
    T_imu = np.linalg.inv(T_imu[0]) @ T_imu  # relative to the first vehicle pose: z up
    roll, pitch, yaw = rpy_from_rot(T_imu[:, :3, :3])
    lim = np.deg2rad(3.0)
    return make_poses(T_imu[:, 0, 3], T_imu[:, 1, 3], np.full(frames, IMU_HEIGHT),
                      np.clip(roll, -lim, lim), np.clip(pitch, -lim, lim), yaw)


def mercator_scale(lat0: float) -> float:
    return float(np.cos(lat0 * np.pi / 180.0))


def latlon_to_mercator(lat, lon, scale):
    """KITTI devkit latlonToMercator: (lat, lon) degrees -> (mx, my) metres."""
    mx = scale * np.asarray(lon) * np.pi * EARTH_RADIUS / 180.0
    my = scale * EARTH_RADIUS * np.log(np.tan((90.0 + np.asarray(lat)) * np.pi / 360.0))
    return mx, my


def mercator_to_latlon(mx, my, scale):
    """Inverse of `latlon_to_mercator`."""
    lon = np.asarray(mx) * 180.0 / (np.pi * EARTH_RADIUS * scale)
    lat = 360.0 / np.pi * np.arctan(np.exp(np.asarray(my) / (scale * EARTH_RADIUS))) - 90.0
    return lat, lon


def poses_to_oxts(T_world_from_imu: np.ndarray, dt: float = DT) -> np.ndarray:
    """The 30 oxts fields per frame [F,30] whose devkit conversion gives back the poses.

    `convertOxtsToPose` (and pykitti) compute t = (mercator(lat, lon) with
    scale = cos(lat_0), alt) and R = Rz(yaw) Ry(pitch) Rx(roll); frame 0 here sits at
    (LAT0, LON0, ALT0) and world offsets are added in Mercator metres. Velocities,
    accelerations (with gravity, as an IMU measures) and angular rates come from finite
    differences of the same poses, in the frames dataformat.txt names.
    """
    T = np.asarray(T_world_from_imu, dtype=np.float64)
    n = len(T)
    scale = mercator_scale(LAT0)
    mx0, my0 = latlon_to_mercator(LAT0, LON0, scale)
    p = T[:, :3, 3] - T[0, :3, 3]
    lat, lon = mercator_to_latlon(mx0 + p[:, 0], my0 + p[:, 1], scale)
    lat[0], lon[0] = LAT0, LON0  # exact, so the reader's scale = cos(lat_0) is ours
    alt = ALT0 + p[:, 2]
    R = T[:, :3, :3]
    roll, pitch, yaw = rpy_from_rot(R)
    if n > 1:
        v_w = np.gradient(p, dt, axis=0)
        a_w = np.gradient(v_w, dt, axis=0)
    else:
        v_w = np.zeros((n, 3))
        a_w = np.zeros((n, 3))
    cy, sy = np.cos(yaw), np.sin(yaw)
    vf = cy * v_w[:, 0] + sy * v_w[:, 1]
    vl = -sy * v_w[:, 0] + cy * v_w[:, 1]
    f_w = a_w + np.array([0.0, 0.0, GRAVITY])  # specific force
    a_body = np.einsum("nji,nj->ni", R, f_w)
    af = cy * f_w[:, 0] + sy * f_w[:, 1]
    al = -sy * f_w[:, 0] + cy * f_w[:, 1]
    w_body = np.zeros((n, 3))
    if n > 1:
        dR = np.einsum("nji,njk->nik", R[:-1], R[1:])  # R_i^T R_{i+1}
        ang = np.stack([dR[:, 2, 1] - dR[:, 1, 2], dR[:, 0, 2] - dR[:, 2, 0],
                        dR[:, 1, 0] - dR[:, 0, 1]], -1) / (2 * dt)
        w_body[:-1] = ang
        w_body[-1] = ang[-1]
    w_level = np.einsum("nij,nj->ni", R, w_body)
    wf = cy * w_level[:, 0] + sy * w_level[:, 1]
    wl = -sy * w_level[:, 0] + cy * w_level[:, 1]
    out = np.zeros((n, 30))
    cols = [lat, lon, alt, roll, pitch, yaw, v_w[:, 1], v_w[:, 0], vf, vl, v_w[:, 2],
            a_body[:, 0], a_body[:, 1], a_body[:, 2], af, al, f_w[:, 2],
            w_body[:, 0], w_body[:, 1], w_body[:, 2], wf, wl, w_level[:, 2]]
    for j, c in enumerate(cols):
        out[:, j] = c
    out[:, 23] = 0.02  # pos_accuracy (m)
    out[:, 24] = 0.01  # vel_accuracy (m/s)
    out[:, 25:30] = [4, 11, 6, 6, 6]  # navstat, numsats, posmode, velmode, orimode
    return out


def oxts_to_poses(oxts: np.ndarray) -> np.ndarray:
    """pykitti's conversion (the reference reader): [F,>=6] oxts -> T_world_from_imu [F,4,4],
    translation relative to frame 0 (pykitti's `origin`)."""
    oxts = np.asarray(oxts, dtype=np.float64)
    scale = mercator_scale(oxts[0, 0])
    mx, my = latlon_to_mercator(oxts[:, 0], oxts[:, 1], scale)
    t = np.stack([mx, my, oxts[:, 2]], -1)
    T = make_poses(*(t - t[0]).T, oxts[:, 3], oxts[:, 4], oxts[:, 5])
    return T
