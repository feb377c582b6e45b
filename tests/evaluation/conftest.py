"""Tiny hand-built KITTI raw / odometry trees and a tiny checkpoint for the CLI tests."""

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

DATE = "2011_09_26"
DRIVE = f"{DATE}_drive_0001_sync"
H, W = 60, 200
K = np.array([[100.0, 0, W / 2], [0, 100.0, H / 2], [0, 0, 1]])
# velodyne x forward, y left, z up -> camera x right, y down, z forward; camera 0.27 m ahead
T_CAM_FROM_VELO = np.array([[0, -1, 0, 0], [0, 0, -1, 0], [1, 0, 0, -0.27], [0, 0, 0, 1.0]])


def _write_calib(date_dir: Path) -> None:
    P = np.concatenate([K, np.zeros((3, 1))], 1)
    f = " ".join
    date_dir.mkdir(parents=True, exist_ok=True)
    (date_dir / "calib_cam_to_cam.txt").write_text(
        f"R_rect_00: {f(map(str, np.eye(3).ravel()))}\n"
        f"P_rect_02: {f(map(str, P.ravel()))}\nP_rect_03: {f(map(str, P.ravel()))}\n"
        f"S_rect_02: {W} {H}\nS_rect_03: {W} {H}\n"
    )
    (date_dir / "calib_velo_to_cam.txt").write_text(
        f"R: {f(map(str, T_CAM_FROM_VELO[:3, :3].ravel()))}\n"
        f"T: {f(map(str, T_CAM_FROM_VELO[:3, 3]))}\n"
    )
    (date_dir / "calib_imu_to_velo.txt").write_text(
        f"R: {f(map(str, np.eye(3).ravel()))}\nT: 0 0 0\n"
    )


def scan_of_depth(depth: np.ndarray) -> np.ndarray:
    """One velodyne point per pixel (r, c) with depth > 0, projecting to u = c+1, v = r+1."""
    r, c = np.nonzero(depth)
    z = depth[r, c]
    cam = np.linalg.inv(K) @ np.stack([c + 1.0, r + 1.0, np.ones_like(z)]) * z
    velo = np.linalg.inv(T_CAM_FROM_VELO) @ np.concatenate([cam, np.ones((1, len(z)))])
    return np.concatenate([velo[:3].T, np.zeros((len(z), 1))], 1).astype(np.float32)


@pytest.fixture
def kitti_raw(tmp_path):
    """Root with 3 frames; returns (root, file list path, dense proj-z depths [3,H,W])."""
    root = tmp_path / "raw"
    _write_calib(root / DATE)
    drive = root / DATE / DRIVE
    (drive / "image_02" / "data").mkdir(parents=True)
    (drive / "velodyne_points" / "data").mkdir(parents=True)
    rng = np.random.default_rng(0)
    rows = np.arange(H)[:, None].repeat(W, 1)
    depths = []
    for i in range(3):
        depth = np.where(rows > H // 3, 4.0 + 0.5 * rows + i, 0.0)  # a ground plane
        depth *= rng.random((H, W)) < 0.3  # sparse, like a scan
        depths.append(depth)
        scan_of_depth(depth).tofile(drive / "velodyne_points" / "data" / f"{i:010d}.bin")
        img = (rng.random((H, W, 3)) * 255).astype(np.uint8)
        Image.fromarray(img).save(drive / "image_02" / "data" / f"{i:010d}.png")
    files = tmp_path / "files.txt"
    files.write_text("".join(f"{DATE}/{DRIVE}/image_02/data/{i:010d}.png\n" for i in range(3)))
    return root, files, np.stack(depths)
