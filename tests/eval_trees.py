"""Tiny hand-built KITTI raw / odometry trees and a tiny checkpoint, for the evaluation tests
and the bad-input table (tests/bad_input/cases_eval.py)."""

from pathlib import Path

import numpy as np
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


def build_kitti_raw(tmp_path: Path):
    """tmp_path/raw with 3 frames, tmp_path/files.txt listing them; returns (root, file list
    path, dense proj-z depths [3,H,W])."""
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


def build_kitti_odometry(tmp_path: Path):
    """tmp_path/odom with sequence 09 of 30 frames (images 64x128) and its calib.txt;
    returns (root, poses [30,4,4])."""
    from egodepth.data.kitti_odometry import write_poses

    root = tmp_path / "odom"
    seq = root / "sequences" / "09"
    (seq / "image_2").mkdir(parents=True)
    (root / "poses").mkdir(parents=True)
    rng = np.random.default_rng(1)
    n = 30
    G = np.tile(np.eye(4), (n, 1, 1))
    yaw = np.cumsum(rng.normal(0, 0.02, n))
    for i in range(n):
        c, s = np.cos(yaw[i]), np.sin(yaw[i])
        G[i, :3, :3] = [[c, 0, s], [0, 1, 0], [-s, 0, c]]
    G[:, 2, 3] = np.arange(n) * 0.8
    G[:, 0, 3] = np.cumsum(np.sin(yaw)) * 0.8
    write_poses(root / "poses" / "09.txt", G)
    (seq / "times.txt").write_text("".join(f"{0.1 * i:e}\n" for i in range(n)))
    P = "100 0 63.5 {} 0 100 31.5 0 0 0 1 0"
    (seq / "calib.txt").write_text("".join(f"P{c}: {P.format(-5.0 * c)}\n" for c in range(4)))
    for i in range(n):
        img = (rng.random((64, 128, 3)) * 255).astype(np.uint8)
        Image.fromarray(img).save(seq / "image_2" / f"{i:06d}.png")
    return root, G


def make_checkpoint(path, snippet_length=3, variant="bf_attention", *overrides):
    """A tiny untrained checkpoint (64x128 input, quarter-width networks) at path; overrides
    are key=value config overrides."""
    from egodepth.checkpoint import save_checkpoint
    from egodepth.config import load_config
    from egodepth.models import build_disp_net, build_pose_net

    cfg = load_config(None, ["data.height=64", "data.width=128", f"variant={variant}",
                             f"data.snippet_length={snippet_length}", "model.width=0.25",
                             *overrides])
    save_checkpoint(path, {
        "config": cfg.to_dict(),
        "disp_net": build_disp_net(cfg).state_dict(),
        "pose_net": build_pose_net(cfg).state_dict(),
    })
    return path
