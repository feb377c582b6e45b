"""Writers for the KITTI raw and odometry layouts, byte-styled like the real files.

Every file is written to a temporary name in its folder and moved into place with
os.replace, so an interrupted run never leaves a half-written frame.
"""

from __future__ import annotations

import io
from datetime import datetime, timedelta
from pathlib import Path

import numpy as np
from PIL import Image

from egodepth.atomic import write_bytes
from egodepth.synth.calib import CAM_TO_CAM, IMU_TO_VELO, VELO_TO_CAM, Rig

DATE = "2011_09_26"
# first image timestamp of the sample drive 2011_09_26_drive_0001
T0 = datetime(2011, 9, 26, 13, 2, 25)
T0_NS = 964389801

OXTS_DATAFORMAT = """\
lat:   latitude of the oxts-unit (deg)
lon:   longitude of the oxts-unit (deg)
alt:   altitude of the oxts-unit (m)
roll:  roll angle (rad),    0 = level, positive = left side up,      range: -pi   .. +pi
pitch: pitch angle (rad),   0 = level, positive = front down,        range: -pi/2 .. +pi/2
yaw:   heading (rad),       0 = east,  positive = counter clockwise, range: -pi   .. +pi
vn:    velocity towards north (m/s)
ve:    velocity towards east (m/s)
vf:    forward velocity, i.e. parallel to earth-surface (m/s)
vl:    leftward velocity, i.e. parallel to earth-surface (m/s)
vu:    upward velocity, i.e. perpendicular to earth-surface (m/s)
ax:    acceleration in x, i.e. in direction of vehicle front (m/s^2)
ay:    acceleration in y, i.e. in direction of vehicle left (m/s^2)
ay:    acceleration in z, i.e. in direction of vehicle top (m/s^2)
af:    forward acceleration (m/s^2)
al:    leftward acceleration (m/s^2)
au:    upward acceleration (m/s^2)
wx:    angular rate around x (rad/s)
wy:    angular rate around y (rad/s)
wz:    angular rate around z (rad/s)
wf:    angular rate around forward axis (rad/s)
wl:    angular rate around leftward axis (rad/s)
wu:    angular rate around upward axis (rad/s)
pos_accuracy:  velocity accuracy (north/east in m)
vel_accuracy:  velocity accuracy (north/east in m/s)
navstat:       navigation status (see navstat_to_string)
numsats:       number of satellites tracked by primary GPS receiver
posmode:       position mode of primary GPS receiver (see gps_mode_to_string)
velmode:       velocity mode of primary GPS receiver (see gps_mode_to_string)
orimode:       orientation mode of primary GPS receiver (see gps_mode_to_string)
"""


atomic_write = write_bytes  # a temporary file in the same folder + os.replace


def write_text(path: Path, text: str) -> None:
    atomic_write(path, text.encode())


def png_bytes(array: np.ndarray) -> bytes:
    """uint8 [H,W] / [H,W,3] or uint16 [H,W] -> PNG bytes (deterministic)."""
    buf = io.BytesIO()
    Image.fromarray(array).save(buf, format="PNG", compress_level=1)
    return buf.getvalue()


def write_png(path: Path, array: np.ndarray) -> None:
    atomic_write(path, png_bytes(array))


def write_npy(path: Path, array: np.ndarray) -> None:
    buf = io.BytesIO()
    np.save(buf, array)
    atomic_write(path, buf.getvalue())


