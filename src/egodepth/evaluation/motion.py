"""Diagnostics that say why a pose or depth result is what it is.

A snippet ATE says how wrong the motion is, not how: these numbers do. For every axis of the
per-frame motion (tx, ty, tz in the camera frame; yaw, pitch, roll about the camera's y, x, z
axes) the least-squares gain of prediction on truth and their correlation: a PoseNet that
sees the turns but predicts a fifth of them has yaw correlation near 1 and gain 0.2. The
heading change over the drive is the sum of per-frame yaw, so turns beyond 180 degrees count;
its error splits into the mean per-frame yaw error (an offset: heading error = offset x
frames) and the spread about it (noise, which a chained trajectory partly averages out).
The through-origin gain cannot tell a gain below 1 from a bias on a drive that turns one way
on the whole, so the yaw is also fitted as pred = slope x true + bias: a fit with an
intercept leaves residuals that sum to zero, so the heading error is exactly
(slope - 1) x the true heading + bias x frames, and the two parts are reported apart, with
the spread the fit leaves: on a drive that turns, a slope of 1.1 alone counts as noise about
the mean error (0.1 x the true spread), never as residual about the fit.
Beside them the true per-frame yaw's own spread: with noise independent of the truth the yaw
correlation is spread / sqrt(spread^2 + noise^2), so on a drive that hardly turns even a
small noise leaves the correlation low (a correlation of 0.95 needs noise <= 0.33 x spread).
For depth, the fractions of pixels at DispNet's sigmoid cap and at its floor: collapse
detectors, since a disparity at either end of the sigmoid has no gradient left and the depth
never recovers. A map can fall either way: to the cap when its free level drifts up (section
35 of docs/learning.md), to the floor when the decoder's gain blows up and its logits go to
-inf (section 38); there AbsRel equals constant depth's while almost no pixel is at the cap.
"""

from __future__ import annotations

import numpy as np

AXES = ("tx", "ty", "tz", "yaw", "pitch", "roll")


def rotation_vector(R: np.ndarray) -> np.ndarray:
    """[N,3,3] rotations -> [N,3] axis-angle vectors (log map), angle in [0, pi]."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(np.asarray(R, np.float64)).as_rotvec()


def per_frame_motion(poses: np.ndarray) -> np.ndarray:
    """poses: [N,4,4] T_world_from_cam of consecutive frames -> [N-1,6] motion of frame i+1
    in frame i's camera axes: (tx, ty, tz, yaw, pitch, roll), yaw about y (down), pitch about
    x (right), roll about z (forward), in radians (components of the rotation vector)."""
    poses = np.asarray(poses, np.float64)
    if poses.ndim != 3 or poses.shape[1:] != (4, 4) or len(poses) < 2:
        raise ValueError(f"poses: expected [N>=2,4,4], got {list(poses.shape)}")
    return motion_vectors(np.linalg.inv(poses[:-1]) @ poses[1:])  # T_{i from i+1}


def motion_vectors(T: np.ndarray) -> np.ndarray:
    """[N,4,4] relative motions -> [N,6] (tx, ty, tz, yaw, pitch, roll) as `per_frame_motion`."""
    T = np.asarray(T, np.float64)
    rv = rotation_vector(T[:, :3, :3])
    return np.concatenate([T[:, :3, 3], rv[:, [1, 0, 2]]], 1)


def _gain_corr(pred: np.ndarray, true: np.ndarray) -> tuple[float, float]:
    """Least-squares gain g of pred ~ g * true, and the Pearson correlation."""
    denom = float(true @ true)
    gain = float(pred @ true) / denom if denom > 0 else float("nan")
    if pred.std() == 0 or true.std() == 0:
        return gain, float("nan")
    return gain, float(np.corrcoef(pred, true)[0, 1])


def motion_diagnostics(pred_poses: np.ndarray, gt_poses: np.ndarray) -> dict:
    """pred_poses, gt_poses: [N,4,4] T_world_from_cam (any common origin, the prediction at
    any scale). Returns {"translation_scale": s, "axes": {axis: {"gain", "correlation"}},
    "heading_deg": {"predicted", "true", "ratio", "offset_per_frame", "noise_per_frame",
    "true_spread_per_frame", "fit_slope", "fit_bias_per_frame", "fit_residual_per_frame",
    "error_from_slope", "error_from_bias"}}: the mean and the standard deviation of the
    per-frame yaw error, the standard deviation of the true per-frame yaw, the fit
    pred = slope x true + bias, the standard deviation of what the fit leaves, and the
    heading error's two parts under it (degrees; they sum to predicted - true).
    noise_per_frame is the spread about the mean error, so a slope off 1 counts in it on a
    drive that turns; fit_residual_per_frame is the spread the slope does not explain.

    Translations are compared after one least-squares scale s for the whole drive (monocular
    motion has no scale of its own), so a translation gain of 1 on tz and 3 on tx reads as
    "too much sideways motion for the forward motion it predicts". Rotations need no scale.
    """
    if len(pred_poses) != len(gt_poses):
        raise ValueError(f"pred_poses: expected {len(gt_poses)} poses, got {len(pred_poses)}")
    p, g = per_frame_motion(pred_poses), per_frame_motion(gt_poses)
    out, scaled = axis_gains(p, g)
    # Yaw of frame i+1 relative to frame i about the camera's down axis, summed.
    hp, ht = np.degrees(scaled[:, 3].sum()), np.degrees(g[:, 3].sum())
    ratio = float(hp / ht) if abs(ht) > 1e-9 else float("nan")
    yaw_error = np.degrees(scaled[:, 3] - g[:, 3])
    out["heading_deg"] = {"predicted": float(hp), "true": float(ht), "ratio": ratio,
                          "offset_per_frame": float(yaw_error.mean()),
                          "noise_per_frame": float(yaw_error.std()),
                          "true_spread_per_frame": float(np.degrees(g[:, 3].std())),
                          **_heading_split(np.degrees(scaled[:, 3]), np.degrees(g[:, 3]))}
    return out


def _heading_split(pred: np.ndarray, true: np.ndarray) -> dict:
    """pred ~ slope * true + bias (per-frame yaw, degrees) and the heading error's parts."""
    if len(true) < 2 or true.std() == 0:
        slope, bias, residual = float("nan"), float("nan"), float("nan")
    else:
        slope, bias = (float(v) for v in np.polyfit(true, pred, 1))
        residual = float((pred - slope * true - bias).std())
    return {"fit_slope": slope, "fit_bias_per_frame": bias, "fit_residual_per_frame": residual,
            "error_from_slope": (slope - 1.0) * float(true.sum()),
            "error_from_bias": bias * len(true)}


