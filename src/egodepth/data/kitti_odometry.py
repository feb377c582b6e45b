"""Readers and writers for the KITTI odometry layout.

    <root>/sequences/NN/image_2/%06d.png, image_3/..., calib.txt (P0..P3, Tr), times.txt
    <root>/poses/NN.txt    T_world_from_cam0 of the rectified camera 0, 12 floats a line

Pose files hold T_world_from_cam (camera-to-world), the first 3 rows row-major.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from egodepth.data.kitti_raw import check_projection, read_calib_file
from egodepth.errors import InputError
from egodepth.textfile import read_text


def read_odometry_calib(path: str | Path) -> dict[str, np.ndarray]:
    """calib.txt of a sequence -> {"P0".."P3": [3,4], "Tr": [4,4] velodyne -> camera 0}.

    Tr is optional in the file (absent in some tools' output); it is left out if missing.
    """
    path = Path(path)
    raw = read_calib_file(path)
    out: dict[str, np.ndarray] = {}
    for key in ("P0", "P1", "P2", "P3"):
        v = raw.get(key)
        if not isinstance(v, np.ndarray) or v.size != 12:
            raise InputError(f"{path}: expected key {key!r} with 12 numbers")
        out[key] = check_projection(v.reshape(3, 4), path, key)
    tr = raw.get("Tr")
    if isinstance(tr, np.ndarray):
        if tr.size != 12:
            raise InputError(f"{path}: expected 'Tr' with 12 numbers, got {tr.size}")
        if not np.isfinite(tr).all():
            raise InputError(f"{path}: 'Tr' holds nan or inf (expected finite numbers)")
        out["Tr"] = np.vstack([tr.reshape(3, 4), [0.0, 0.0, 0.0, 1.0]])
    return out


def T_cam_from_cam0(P: np.ndarray) -> np.ndarray:
    """[4,4] rectified camera 0 -> the rectified camera whose projection is P [3,4].

    The odometry cameras are rectified to a common orientation, P = K [I | t]: a pure
    translation t = K^-1 P[:,3].
    """
    T = np.eye(4)
    T[:3, 3] = np.linalg.solve(P[:, :3], P[:, 3])
    return T


def read_times(path: str | Path) -> np.ndarray:
    """times.txt: [N] float64 seconds since the start of the sequence."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: times file not found")
    try:
        text = read_text(path, "one number (seconds) a line")
        return np.array([float(x) for x in text.split()], dtype=np.float64)
    except ValueError:
        raise InputError(f"{path}: expected one number (seconds) a line") from None


def read_poses(path: str | Path) -> np.ndarray:
    """KITTI pose file -> [N,4,4] float64 T_world_from_cam; 12 floats a line."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: pose file not found")
    rows = []
    text = read_text(path, "a KITTI pose file (12 numbers a line)")
    for lineno, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        try:
            values = [float(x) for x in line.split()]
        except ValueError:
            values = []
        if len(values) != 12:
            raise InputError(
                f"{path}:{lineno}: expected 12 numbers (a 3x4 pose), got {line[:40]!r}"
            )
        rows.append(values)
    poses = np.tile(np.eye(4), (len(rows), 1, 1))
    if rows:
        poses[:, :3, :] = np.asarray(rows).reshape(-1, 3, 4)
    return poses


def write_poses(path: str | Path, poses: np.ndarray) -> None:
    """Write [N,4,4] (or [N,3,4]) T_world_from_cam in the KITTI format (%.9e, 12 a line)."""
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim != 3 or poses.shape[1:] not in ((4, 4), (3, 4)):
        raise ValueError(f"poses: expected [N,4,4] or [N,3,4], got {list(poses.shape)}")
    lines = [" ".join(f"{v:.9e}" for v in p[:3].reshape(-1)) for p in poses]
    Path(path).write_text("".join(line + "\n" for line in lines))


def list_sequences(root: str | Path) -> list[str]:
    """Sequence names (`00`, `01`, ...) under `<root>/sequences`, sorted."""
    seq_dir = Path(root) / "sequences"
    if not seq_dir.is_dir():
        raise InputError(f"{seq_dir}: KITTI odometry 'sequences' folder not found")
    return sorted(p.name for p in seq_dir.iterdir() if p.is_dir())


def image_paths(root: str | Path, sequence: str, camera: int = 2) -> list[Path]:
    """Sorted `<root>/sequences/<sequence>/image_<camera>/*.png`; [] if none."""
    if camera not in (0, 1, 2, 3):
        raise ValueError(f"camera: expected 0..3, got {camera!r}")
    return sorted((Path(root) / "sequences" / sequence / f"image_{camera}").glob("*.png"))


def parse_sequences(spec: str) -> list[str]:
    """`00-08`, `09,10`, `00-02,05` -> ['00', '01', ...] (two digits)."""
    out: list[str] = []
    for part in spec.split(","):
        part = part.strip()
        try:
            if "-" in part:
                a, b = (int(x) for x in part.split("-", 1))
                if b < a:
                    raise ValueError
                out.extend(f"{i:02d}" for i in range(a, b + 1))
            elif part:
                out.append(f"{int(part):02d}")
        except ValueError:
            raise InputError(f"--sequences {spec!r}: expected e.g. 00-08 or 09,10") from None
    if not out:
        raise InputError(f"--sequences {spec!r}: expected e.g. 00-08 or 09,10")
    twice = sorted({s for s in out if out.count(s) > 1})
    if twice:  # each target would be listed twice in train.txt, weighted double
        raise InputError(f"--sequences {spec}: names sequence {twice[0]} twice")
    return out
