"""Contact sheet of rendered frames: image, depth colormap, moving-object mask."""

from __future__ import annotations

import numpy as np


def depth_colormap(depth: np.ndarray) -> np.ndarray:
    """depth [H,W] metres (0 = sky) -> uint8 [H,W,3], magma on inverse depth, sky black."""
    from matplotlib import colormaps

    inv = np.where(depth > 0, 1.0 / np.maximum(depth, 1e-3), 0.0)
    hi = np.percentile(inv[depth > 0], 95) if (depth > 0).any() else 1.0
    rgb = colormaps["magma"](np.clip(inv / max(hi, 1e-6), 0, 1))[..., :3]
    rgb[depth <= 0] = 0.0
    return (rgb * 255 + 0.5).astype(np.uint8)


def contact_sheet(views) -> np.ndarray:
    """views: CameraRender list -> uint8 [rows*H, 3*W, 3]: a row per frame with
    the image, its depth colormap and the image with moving pixels tinted red."""
    rows = []
    for v in views:
        img = (np.clip(v.image, 0, 1) * 255 + 0.5).astype(np.uint8)
        tint = img.copy()
        m = v.motion
        tint[m] = (0.4 * tint[m] + 0.6 * np.array([255, 0, 0])).astype(np.uint8)
        gap = np.full((img.shape[0], 4, 3), 255, np.uint8)
        rows.append(np.concatenate([img, gap, depth_colormap(v.depth), gap, tint], 1))
        rows.append(np.full((4, rows[-1].shape[1], 3), 255, np.uint8))
    return np.concatenate(rows[:-1], 0)