def axis_gains(pred: np.ndarray, true: np.ndarray) -> tuple[dict, np.ndarray]:
    """pred, true: [N,6] motion vectors (`motion_vectors`) -> ({"translation_scale": s,
    "axes": {axis: {"gain", "correlation"}}}, pred with its translations times s)."""
    pt, gt = pred[:, :3].ravel(), true[:, :3].ravel()
    s = float(pt @ gt) / float(pt @ pt) if float(pt @ pt) > 0 else 1.0
    p = pred.copy()
    p[:, :3] *= s
    axes = {}
    for i, name in enumerate(AXES):
        gain, corr = _gain_corr(p[:, i], true[:, i])
        axes[name] = {"gain": gain, "correlation": corr}
    return {"translation_scale": s, "axes": axes}, p


def cap_fraction(disp: np.ndarray, cap: float, *, tolerance: float = 0.01) -> float:
    """Fraction of disparities within `tolerance` (relative) of the cap: disp >= (1-tol) cap."""
    disp = np.asarray(disp)
    if disp.size == 0:
        return float("nan")
    return float((disp >= (1.0 - tolerance) * cap).mean())


def floor_fraction(disp: np.ndarray, level: float) -> float:
    """Fraction of disparities at or below `level`: DispNet's disparity at 1 % of its sigmoid
    (`DispNet.floor_level`), the floor's counterpart of `cap_fraction`'s 1 %."""
    disp = np.asarray(disp)
    if disp.size == 0:
        return float("nan")
    return float((disp <= level).mean())


def diagnostics_table(per_sequence: dict[str, dict]) -> str:
    """Markdown: one row per sequence, gain/correlation per axis and the heading change."""
    head = "| sequence | " + " | ".join(f"{a} gain (corr)" for a in AXES) \
        + " | heading pred / true (deg) | yaw error a frame: offset ± noise (deg) " \
        "| true yaw spread a frame (deg) | yaw fit: slope, bias ± residual a frame (deg) " \
        "| heading error from slope / bias (deg) |"
    lines = [head, "|" + "---|" * (len(AXES) + 6)]
    for seq, d in per_sequence.items():
        cells = [f"{d['axes'][a]['gain']:.2f} ({d['axes'][a]['correlation']:.2f})" for a in AXES]
        h = d["heading_deg"]
        lines.append(f"| {seq} | " + " | ".join(cells)
                     + f" | {h['predicted']:.1f} / {h['true']:.1f} | "
                     f"{h['offset_per_frame']:+.3f} ± {h['noise_per_frame']:.3f} | "
                     f"{h['true_spread_per_frame']:.3f} | "
                     f"{h['fit_slope']:.2f}, {h['fit_bias_per_frame']:+.3f} ± "
                     f"{h['fit_residual_per_frame']:.3f} | "
                     f"{h['error_from_slope']:+.1f} / {h['error_from_bias']:+.1f} |")
    return "\n".join(lines)
