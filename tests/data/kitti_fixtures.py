"""Helpers for tests/data: tiny KITTI raw / odometry layouts (real calib, its principal point
moved into the tiny frames; random frames)."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
from PIL import Image

SAMPLES = Path(__file__).resolve().parents[3] / "shared" / "kitti_format_samples"
if not SAMPLES.is_dir():  # the checkout may sit elsewhere; the samples live in /work/shared
    SAMPLES = Path("/work/shared/kitti_format_samples")
SAMPLE_DATE = SAMPLES / "2011_09_26"
SAMPLE_OXTS = SAMPLE_DATE / "2011_09_26_drive_0001_sync" / "oxts" / "data" / "0000000000.txt"
EARTH_RADIUS = 6378137.0


def oxts_line(lat: float, lon: float, alt: float, roll: float, pitch: float, yaw: float) -> str:
    """An oxts record: the sample's values with the 6 pose fields replaced."""
    values = SAMPLE_OXTS.read_text().split()
    values[:6] = [repr(v) for v in (lat, lon, alt, roll, pitch, yaw)]
    return " ".join(values) + "\n"


def enu_to_latlon(x: float, y: float, lat0: float, lon0: float) -> tuple[float, float]:
    """Invert the devkit's Mercator projection (scale cos(lat0)) around (lat0, lon0)."""
    s = np.cos(np.deg2rad(lat0))
    mx0 = s * lon0 * np.pi * EARTH_RADIUS / 180
    my0 = s * EARTH_RADIUS * np.log(np.tan((90 + lat0) * np.pi / 360))
    lon = (mx0 + x) * 180 / (np.pi * EARTH_RADIUS * s)
    lat = 360 / np.pi * np.arctan(np.exp((my0 + y) / (s * EARTH_RADIUS))) - 90
    return float(lat), float(lon)


