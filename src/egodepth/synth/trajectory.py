"""Vehicle trajectories for the synthetic world, and their KITTI oxts encoding.

World frame: x east, y north, z up, the ground is the plane z = 0 (the frame KITTI's
`convertOxtsToPose` produces, up to its origin). Vehicle (IMU) frame: x forward, y left,
z up. Orientation follows the oxts convention R = Rz(yaw) @ Ry(pitch) @ Rx(roll), pitch
positive = front down. Poses are float64 arrays [F,4,4] of T_world_from_imu.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.signal import lfilter

from egodepth.errors import InputError
from egodepth.textfile import read_text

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


def _ou(n: int, step: float, corr: float, std: float, rng: np.random.Generator) -> np.ndarray:
    """Ornstein-Uhlenbeck samples [n] on a grid of `step`: stationary std `std`,
    correlation length `corr` (same units as step). Continuous, not differentiable."""
    a = np.exp(-step / corr)
    e = rng.normal(0.0, std * np.sqrt(1 - a * a), n)
    e[0] = rng.normal(0.0, std)
    return lfilter([1.0], [1.0, -a], e)


def _smooth_noise(n: int, step: float, corr: float, std: float,
                  rng: np.random.Generator) -> np.ndarray:
    """Gaussian-filtered white noise [n]: smooth (its derivative is a heading or an
    acceleration), stationary std `std`, correlation length ~`corr`."""
    sigma = corr / step
    pad = int(4 * sigma) + 1
    x = gaussian_filter1d(rng.normal(0.0, 1.0, n + 2 * pad), sigma)[pad:pad + n]
    return x * std / (1.0 / np.sqrt(2 * np.sqrt(np.pi) * sigma))


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * x * (10 - 15 * x + 6 * x * x)


def procedural_trajectory(frames: int, rng: np.random.Generator) -> np.ndarray:
    """A KITTI-like drive of `frames` poses at 10 Hz.

    The path is a curvature profile in arc length: gentle bends (curvature noise,
    radius mostly > 150 m), junction turns (45-110 degrees, radius 10-25 m, clothoid
    entry and exit), lane-change-sized S manoeuvres (3.5 m over 3-5 s) and in-lane
    wander (~0.2 m). The speed (0-15 m/s) is a driver model on that path: cruise
    targets that change every few seconds, throttle noise, braking for turns and
    curvature (lateral acceleration <= 2.5 m/s^2), occasional stops of 1-4 s. The body
    pitches and rolls on a damped suspension (1.2-1.6 Hz) driven by braking, cornering
    and road roughness. Calibrated on KITTI odometry 09/10: a straight-ahead,
    constant-velocity predictor gets a snippet ATE of 0.03-0.04 m there (see
    tests/synth), versus ~0.013 m for smooth synthetic drives.

    Returns T_world_from_imu [F,4,4], starting at the world origin.
    """
    n = int(frames)
    if n < 1:
        raise ValueError(f"frames: expected >= 1, got {frames}")
    ds = 0.1
    length = 15.0 * n * DT + 60.0
    m = int(np.ceil(length / ds)) + 1
    s = np.arange(m) * ds
    # gentle bends: curvature noise along the road
    kappa = _smooth_noise(m, ds, rng.uniform(15.0, 40.0), rng.uniform(1 / 400, 1 / 160), rng)
    # junction turns (with the speed they are taken at) and lane-change S-curves
    turns = []  # (s_start, s_end, v_turn)
    pos = rng.uniform(15.0, 90.0)
    side_bias = 0.0
    while pos < length:
        radius = rng.uniform(10.0, 25.0)
        angle = np.deg2rad(rng.uniform(45.0, 110.0))
        sign = -np.sign(side_bias) if side_bias != 0 and rng.random() < 0.7 else rng.choice([-1, 1])
        side_bias += sign
        k0 = sign / radius
        ramp = rng.uniform(4.0, 8.0)
        hold = max(angle * radius - ramp, 0.0)
        rel = s - pos
        prof = np.clip(rel / ramp, 0, 1) * np.clip((2 * ramp + hold - rel) / ramp, 0, 1)
        kappa += k0 * prof
        turns.append((pos, pos + 2 * ramp + hold, float(np.sqrt(2.2 * radius))))
        pos += 2 * ramp + hold + rng.uniform(50.0, 220.0)
    lateral = 0.0 * s
    pos = rng.uniform(20.0, 120.0)
    while pos < length:
        if not any(a - 30 < pos < b + 10 for a, b, _ in turns):
            dur = rng.uniform(30.0, 50.0)  # ~3-5 s at city speed
            back = rng.uniform(40.0, 120.0)
            amp = 3.5 * rng.choice([-1, 1]) * rng.uniform(0.6, 1.0)
            lateral += amp * (_smoothstep((s - pos) / dur)
                              - _smoothstep((s - pos - dur - back) / dur))
        pos += rng.uniform(80.0, 250.0)
    lateral += _smooth_noise(m, ds, rng.uniform(8.0, 15.0), 0.2, rng)
    psi = rng.uniform(-np.pi, np.pi) + np.concatenate([[0.0], np.cumsum(kappa[:-1] * ds)])
    psi = psi + np.gradient(lateral, ds)  # small angles: the S-curves shift the path sideways
    px = np.concatenate([[0.0], np.cumsum(np.cos(psi[:-1]) * ds)])
    py = np.concatenate([[0.0], np.cumsum(np.sin(psi[:-1]) * ds)])
    k_path = np.gradient(np.unwrap(psi), ds)

    # speed: a driver model in time along the path
    stops = []  # (s_stop, wait_s)
    for a, _, _ in turns:
        if rng.random() < 0.25:
            stops.append((a - rng.uniform(2.0, 6.0), rng.uniform(1.0, 4.0)))
    if rng.random() < 0.2:
        stops.append((rng.uniform(30.0, length), rng.uniform(1.0, 4.0)))
    stops.sort()
    # a look-ahead speed limit from the curvature (lateral acceleration <= 2.5 m/s^2)
    v_curve = np.sqrt(2.5 / np.maximum(np.abs(k_path), 1e-4))
    v_curve = np.minimum(v_curve, 15.0)
    # brake ahead of tight curves: v(s)^2 <= v_curve(s')^2 + 2 b (s' - s), b = 1.8
    lim = v_curve.copy()
    for i in range(m - 2, -1, -1):
        lim[i] = min(lim[i], np.sqrt(lim[i + 1] ** 2 + 2 * 1.8 * ds))
    throttle = _smooth_noise(n, DT, rng.uniform(0.8, 2.0), 0.4, rng)
    x_s = 0.0
    v = rng.uniform(5.0, 12.0)
    a_cur = 0.0
    target = rng.uniform(7.0, 14.5)
    t_next = rng.uniform(3.0, 10.0)
    stop_i, waited = 0, 0.0
    s_t = np.empty(n)
    v_t = np.empty(n)
    a_t = np.empty(n)
    for i in range(n):
        s_t[i], v_t[i] = x_s, v
        if i * DT > t_next:
            target = rng.uniform(6.0, 14.5)
            t_next += rng.uniform(3.0, 10.0)
        j = min(int(x_s / ds), m - 1)
        v_goal = min(target, lim[j])
        if stop_i < len(stops):
            gap = stops[stop_i][0] - x_s
            if gap < 0.5 and v < 0.3:
                v_goal = 0.0
                waited += DT
                if waited >= stops[stop_i][1]:
                    stop_i, waited = stop_i + 1, 0.0
            elif gap < 0.5:
                v_goal = 0.0
            else:
                v_goal = min(v_goal, np.sqrt(2 * 2.0 * max(gap - 0.5, 0.0)))
        a_want = np.clip(0.8 * (v_goal - v) + throttle[i], -4.0, 2.0)
        a_cur += np.clip(a_want - a_cur, -6.0 * DT, 4.0 * DT)  # jerk limit
        v_new = np.clip(v + a_cur * DT, 0.0, 15.0)
        if v_new == 0.0 or v_new == 15.0:
            a_cur = (v_new - v) / DT
        x_s += 0.5 * (v + v_new) * DT
        v = v_new
        a_t[i] = a_cur
    x = np.interp(s_t, s, px)
    y = np.interp(s_t, s, py)
    yaw = np.interp(s_t, s, psi)
    a_lat = v_t ** 2 * np.interp(s_t, s, k_path)

    # suspension: damped oscillators at 100 Hz driven by braking, cornering and roughness
    sub = 10
    h = DT / sub
    rough_p = _ou(n * sub, h, 0.15, 0.003, rng)
    rough_r = _ou(n * sub, h, 0.15, 0.003, rng)
    rough_z = _ou(n * sub, h, 0.1, 0.006, rng)
    w_p, w_r, w_z = 2 * np.pi * rng.uniform(1.2, 1.6, 3)
    zeta = 0.35
    st = np.zeros((3, 2))  # pitch, roll, heave: value, rate
    pitch = np.empty(n)
    roll = np.empty(n)
    heave = np.empty(n)
    for i in range(n):
        for k in range(sub):
            q = i * sub + k
            # braking pitches the nose down (positive pitch), cornering rolls outwards
            eq = (-0.004 * a_t[i] + rough_p[q], -0.007 * a_lat[i] + rough_r[q], rough_z[q])
            for d, w in enumerate((w_p, w_r, w_z)):
                acc = -w * w * (st[d, 0] - eq[d]) - 2 * zeta * w * st[d, 1]
                st[d, 1] += acc * h
                st[d, 0] += st[d, 1] * h
        pitch[i], roll[i], heave[i] = st[:, 0]
    lim_a = np.deg2rad(1.2)
    return make_poses(x - x[0], y - y[0], IMU_HEIGHT + np.clip(heave, -0.03, 0.03),
                      np.clip(roll, -lim_a, lim_a), np.clip(pitch, -lim_a, lim_a), yaw)


def read_kitti_poses(path: Path) -> np.ndarray:
    """A KITTI pose file (12 floats a line, T_first_from_frame) -> [N,4,4] float64."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: trajectory file not found")
    text = read_text(path, "12 floats a line (KITTI poses)")
    try:
        rows = np.loadtxt(io.StringIO(text), dtype=np.float64, ndmin=2)
    except ValueError as exc:
        raise InputError(f"{path}: expected 12 floats a line (KITTI poses): {exc}") from None
    if rows.ndim != 2 or rows.shape[1] != 12 or len(rows) == 0:
        raise InputError(f"{path}: expected 12 floats a line (KITTI poses), got {rows.shape}")
    # A nan or inf pose would render a whole drive of empty frames without complaint.
    bad = np.flatnonzero(~np.isfinite(rows).all(axis=1))
    if bad.size:
        raise InputError(f"{path}:{bad[0] + 1}: pose holds nan or inf (expected finite numbers)")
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