def to_uint8(image: np.ndarray) -> np.ndarray:
    """float [H,W,3] in [0,1] -> uint8 (round half up)."""
    return np.floor(np.clip(image, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)


def fmt_e(values) -> str:
    """KITTI calib style: space-separated %e with 6 decimals."""
    return " ".join(f"{v:.6e}" for v in np.asarray(values, dtype=np.float64).reshape(-1))


def _size_row(size) -> str:
    return fmt_e([float(size[0]), float(size[1])])


def calib_cam_to_cam_text(rig: Rig) -> str:
    """calib_cam_to_cam.txt with S_xx, K_xx, S_rect_xx and P_rect_xx resized to rig.size;
    distortion and the unrectified extrinsics (R_xx, T_xx) as in the real file."""
    from egodepth.synth.calib import KITTI_SIZE, resize_matrix

    S = resize_matrix(rig.size, KITTI_SIZE)
    lines = [f"calib_time: {CAM_TO_CAM['calib_time']}",
             f"corner_dist: {fmt_e(CAM_TO_CAM['corner_dist'])}"]
    for i in range(4):
        # the unrectified images are treated as if they had the rectified size too
        K = S @ CAM_TO_CAM[f"K_0{i}"].reshape(3, 3)
        lines += [
            f"S_0{i}: {_size_row(rig.size)}",
            f"K_0{i}: {fmt_e(K)}",
            f"D_0{i}: {fmt_e(CAM_TO_CAM[f'D_0{i}'])}",
            f"R_0{i}: {fmt_e(CAM_TO_CAM[f'R_0{i}'])}",
            f"T_0{i}: {fmt_e(CAM_TO_CAM[f'T_0{i}'])}",
            f"S_rect_0{i}: {_size_row(rig.size)}",
            f"R_rect_0{i}: {fmt_e(CAM_TO_CAM[f'R_rect_0{i}'])}",
            f"P_rect_0{i}: {fmt_e(rig.P_rect[i])}",
        ]
    return "\n".join(lines) + "\n"


def calib_velo_to_cam_text() -> str:
    v = VELO_TO_CAM
    return (f"calib_time: {v['calib_time']}\nR: {fmt_e(v['R'])}\nT: {fmt_e(v['T'])}\n"
            f"delta_f: {fmt_e(v['delta_f'])}\ndelta_c: {fmt_e(v['delta_c'])}\n")


def calib_imu_to_velo_text() -> str:
    v = IMU_TO_VELO
    return f"calib_time: {v['calib_time']}\nR: {fmt_e(v['R'])}\nT: {fmt_e(v['T'])}\n"


def odometry_calib_text(rig: Rig) -> str:
    """Odometry calib.txt: P0..P3 (rectified, at rig.size) and Tr = velodyne -> rectified
    cam 0, in the odometry files' %.12e style."""
    def row(values):
        return " ".join(f"{v:.12e}" for v in np.asarray(values).reshape(-1))

    Tr = (rig.R_rect_00 @ rig.T_cam0_from_velo)[:3]
    lines = [f"P{i}: {row(rig.P_rect[i])}" for i in range(4)] + [f"Tr: {row(Tr)}"]
    return "\n".join(lines) + "\n"


def timestamp(i: int, dt: float = 0.1, offset_s: float = 0.0) -> str:
    """KITTI raw timestamp of frame i: `2011-09-26 13:02:25.964389801` style."""
    ns = T0_NS + int(round((i * dt + offset_s) * 1e9))
    t = T0 + timedelta(seconds=ns // 1_000_000_000)
    return f"{t:%Y-%m-%d %H:%M:%S}.{ns % 1_000_000_000:09d}"


def timestamps_text(n: int, offset_s: float = 0.0) -> str:
    return "".join(timestamp(i, offset_s=offset_s) + "\n" for i in range(n))


def times_text(n: int, dt: float = 0.1) -> str:
    """Odometry times.txt: seconds since the first frame, %e."""
    return "".join(f"{i * dt:.6e}\n" for i in range(n))


def _g(v: float) -> str:
    s = f"{v:.14g}"
    return "0" if s == "-0" else s


def oxts_line(fields: np.ndarray) -> str:
    """One oxts record: 25 floats (%.14g, as the real files) and 5 integers."""
    return " ".join([_g(float(v)) for v in fields[:25]] + [str(int(v)) for v in fields[25:30]])


def poses_text(T: np.ndarray) -> str:
    """KITTI pose file: per pose [4,4], the top 3x4 row-major, %e with 6 decimals."""
    return "".join(fmt_e(t[:3]) + "\n" for t in np.asarray(T))


def velodyne_bytes(points: np.ndarray) -> bytes:
    """[N,4] x, y, z, reflectance -> KITTI .bin (float32, little-endian)."""
    return np.ascontiguousarray(points, dtype="<f4").tobytes()