def write_image(path: Path, arr: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(arr).save(path)


KITTI_WH = (1242, 375)  # the sample calibration's rectified image size (S_rect_0X)


def fitted_projection(P: np.ndarray, w: int, h: int) -> np.ndarray:
    """A sample [3,4] P_rect with its principal point moved into w x h frames (at the same
    fraction of the image as in KITTI's 1242x375), focal lengths and the camera's offset
    t = K^-1 P[:, 3] kept: prepare refuses a principal point outside the frames."""
    K = P[:, :3].copy()
    t = np.linalg.solve(K, P[:, 3])
    K[0, 2] *= w / KITTI_WH[0]
    K[1, 2] *= h / KITTI_WH[1]
    return np.concatenate([K, (K @ t)[:, None]], axis=1)


def fitted_cam_to_cam(w: int, h: int) -> str:
    """The sample calib_cam_to_cam.txt with every P_rect_0X fitted to w x h frames."""
    lines = []
    for line in (SAMPLE_DATE / "calib_cam_to_cam.txt").read_text().splitlines():
        if line.startswith("P_rect_0"):
            key, values = line.split(":", 1)
            P = fitted_projection(np.array(values.split(), float).reshape(3, 4), w, h)
            line = f"{key}: " + " ".join(f"{v:.12e}" for v in P.ravel())
        lines.append(line)
    return "\n".join(lines) + "\n"


def make_drive(
    root: Path,
    date: str,
    number: int,
    *,
    frames: int = 7,
    size: tuple[int, int] = (24, 78),
    cameras: tuple[int, ...] = (2, 3),
    yaw: float = 0.0,
    step: float = 1.0,
    seed: int = 0,
) -> Path:
    """A drive `<root>/<date>/<date>_drive_NNNN_sync` with random frames, oxts moving `step`
    metres a frame along the heading `yaw` (0 = east), a velodyne scan per frame."""
    rng = np.random.default_rng(seed + number)
    date_dir = root / date
    date_dir.mkdir(parents=True, exist_ok=True)
    h, w = size
    if not (date_dir / "calib_cam_to_cam.txt").exists():
        (date_dir / "calib_cam_to_cam.txt").write_text(fitted_cam_to_cam(w, h))
    for name in ("calib_velo_to_cam.txt", "calib_imu_to_velo.txt"):
        if not (date_dir / name).exists():
            shutil.copy(SAMPLE_DATE / name, date_dir / name)
    drive = date_dir / f"{date}_drive_{number:04d}_sync"
    for cam in cameras:
        for i in range(frames):
            write_image(
                drive / f"image_{cam:02d}" / "data" / f"{i:010d}.png",
                rng.integers(0, 256, (h, w, 3), dtype=np.uint8),
            )
    (drive / "oxts" / "data").mkdir(parents=True, exist_ok=True)
    lat0, lon0 = 49.015003823272, 8.4342971002335
    for i in range(frames):
        lat, lon = enu_to_latlon(i * step * np.cos(yaw), i * step * np.sin(yaw), lat0, lon0)
        (drive / "oxts" / "data" / f"{i:010d}.txt").write_text(
            oxts_line(lat, lon, 116.4, 0.0, 0.0, yaw)
        )
    (drive / "velodyne_points" / "data").mkdir(parents=True, exist_ok=True)
    for i in range(frames):
        rng.standard_normal((50, 4)).astype(np.float32).tofile(
            drive / "velodyne_points" / "data" / f"{i:010d}.bin"
        )
    stamps = "".join(f"2011-09-26 13:02:{25 + i * 0.1:012.9f}\n" for i in range(frames))
    for sub in ("oxts", "velodyne_points", *(f"image_{c:02d}" for c in cameras)):
        (drive / sub / "timestamps.txt").write_text(stamps)
    return drive


def make_odometry(root: Path, sequence: str = "00", *, frames: int = 6,
                  size: tuple[int, int] = (24, 78), seed: int = 0) -> Path:
    """`<root>/sequences/NN` (image_2, calib.txt from the raw sample's P_rect, times.txt) and
    `<root>/poses/NN.txt`: camera 0 moving 1 m a frame forward (+z)."""
    from egodepth.data.kitti_raw import read_calib_file

    rng = np.random.default_rng(seed)
    seq = root / "sequences" / sequence
    for i in range(frames):
        write_image(seq / "image_2" / f"{i:06d}.png",
                    rng.integers(0, 256, (*size, 3), dtype=np.uint8))
    c2c = read_calib_file(SAMPLE_DATE / "calib_cam_to_cam.txt")
    lines = [
        f"P{k}: " + " ".join(
            f"{v:.12e}" for v in fitted_projection(c2c[f"P_rect_0{k}"].reshape(3, 4),
                                                   size[1], size[0]).ravel())
        for k in range(4)
    ]
    lines.append("Tr: " + " ".join(["1", "0", "0", "0", "0", "1", "0", "0", "0", "0", "1", "0"]))
    (seq / "calib.txt").write_text("\n".join(lines) + "\n")
    (seq / "times.txt").write_text("".join(f"{i * 0.1:.6e}\n" for i in range(frames)))
    (root / "poses").mkdir(parents=True, exist_ok=True)
    poses = "".join(f"1 0 0 0 0 1 0 0 0 0 1 {float(i)}\n" for i in range(frames))
    (root / "poses" / f"{sequence}.txt").write_text(poses)
    return seq


def render_plane(K: np.ndarray, T_world_from_cam: np.ndarray, h: int, w: int):
    """Exact image [3,H,W] and depth [1,H,W] of the textured plane z_world = 10 - 0.2 x_world
    seen by a camera (OpenCV axes); the texture is smooth so bilinear sampling is accurate."""
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    rays = np.linalg.inv(K) @ np.stack([u.ravel(), v.ravel(), np.ones(u.size)])
    R, t = T_world_from_cam[:3, :3], T_world_from_cam[:3, 3:]
    d = R @ rays  # world ray directions
    # plane n.X = c with n = (0.2, 0, 1), c = 10
    n = np.array([[0.2, 0.0, 1.0]])
    s = (10.0 - n @ t) / (n @ d)  # ray parameter = camera depth since rays have z = 1
    X = t + d * s
    img = plane_texture(X).reshape(3, h, w)
    depth = s.reshape(1, h, w)
    return img.astype(np.float32), depth.astype(np.float32)


def plane_texture(X: np.ndarray) -> np.ndarray:
    """RGB [3,N] of world points X [3,N] (a smooth function of world x, y)."""
    x, y = X[0], X[1]
    return np.stack([
        0.5 + 0.35 * np.sin(3.9 * x) * np.cos(2.7 * y),
        0.5 + 0.35 * np.cos(2.1 * x + 1.2 * y),
        0.5 + 0.35 * np.sin(1.5 * y - 2.4 * x),
    ])
