"""What `infer` writes besides the depth arrays: KITTI's 16-bit depth PNGs (and their
reader) and the trajectory in the KITTI and TUM formats.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

PNG16_SCALE = 256.0  # KITTI depth PNGs: uint16 value = metres * 256
MIN_ATTENTION_SIDE = 8  # px: a gate's alpha map coarser than this on a side is not written


def depth_folders(metric: bool) -> tuple[str, str]:
    """(16-bit PNG folder, .npy folder): the names say whether the depth is in metres."""
    return ("depth_png16", "depth_npy") if metric else (
        "depth_png16_scale_free", "depth_npy_scale_free")


def scale_free_png16_factor(max_depth: float) -> float:
    """The largest power of two f with max_depth * f <= 65535: scale-free depth (network
    units, ~0.1..100) at KITTI's 256 would keep 1/256 of a unit, 2 % of a near depth."""
    f = 2.0 ** np.floor(np.log2(65535.0 / max_depth))
    return float(min(max(f, 1.0), 2.0**15))


def write_png16(path: str | Path, depth: np.ndarray, factor: float = PNG16_SCALE) -> Path:
    """depth [H,W] -> 16-bit PNG, uint16 = round(depth * factor), 0 = invalid; the default
    factor is KITTI's (metres * 256).

    Non-finite or non-positive depth is written as 0; depth beyond 65535 / factor saturates.
    """
    from PIL import Image

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    depth = np.asarray(depth, dtype=np.float64)
    valid = np.isfinite(depth) & (depth > 0)
    value = np.where(valid, np.clip(np.rint(depth * factor), 1, 65535), 0).astype(np.uint16)
    Image.fromarray(value).save(path)
    return path


def read_png16(path: str | Path, factor: float = PNG16_SCALE) -> np.ndarray:
    """16-bit depth PNG -> float32 [H,W] (value / factor: metres for KITTI's), 0 = invalid."""
    from PIL import Image

    with Image.open(path) as img:
        value = np.asarray(img, dtype=np.float64)
    return (value / factor).astype(np.float32)


def _write_trajectory(out_dir: Path, poses: np.ndarray, stamps: np.ndarray) -> tuple[Path, Path]:
    from evo.core.trajectory import PosePath3D, PoseTrajectory3D
    from evo.tools import file_interface

    kitti, tum = out_dir / "trajectory_kitti.txt", out_dir / "trajectory_tum.txt"
    se3 = list(poses)
    file_interface.write_kitti_poses_file(str(kitti), PosePath3D(poses_se3=se3))
    file_interface.write_tum_trajectory_file(
        str(tum), PoseTrajectory3D(poses_se3=se3, timestamps=stamps)
    )
    return kitti, tum
