"""What `infer` writes besides the depth arrays: KITTI's 16-bit depth PNGs (and their
reader) and the trajectory in the KITTI and TUM formats.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

PNG16_SCALE = 256.0  # KITTI depth PNGs: uint16 value = metres * 256


def write_png16(path: str | Path, depth: np.ndarray) -> Path:
    """depth [H,W] metres -> KITTI 16-bit PNG (uint16 = round(depth * 256), 0 = invalid).

    Non-finite or non-positive depth is written as 0; depth beyond 65535/256 m saturates.
    """
    from PIL import Image

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    depth = np.asarray(depth, dtype=np.float64)
    valid = np.isfinite(depth) & (depth > 0)
    value = np.where(valid, np.clip(np.rint(depth * PNG16_SCALE), 1, 65535), 0).astype(np.uint16)
    Image.fromarray(value).save(path)
    return path


def read_png16(path: str | Path) -> np.ndarray:
    """KITTI 16-bit depth PNG -> float32 [H,W] metres, 0 where invalid."""
    from PIL import Image

    with Image.open(path) as img:
        value = np.asarray(img, dtype=np.float64)
    return (value / PNG16_SCALE).astype(np.float32)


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
