"""The velodyne ground-truth cache of eval-depth: one sparse npz per scan and GT mode, keyed
by a digest of every input of `depth.velodyne_depth_map`, trusted only when complete.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path

import numpy as np

# Bump when velodyne_depth_map's output changes, so maps cached by older code are redone.
GT_CACHE_VERSION = 2


def gt_cache_key(velo_path: Path, P_velo_to_img: np.ndarray, shape: tuple[int, int],
                 mode: str) -> str:
    """Hex digest of every input of `velodyne_depth_map` for one frame.

    The scan's bytes, the projection matrix (from calib_cam_to_cam.txt and
    calib_velo_to_cam.txt), the image size, the GT mode and GT_CACHE_VERSION: a cached map
    is reused only when none of them changed. A size + mtime stamp of the scan alone let an
    edited calibration reuse the old maps and report wrong metrics silently.
    The crop, depth cap and scaling are applied to the map afterwards, so they are not in it.
    """
    h = hashlib.sha256(f"v{GT_CACHE_VERSION}|{mode}|{shape[0]}x{shape[1]}|".encode())
    h.update(np.ascontiguousarray(P_velo_to_img, dtype=np.float64).tobytes())
    with open(velo_path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _payload_digest(key: str, index: np.ndarray, value: np.ndarray) -> str:
    return hashlib.sha256(key.encode() + index.tobytes() + value.tobytes()).hexdigest()


def _read_cached_gt(path: Path, key: str, shape: tuple[int, int]) -> np.ndarray | None:
    """The map cached in `path` if it is a complete entry for `key`, else None.

    The cache is disposable, so any entry that cannot be trusted is recomputed instead of
    failing the evaluation: a truncated or foreign file (BadZipFile, EOFError, missing
    arrays), another key, or a payload that does not match its digest (tampered).
    """
    try:
        with np.load(path, allow_pickle=False) as z:
            if str(z["key"]) != key:
                return None
            index, value, digest = z["index"], z["value"], str(z["digest"])
    except Exception:  # whatever a damaged zip or .npy header raises; see the docstring
        return None
    if index.dtype != np.int64 or value.dtype != np.float32 or index.ndim != 1 \
            or index.shape != value.shape or _payload_digest(key, index, value) != digest:
        return None
    if index.size and (index.min() < 0 or index.max() >= shape[0] * shape[1]):
        return None
    depth = np.zeros(shape, dtype=np.float32)
    depth.flat[index] = value
    return depth


def _write_cached_gt(path: Path, key: str, depth: np.ndarray) -> None:
    """Store the nonzero pixels of `depth`; temp file + rename, so a crash leaves no half entry."""
    path.parent.mkdir(parents=True, exist_ok=True)
    index = np.flatnonzero(depth).astype(np.int64)
    value = depth.flat[index].astype(np.float32)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, key=key, index=index, value=value,
                     digest=_payload_digest(key, index, value))
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
