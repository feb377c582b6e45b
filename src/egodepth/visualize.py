"""Figures: depth/disparity colormaps, the paper's Fig. 2 (inverse attention) and Fig. 3
(six degrees of freedom along a sequence), and a top-down trajectory plot.

All plotting uses matplotlib's Agg backend (no display needed); figures are written to
files and closed, so long evaluations do not accumulate open figures.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def colorize(
    x: np.ndarray,
    cmap: str = "magma",
    vmin: float | None = None,
    vmax: float | None = None,
) -> np.ndarray:
    """Map a scalar image x: [H,W] to uint8 RGB [H,W,3] with a matplotlib colormap.

    The range defaults to the 5th..95th percentile of the finite values (robust to the
    few very near/far pixels that would otherwise wash out a disparity map); NaN/inf
    pixels are drawn black.
    """
    from matplotlib import colormaps

    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 2:
        raise ValueError(f"x: expected [H,W], got shape {list(x.shape)}")
    finite = np.isfinite(x)
    vals = x[finite]
    if vmin is None:
        vmin = float(np.percentile(vals, 5)) if vals.size else 0.0
    if vmax is None:
        vmax = float(np.percentile(vals, 95)) if vals.size else 1.0
    if vmax <= vmin:
        vmax = vmin + 1e-12
    norm = np.clip((np.where(finite, x, vmin) - vmin) / (vmax - vmin), 0.0, 1.0)
    rgb = colormaps[cmap](norm)[..., :3]
    rgb[~finite] = 0.0
    return (rgb * 255.0 + 0.5).astype(np.uint8)


def to_uint8_image(img: np.ndarray) -> np.ndarray:
    """img: [H,W,3] float in [0,1] or [3,H,W] float, or uint8 -> uint8 [H,W,3]."""
    img = np.asarray(img)
    if img.ndim == 3 and img.shape[0] == 3 and img.shape[-1] != 3:
        img = np.transpose(img, (1, 2, 0))
    if img.dtype == np.uint8:
        return img
    return (np.clip(img, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)


def save_png(path: str | Path, img: np.ndarray) -> Path:
    """Write img (uint8 [H,W,3] / [H,W], or float in [0,1]) as PNG; creates parent folders."""
    from PIL import Image

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    arr = np.asarray(img)
    if arr.dtype != np.uint8:
        arr = (np.clip(arr, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
    Image.fromarray(arr).save(path)
    return path


def attention_image(alpha: np.ndarray) -> np.ndarray:
    """alpha: [H,W] in [0,1] -> uint8 gray [H,W,3], value = alpha * 255: white = high alpha,
    the convention of infer's attention PNGs too (the paper's Fig. 2 draws 1 - alpha)."""
    alpha = np.asarray(alpha, dtype=np.float64)
    if alpha.ndim != 2:
        raise ValueError(f"alpha: expected [H,W], got shape {list(alpha.shape)}")
    g = (np.clip(alpha, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
    return np.repeat(g[..., None], 3, axis=-1)


def attention_figure(
    path: str | Path,
    images: Sequence[np.ndarray],
    alphas: Sequence[np.ndarray],
    disps: Sequence[np.ndarray] | None = None,
) -> Path:
    """The paper's Fig. 2: each row an input image beside its attention map (white = high
    alpha, as infer writes it; the paper draws 1 - alpha).

    images: list of [H,W,3] in [0,1] (or uint8); alphas: list of [h,w] attention
    coefficients in [0,1] (any resolution; shown stretched to the image); disps: optional
    list of [h,w] disparities, drawn as a third column.
    """
    if len(images) != len(alphas) or not images:
        raise ValueError("images, alphas: expected two non-empty lists of the same length")
    if disps is not None and len(disps) != len(images):
        raise ValueError("disps: expected one disparity per image")
    plt = _pyplot()
    ncol = 3 if disps is not None else 2
    h, w = to_uint8_image(images[0]).shape[:2]
    fig, axes = plt.subplots(
        len(images), ncol, figsize=(2.0 * ncol * w / h, 2.0 * len(images)), squeeze=False
    )
    for i, (img, a) in enumerate(zip(images, alphas, strict=True)):
        img8 = to_uint8_image(img)
        cols = [(img8, "input"), (attention_image(a), "attention α (white = high α)")]
        if disps is not None:
            cols.append((colorize(np.asarray(disps[i], dtype=np.float64)), "disparity"))
        for j, (im, title) in enumerate(cols):
            ax = axes[i, j]
            ax.imshow(im, aspect="auto")
            ax.set_axis_off()
            if i == 0:
                ax.set_title(title, fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


def _save(fig, path: str | Path) -> Path:
    plt = _pyplot()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _six_dof(poses: np.ndarray) -> np.ndarray:
    """poses [N,4,4] -> [N,6] = x, y, z, roll, pitch, yaw (degrees).

    Camera axes are OpenCV's (x right, y down, z forward), so yaw turns about y, pitch about
    x and roll about z: R = Ry(yaw) Rx(pitch) Rz(roll), scipy's intrinsic "YXZ".
    """
    from scipy.spatial.transform import Rotation

    yaw, pitch, roll = Rotation.from_matrix(poses[:, :3, :3]).as_euler("YXZ", degrees=True).T
    return np.concatenate([poses[:, :3, 3], np.stack([roll, pitch, yaw], 1)], axis=1)


def six_dof_figure(
    path: str | Path,
    pred: np.ndarray,
    gt: np.ndarray | None = None,
    title: str = "",
) -> Path:
    """The paper's Fig. 3: x, y, z (m) and roll, pitch, yaw (deg) of prediction vs GT.

    pred, gt: [N,4,4] poses along a sequence (T_world_from_cam, the same frame for both,
    e.g. both starting at the identity). Angles as in `_six_dof`.
    """
    pred = np.asarray(pred, dtype=np.float64)
    if pred.ndim != 3 or pred.shape[1:] != (4, 4):
        raise ValueError(f"pred: expected [N,4,4], got {list(pred.shape)}")
    if gt is not None:
        gt = np.asarray(gt, dtype=np.float64)
        if gt.shape != pred.shape:
            raise ValueError(f"gt: expected {list(pred.shape)} like pred, got {list(gt.shape)}")
    plt = _pyplot()
    names = ["x (m)", "y (m)", "z (m)", "roll (°)", "pitch (°)", "yaw (°)"]
    p6 = _six_dof(pred)
    g6 = _six_dof(gt) if gt is not None else None
    fig, axes = plt.subplots(2, 3, figsize=(12, 5), sharex=True)
    for k, ax in enumerate(axes.ravel()):
        if g6 is not None:
            ax.plot(g6[:, k], color="k", lw=1.2, label="ground truth")
        ax.plot(p6[:, k], color="tab:red", lw=1.0, label="prediction")
        ax.set_title(names[k], fontsize=9)
        ax.grid(alpha=0.3)
    axes[1, 0].set_xlabel("frame")
    axes[0, 0].legend(fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path)


def trajectory_figure(
    path: str | Path,
    trajectories: dict[str, np.ndarray],
    title: str = "",
) -> Path:
    """Top-down (x-z plane, camera axes: x right, z forward) plot of named trajectories.

    trajectories: name -> [N,4,4] poses T_world_from_cam or [N,3] positions.
    """
    if not trajectories:
        raise ValueError("trajectories: expected at least one trajectory")
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6, 6))
    for name, tr in trajectories.items():
        tr = np.asarray(tr, dtype=np.float64)
        xyz = tr[:, :3, 3] if tr.ndim == 3 else tr
        if xyz.ndim != 2 or xyz.shape[1] != 3:
            raise ValueError(f"trajectories[{name!r}]: expected [N,4,4] or [N,3]")
        ax.plot(xyz[:, 0], xyz[:, 2], lw=1.2, label=name)
        ax.plot(xyz[:1, 0], xyz[:1, 2], "ko", ms=4)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("z (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    if title:
        ax.set_title(title)
    fig.tight_layout()
    return _save(fig, path)
