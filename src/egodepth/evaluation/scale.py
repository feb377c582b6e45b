"""Metric scale from the camera's known height above the road (issue #50, item 8).

A monocular network's depth and translations are known up to one factor (paper Section
III). A camera mounted at a known height h over a flat road fixes it: back-project the
pixels of the lower image band with K, fit the road plane robustly, and its distance from
the camera centre is the network's estimate of h; scale = h / that distance. KITTI's
camera 02 sits 1.65 m above the road (its setup page); a synthetic world's at exactly
`egodepth.synth.calib.camera_height()` (1.659 m at zero pitch and roll).

The fit: points X = depth * K^-1 [u, v, 1] of the band's pixels (rows below `top` of the
height, columns between `side` and 1 - `side` of the width, where the road is in a
forward-looking driving camera), RANSAC over planes whose normal is within `max_tilt`
degrees of the camera's down axis (OpenCV y), inliers within `tolerance` x the plane's
distance, then least squares on the inliers, repeated until they settle. Walls and cars
in the band are vertical and fail the tilt test; a raised pavement is a smaller plane.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

KITTI_CAMERA_HEIGHT = 1.65  # metres, camera 02 above the road (KITTI's sensor setup)


@dataclass(frozen=True)
class GroundPlane:
    """The road plane n . X = height in camera coordinates (n unit, pointing down)."""

    normal: np.ndarray  # [3]
    height: float  # distance of the camera centre from the plane, in the depth's units
    inliers: float  # fraction of the band's points on the plane
    points: int  # points fitted


def band_points(
    depth: np.ndarray, K: np.ndarray, *, top: float = 0.6, side: float = 0.15,
    max_points: int = 6000,
) -> np.ndarray:
    """Camera-frame points [M,3] of the lower band of depth [H,W] (K [3,3] at its size)."""
    depth = np.asarray(depth, dtype=np.float64)
    K = np.asarray(K, dtype=np.float64)
    if depth.ndim != 2:
        raise ValueError(f"depth: expected [H,W], got {list(depth.shape)}")
    if K.shape != (3, 3):
        raise ValueError(f"K: expected [3,3], got {list(K.shape)}")
    h, w = depth.shape
    r0, c0, c1 = int(np.floor(top * h)), int(np.floor(side * w)), int(np.ceil((1 - side) * w))
    v, u = np.mgrid[r0:h, c0:c1]
    d = depth[r0:h, c0:c1]
    ok = np.isfinite(d) & (d > 0)
    u, v, d = u[ok].astype(np.float64), v[ok].astype(np.float64), d[ok]
    stride = max(1, int(np.ceil(d.size / max_points)))  # deterministic thinning
    u, v, d = u[::stride], v[::stride], d[::stride]
    rays = np.linalg.solve(K, np.stack([u, v, np.ones_like(u)]))  # [3,M], z = 1
    return (rays * d).T


def fit_ground_plane(
    depth: np.ndarray, K: np.ndarray, *, top: float = 0.6, side: float = 0.15,
    max_tilt: float = 25.0, tolerance: float = 0.03, iterations: int = 200, seed: int = 0,
) -> GroundPlane | None:
    """The road plane of depth [H,W] seen through K [3,3] (at depth's size), or None when
    no plane within `max_tilt` degrees of level holds at least 10 % of the band's points."""
    X = band_points(depth, K, top=top, side=side)
    if len(X) < 10:
        return None
    rng = np.random.default_rng(seed)
    cos_tilt = np.cos(np.deg2rad(max_tilt))
    best_n, best_h, best_count = None, 0.0, 0
    picks = rng.integers(0, len(X), size=(iterations, 3))
    for i, j, k in picks:
        n = np.cross(X[j] - X[i], X[k] - X[i])
        norm = np.linalg.norm(n)
        if norm == 0:
            continue
        n = n / norm
        if n[1] < 0:
            n = -n
        hgt = float(n @ X[i])
        if n[1] < cos_tilt or hgt <= 0:  # not level, or the camera is not above it
            continue
        count = int(np.count_nonzero(np.abs(X @ n - hgt) < tolerance * hgt))
        if count > best_count:
            best_n, best_h, best_count = n, hgt, count
    if best_n is None:
        return None
    n, hgt = best_n, best_h
    inl = np.abs(X @ n - hgt) < tolerance * hgt
    for _ in range(10):  # least squares on the inliers until they settle
        if inl.sum() < 3:
            return None
        c = X[inl].mean(0)
        n = np.linalg.svd(X[inl] - c, full_matrices=False)[2][-1]
        if n[1] < 0:
            n = -n
        hgt = float(n @ c)
        if hgt <= 0:
            return None
        new = np.abs(X @ n - hgt) < tolerance * hgt
        if np.array_equal(new, inl):
            break
        inl = new
    if inl.mean() < 0.1 or n[1] < cos_tilt:
        return None
    return GroundPlane(normal=n, height=hgt, inliers=float(inl.mean()), points=len(X))


def camera_height_scale(depth: np.ndarray, K: np.ndarray, camera_height: float,
                        **fit) -> float | None:
    """camera_height / the fitted road plane's distance: the factor that makes depth [H,W]
    metric; None where no road plane is found (see `fit_ground_plane`)."""
    if not (np.isfinite(camera_height) and camera_height > 0):
        raise ValueError(f"camera_height: expected a positive number, got {camera_height}")
    plane = fit_ground_plane(depth, K, **fit)
    return None if plane is None else camera_height / plane.height


def sequence_scale(ratios: list[float | None]) -> tuple[float | None, int]:
    """(median of the frames' scales, frames with a road plane): one factor for a sequence,
    as a monocular model has one unknown scale; the median ignores frames whose road was
    hidden or mis-fitted."""
    good = [r for r in ratios if r is not None]
    return (float(np.median(good)) if good else None), len(good)


def frame_scales_from_depth(
    disp_net, paths, K: np.ndarray, image_size: tuple[int, int], height: int, width: int,
    device, camera_height: float, batch_size: int = 8, *, normalize: bool = False,
) -> list[float | None]:
    """Each frame's camera-height scale (None: no road plane) of DispNet's depth at the
    network's width x height, K [3,3] of the images at image_size (w, h), scaled to the
    network's. normalize: of the depth divided by its own mean, the unit PoseNet's
    translations are in when the model trained with loss.normalize_depth (the warp uses
    depth / mean): a translation's metres are then that frame's scale, not one factor."""
    import torch

    from egodepth.evaluation._net import predict_depths
    from egodepth.geometry import scale_intrinsics

    K_net = scale_intrinsics(torch.as_tensor(K, dtype=torch.float64), width / image_size[0],
                             height / image_size[1]).numpy()
    return [camera_height_scale(depth / depth.mean() if normalize else depth, K_net,
                                camera_height)
            for depth, _ in predict_depths(disp_net, paths, height, width, device, batch_size)]


def scaled_translations(rel: np.ndarray, scales: list[float | None], length: int
                        ) -> np.ndarray:
    """rel [N-1,4,4] T_{t from t+1} with each pair's translation times the scale of the
    target of the snippet it was read from (frame t, clamped to the snippets' targets
    L//2 .. N-1-L//2 at the ends, as the chaining reads them); a frame without a road
    plane takes the median of the others'. Raises ValueError if no frame has one."""
    median, _ = sequence_scale(scales)
    if median is None:
        raise ValueError("no frame has a road plane")
    n, c = len(rel) + 1, length // 2
    out = np.array(rel, dtype=np.float64, copy=True)
    for t in range(len(out)):
        k = scales[min(max(t, c), n - 1 - c)]
        out[t, :3, 3] *= median if k is None else k
    return out


def camera_height_arg(value: str, root) -> tuple[float, str]:
    """(metres, where from) for a --camera-height option: a number, or "auto": a synthetic
    world's camera (synth_summary.json at the root or the folder above), else KITTI's."""
    import math
    from pathlib import Path

    from egodepth.errors import InputError

    if value != "auto":
        try:
            metres = float(value)
        except ValueError:
            metres = math.nan
        if not (math.isfinite(metres) and metres > 0):
            raise InputError(f"--camera-height {value}: expected auto or metres > 0")
        return metres, f"--camera-height {value}"
    root = Path(root)
    if any((d / "synth_summary.json").is_file() for d in (root, root.parent)):
        from egodepth.synth.calib import camera_height

        return camera_height(), "the synthetic world's camera 02"
    return KITTI_CAMERA_HEIGHT, "KITTI's camera 02"
