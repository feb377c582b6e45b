"""Readers for the KITTI raw layout (calibration, velodyne, oxts, timestamps, images)."""

from __future__ import annotations

import re
from dataclasses import dataclass, fields
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from egodepth.errors import InputError
from egodepth.textfile import read_text


def read_calib_file(path: str | Path) -> dict[str, np.ndarray | str]:
    """Parse a KITTI calibration text file: `KEY: v1 v2 ...` lines.

    Numeric values become float64 arrays (flat); non-numeric ones (calib_time) stay str.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: calibration file not found")
    out: dict[str, np.ndarray | str] = {}
    for lineno, line in enumerate(read_text(path, "a KITTI calibration file").splitlines(), 1):
        if not line.strip():
            continue
        key, sep, value = line.partition(":")
        if not sep:
            raise InputError(f"{path}:{lineno}: expected 'KEY: values', got {line[:40]!r}")
        try:
            out[key.strip()] = np.array([float(x) for x in value.split()], dtype=np.float64)
        except ValueError:
            out[key.strip()] = value.strip()
    return out


def _mat(calib: dict, key: str, shape: tuple[int, ...], path: Path) -> np.ndarray:
    value = calib.get(key)
    if not isinstance(value, np.ndarray) or value.size != int(np.prod(shape)):
        raise InputError(f"{path}: expected key {key!r} with {int(np.prod(shape))} numbers")
    # float() parses "nan" and "inf": a calibration holding them would flow into cam.txt
    # and stop training much later with NaN losses or a LinAlgError.
    if not np.isfinite(value).all():
        raise InputError(f"{path}: {key} holds nan or inf (expected finite numbers)")
    return value.reshape(shape)


def check_projection(P: np.ndarray, path: str | Path, key: str) -> np.ndarray:
    """P ([3,3] K or [3,4] K [I | t]) unchanged, or InputError naming `path` and `key` when
    its focal lengths are not positive and finite or any entry is nan / inf."""
    P = np.asarray(P, dtype=np.float64)
    if not np.isfinite(P).all():
        raise InputError(f"{path}: {key} holds nan or inf (expected finite numbers)")
    fx, fy = P[0, 0], P[1, 1]
    if fx <= 0 or fy <= 0:
        raise InputError(
            f"{path}: {key} has focal lengths fx={fx:g}, fy={fy:g} (expected both > 0)"
        )
    return P


def check_principal_point(K: np.ndarray, size: tuple[int, int], source: str | Path,
                          frames: str | Path) -> None:
    """InputError naming `source` (the calibration file, or the option) when K's principal
    point lies outside frames of size = (width, height): a K for another camera or
    resolution, or cx and cy swapped, which would warp every snippet about the wrong centre
    without a word. `frames`: where those frames are, for the message."""
    w, h = size
    cx, cy = float(K[0, 2]), float(K[1, 2])
    if not (0.0 <= cx <= w and 0.0 <= cy <= h):
        raise InputError(
            f"{source}: principal point cx={cx:g}, cy={cy:g} lies outside the {w}x{h} frames "
            f"of {frames} (expected 0 <= cx <= {w}, 0 <= cy <= {h}: the calibration of these "
            "frames)"
        )


def _rigid(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.ravel(t)
    return T


@dataclass
class RawCalib:
    """Calibration of one KITTI raw recording day (the three calib_*.txt of a date folder).

    P_rect_02, P_rect_03: [3,4] projection of rectified camera-0 coordinates to the
        rectified images of cameras 02 / 03 (KITTI's P_rect_0X).
    R_rect_00: [3,3] rectifying rotation of camera 0; R_rect_00_4x4 the same as [4,4].
    T_cam0_from_velo: [4,4] velodyne -> unrectified camera 0 (calib_velo_to_cam.txt).
    T_velo_from_imu: [4,4] IMU/GPS -> velodyne (calib_imu_to_velo.txt).
    S_rect_02, S_rect_03: (width, height) of the rectified images.
    """

    P_rect_02: np.ndarray
    P_rect_03: np.ndarray
    R_rect_00: np.ndarray
    T_cam0_from_velo: np.ndarray
    T_velo_from_imu: np.ndarray
    S_rect_02: tuple[int, int]
    S_rect_03: tuple[int, int]

    @property
    def R_rect_00_4x4(self) -> np.ndarray:
        return _rigid(self.R_rect_00, np.zeros(3))

    def P_rect(self, camera: int) -> np.ndarray:
        """[3,4] P_rect_02 or P_rect_03."""
        if camera not in (2, 3):
            raise ValueError(f"camera: expected 2 or 3, got {camera!r}")
        return self.P_rect_02 if camera == 2 else self.P_rect_03

    def K(self, camera: int) -> np.ndarray:
        """[3,3] intrinsics of the rectified image of camera 02 / 03."""
        return self.P_rect(camera)[:, :3].copy()

    def T_cam_from_rect0(self, camera: int) -> np.ndarray:
        """[4,4] rectified camera 0 -> rectified camera 02/03: a pure translation K^-1 P[:,3].

        The rectified cameras share R_rect_00's orientation; P_rect_0X = K [I | t].
        """
        P = self.P_rect(camera)
        return _rigid(np.eye(3), np.linalg.solve(P[:, :3], P[:, 3]))

    def T_cam_from_velo(self, camera: int) -> np.ndarray:
        """[4,4] velodyne -> rectified camera 02/03 (OpenCV axes, metres)."""
        return self.T_cam_from_rect0(camera) @ self.R_rect_00_4x4 @ self.T_cam0_from_velo

    def T_cam_from_imu(self, camera: int) -> np.ndarray:
        """[4,4] IMU/GPS (oxts) -> rectified camera 02/03."""
        return self.T_cam_from_velo(camera) @ self.T_velo_from_imu

    def P_velo_to_image(self, camera: int) -> np.ndarray:
        """[3,4] velodyne points to pixels of image 02/03 (the devkit's P_rect @ R_rect @ Tr)."""
        return self.P_rect(camera) @ self.R_rect_00_4x4 @ self.T_cam0_from_velo


def read_raw_calib(date_dir: str | Path) -> RawCalib:
    """Read calib_cam_to_cam.txt, calib_velo_to_cam.txt, calib_imu_to_velo.txt of a date folder.

    Raises InputError naming the missing file or key.
    """
    date_dir = Path(date_dir)
    c2c_path = date_dir / "calib_cam_to_cam.txt"
    v2c_path = date_dir / "calib_velo_to_cam.txt"
    i2v_path = date_dir / "calib_imu_to_velo.txt"
    c2c = read_calib_file(c2c_path)
    v2c = read_calib_file(v2c_path)
    i2v = read_calib_file(i2v_path)

    def size(key: str) -> tuple[int, int]:
        s = _mat(c2c, key, (2,), c2c_path)
        return int(round(s[0])), int(round(s[1]))

    def projection(key: str) -> np.ndarray:
        return check_projection(_mat(c2c, key, (3, 4), c2c_path), c2c_path, key)

    return RawCalib(
        P_rect_02=projection("P_rect_02"),
        P_rect_03=projection("P_rect_03"),
        R_rect_00=_mat(c2c, "R_rect_00", (3, 3), c2c_path),
        T_cam0_from_velo=_rigid(_mat(v2c, "R", (3, 3), v2c_path), _mat(v2c, "T", (3,), v2c_path)),
        T_velo_from_imu=_rigid(_mat(i2v, "R", (3, 3), i2v_path), _mat(i2v, "T", (3,), i2v_path)),
        S_rect_02=size("S_rect_02"),
        S_rect_03=size("S_rect_03"),
    )


def read_velodyne(path: str | Path) -> np.ndarray:
    """A velodyne scan: [N,4] float32 rows (x, y, z, reflectance), velodyne frame, metres."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: velodyne scan not found")
    nbytes = path.stat().st_size
    if nbytes % 16:
        raise InputError(
            f"{path}: {nbytes} bytes is not a multiple of 16 (expected float32 x,y,z,r records)"
        )
    return np.fromfile(path, dtype=np.float32).reshape(-1, 4)


OXTS_FIELDS = (
    "lat", "lon", "alt", "roll", "pitch", "yaw", "vn", "ve", "vf", "vl", "vu",
    "ax", "ay", "az", "af", "al", "au", "wx", "wy", "wz", "wf", "wl", "wu",
    "pos_accuracy", "vel_accuracy", "navstat", "numsats", "posmode", "velmode", "orimode",
)


@dataclass
class OxtsPacket:
    """One oxts record (KITTI raw `oxts/data/N.txt`), the 30 fields of oxts/dataformat.txt.

    lat, lon in degrees; alt in metres; roll, pitch, yaw in radians (yaw 0 = east,
    counter-clockwise); velocities m/s; accelerations m/s^2; angular rates rad/s.
    """

    lat: float
    lon: float
    alt: float
    roll: float
    pitch: float
    yaw: float
    vn: float
    ve: float
    vf: float
    vl: float
    vu: float
    ax: float
    ay: float
    az: float
    af: float
    al: float
    au: float
    wx: float
    wy: float
    wz: float
    wf: float
    wl: float
    wu: float
    pos_accuracy: float
    vel_accuracy: float
    navstat: int
    numsats: int
    posmode: int
    velmode: int
    orimode: int


def read_oxts(path: str | Path) -> OxtsPacket:
    """Parse one oxts record: a single line of 30 numbers."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: oxts record not found")
    try:
        values = [float(x) for x in read_text(path, "an oxts record").split()]
    except ValueError:
        raise InputError(f"{path}: expected 30 numbers (an oxts record)") from None
    if len(values) != len(OXTS_FIELDS):
        raise InputError(f"{path}: expected 30 numbers (an oxts record), got {len(values)}")
    bad = [name for name, v in zip(OXTS_FIELDS, values, strict=True) if not np.isfinite(v)]
    if bad:  # float() parses "nan": one such record made 9 of 12 pose rows nan
        raise InputError(f"{path}: {bad[0]} is {values[OXTS_FIELDS.index(bad[0])]} (expected "
                         "finite numbers in an oxts record)")
    kwargs = {
        name: (int(v) if f.type in (int, "int") else v)
        for name, v, f in zip(OXTS_FIELDS, values, fields(OxtsPacket), strict=True)
    }
    return OxtsPacket(**kwargs)


EARTH_RADIUS = 6378137.0  # WGS84 equatorial radius, metres (KITTI devkit convertOxtsToPose)


def _rot(axis: int, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    i, j = [(1, 2), (0, 2), (0, 1)][axis]
    R = np.eye(3)
    R[i, i], R[i, j], R[j, i], R[j, j] = c, -s, s, c
    if axis == 1:  # rotation about y: the sine signs are the other way round
        R[i, j], R[j, i] = s, -s
    return R


def oxts_to_imu_poses(packets: list[OxtsPacket]) -> np.ndarray:
    """[N,4,4] T_world_from_imu as in the KITTI devkit / pykitti.

    World = a local east-north-up frame whose origin is the first IMU position: positions
    by the Mercator projection with scale cos(lat_0), orientation R = Rz(yaw) Ry(pitch)
    Rx(roll).
    """
    if not packets:
        raise ValueError("packets: expected at least one oxts packet")
    scale = np.cos(packets[0].lat * np.pi / 180.0)
    out = np.empty((len(packets), 4, 4))
    origin = None
    for i, p in enumerate(packets):
        t = np.array([
            scale * p.lon * np.pi * EARTH_RADIUS / 180.0,
            scale * EARTH_RADIUS * np.log(np.tan((90.0 + p.lat) * np.pi / 360.0)),
            p.alt,
        ])
        if origin is None:
            origin = t
        R = _rot(2, p.yaw) @ _rot(1, p.pitch) @ _rot(0, p.roll)
        out[i] = _rigid(R, t - origin)
    return out


def oxts_to_poses(packets: list[OxtsPacket], calib: RawCalib, *, camera: int = 2) -> np.ndarray:
    """[N,4,4] T_world_from_cam of the rectified camera 02 (or 03) from oxts records.

    World = that camera at the first packet (so poses[0] is the identity), OpenCV axes.
    IMU -> camera goes through calib_imu_to_velo, calib_velo_to_cam, R_rect_00 and the
    camera's offset in P_rect_0X (`RawCalib.T_cam_from_imu`).
    """
    T_w_imu = oxts_to_imu_poses(packets)
    T_imu_from_cam = np.linalg.inv(calib.T_cam_from_imu(camera))
    T_w_cam = T_w_imu @ T_imu_from_cam
    return np.linalg.inv(T_w_cam[0]) @ T_w_cam


def read_timestamps(path: str | Path) -> np.ndarray:
    """[N] float64 seconds since the Unix epoch (UTC-naive) of `YYYY-MM-DD HH:MM:SS.fffffffff`
    lines (KITTI raw timestamps.txt). Nanoseconds are kept up to float64 precision (~0.1 us).
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: timestamps file not found")
    out = []
    text = read_text(path, "KITTI raw timestamps")
    for lineno, line in enumerate(text.splitlines(), 1):
        line = line.strip()
        if not line:
            continue
        try:
            whole, _, frac = line.partition(".")
            stamp = datetime.strptime(whole, "%Y-%m-%d %H:%M:%S").replace(tzinfo=timezone.utc)
            out.append(stamp.timestamp() + (float("0." + frac) if frac else 0.0))
        except ValueError:
            raise InputError(
                f"{path}:{lineno}: expected 'YYYY-MM-DD HH:MM:SS.fff', got {line[:40]!r}"
            ) from None
    return np.asarray(out, dtype=np.float64)


_DRIVE_RE = re.compile(r"^(\d{4}_\d{2}_\d{2})_drive_(\d{4})_sync$")


def list_drives(root: str | Path) -> list[Path]:
    """Drive folders `<root>/<date>/<date>_drive_NNNN_sync`, sorted by name."""
    root = Path(root)
    if not root.is_dir():
        raise InputError(f"{root}: KITTI raw root folder not found")
    drives = []
    for date_dir in sorted(p for p in root.iterdir() if p.is_dir()):
        for d in sorted(p for p in date_dir.iterdir() if p.is_dir()):
            m = _DRIVE_RE.match(d.name)
            if m and m.group(1) == date_dir.name:
                drives.append(d)
    return drives


def image_paths(drive_dir: str | Path, camera: int) -> list[Path]:
    """Sorted `image_0X/data/*.png` of a drive folder (camera 2 or 3); [] if none."""
    if camera not in (0, 1, 2, 3):
        raise ValueError(f"camera: expected 0..3, got {camera!r}")
    return sorted((Path(drive_dir) / f"image_{camera:02d}" / "data").glob("*.png"))


def oxts_paths(drive_dir: str | Path) -> list[Path]:
    """Sorted `oxts/data/*.txt` of a drive folder; [] if none."""
    return sorted((Path(drive_dir) / "oxts" / "data").glob("*.txt"))


def velodyne_paths(drive_dir: str | Path) -> list[Path]:
    """Sorted `velodyne_points/data/*.bin` of a drive folder; [] if none."""
    return sorted((Path(drive_dir) / "velodyne_points" / "data").glob("*.bin"))
