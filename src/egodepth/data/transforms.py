"""Snippet augmentation with one set of random parameters for every frame of a snippet.

The warp of paper eq. (1) ties a target pixel to source pixels through K, the depth and
the pose, so any geometric change to the images must change those consistently:

- scale + crop: images zoomed by s in [1, 1.15] (SfMLearner) and cropped back to H x W;
  K through scale_intrinsics + crop_intrinsics; depth / motion with nearest neighbour.
- horizontal flip: u' = W - 1 - u, so cx' = W - 1 - cx; the 3-D scene is mirrored in x,
  so every camera-frame pose becomes F T F with F = diag(-1, 1, 1, 1).
- colour jitter: brightness, contrast, saturation, identical for all frames so the
  photometric loss still compares like with like.
- extra yaw (`rotate_sources`): each source re-rendered as if its camera had turned by an
  angle about its own centre. A pure rotation is a homography K R K^-1 whatever the depth,
  so the new view is exact except for a strip of delta * fx pixels at one side, which has
  no pixels to come from and repeats the border column; its pose becomes R T.

All functions take and return torch tensors; images are float32 in [0, 1].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from egodepth.geometry import crop_intrinsics, rotate_views, scale_intrinsics

MAX_SCALE = 1.15  # SfMLearner's random zoom range [1, 1.15]
JITTER = 0.2  # factors drawn in [1 - JITTER, 1 + JITTER]
_FLIP = torch.diag(torch.tensor([-1.0, 1.0, 1.0, 1.0]))


@dataclass
class AugmentParams:
    """The random draw for one snippet. scale >= 1; (x0, y0) crop corner in the zoomed image;
    flip; brightness/contrast/saturation factors (1 = unchanged)."""

    scale: float = 1.0
    x0: int = 0
    y0: int = 0
    flip: bool = False
    brightness: float = 1.0
    contrast: float = 1.0
    saturation: float = 1.0


def sample_params(
    height: int,
    width: int,
    rng: np.random.Generator,
    *,
    scale_crop: bool = True,
    flip: bool = True,
    color_jitter: bool = True,
) -> AugmentParams:
    """Draw AugmentParams for an H x W snippet; a disabled augmentation keeps its identity."""
    p = AugmentParams()
    if scale_crop:
        p.scale = float(rng.uniform(1.0, MAX_SCALE))
        zh, zw = zoomed_size(height, width, p.scale)
        p.x0 = int(rng.integers(0, zw - width + 1))
        p.y0 = int(rng.integers(0, zh - height + 1))
    if flip:
        p.flip = bool(rng.random() < 0.5)
    if color_jitter:
        p.brightness, p.contrast, p.saturation = (
            float(v) for v in rng.uniform(1 - JITTER, 1 + JITTER, size=3)
        )
    return p


def zoomed_size(height: int, width: int, scale: float) -> tuple[int, int]:
    """(h, w) of an H x W image zoomed by scale (rounded, never smaller than H x W)."""
    return max(height, int(round(height * scale))), max(width, int(round(width * scale)))


def resize(
    images: Tensor, K: Tensor, size: tuple[int, int], *, nearest: tuple[Tensor | None, ...] = ()
) -> tuple[Tensor, Tensor, tuple[Tensor | None, ...]]:
    """Resize images [N,C,H,W] (bilinear) and maps in `nearest` ([C,H,W], nearest) to (h, w).

    K: [3,3] -> scaled by (w / W, h / H). align_corners=False matches the pixel-centre
    convention of scale_intrinsics.
    """
    h, w = size
    H, W = images.shape[-2:]
    if (h, w) == (H, W):
        return images, K, nearest
    images = F.interpolate(images, size=(h, w), mode="bilinear", align_corners=False)
    K = scale_intrinsics(K, w / W, h / H)
    maps = tuple(
        None if m is None else F.interpolate(m[None], size=(h, w), mode="nearest-exact")[0]
        for m in nearest
    )
    return images, K, maps


def scale_crop(
    images: Tensor,
    K: Tensor,
    scale: float,
    x0: int,
    y0: int,
    *,
    depth: Tensor | None = None,
    motion: Tensor | None = None,
) -> tuple[Tensor, Tensor, Tensor | None, Tensor | None]:
    """Zoom by `scale` and crop the H x W window at (x0, y0).

    images: [N,3,H,W], K: [3,3], depth / motion: [1,H,W] (nearest neighbour).
    Returns (images, K, depth, motion) of the same shapes.
    """
    H, W = images.shape[-2:]
    zh, zw = zoomed_size(H, W, scale)
    if not (0 <= x0 <= zw - W and 0 <= y0 <= zh - H):
        raise ValueError(f"x0, y0: crop ({x0}, {y0}) outside the zoomed {zw}x{zh} image")
    images, K, (depth, motion) = resize(images, K, (zh, zw), nearest=(depth, motion))
    K = crop_intrinsics(K, x0, y0)

    def crop(t: Tensor | None) -> Tensor | None:
        return None if t is None else t[..., y0 : y0 + H, x0 : x0 + W].contiguous()

    return crop(images), K, crop(depth), crop(motion)


def hflip(
    images: Tensor,
    K: Tensor,
    *,
    depth: Tensor | None = None,
    motion: Tensor | None = None,
    poses: Tensor | None = None,
) -> tuple[Tensor, Tensor, Tensor | None, Tensor | None, Tensor | None]:
    """Mirror left-right. images [N,3,H,W], K [3,3], depth/motion [1,H,W], poses [...,4,4].

    cx' = W - 1 - cx (pixel centres at integers); camera-frame poses T' = F T F,
    F = diag(-1, 1, 1, 1), since mirroring the images mirrors the scene in camera x.
    """
    W = images.shape[-1]
    K = K.clone()
    K[0, 2] = W - 1 - K[0, 2]

    def flip(t: Tensor | None) -> Tensor | None:
        return None if t is None else torch.flip(t, dims=[-1])

    if poses is not None:
        Fm = _FLIP.to(poses)
        poses = Fm @ poses @ Fm
    return flip(images), K, flip(depth), flip(motion), poses


def yaw_matrix(angle: float) -> Tensor:
    """[4,4] camera turning by `angle` radians about its y axis (down in KITTI's frame)."""
    c, s = float(np.cos(angle)), float(np.sin(angle))
    return torch.tensor([[c, 0.0, s, 0.0], [0.0, 1.0, 0.0, 0.0], [-s, 0.0, c, 0.0],
                         [0.0, 0.0, 0.0, 1.0]])


def rotate_sources(
    images: Tensor, K: Tensor, angles: list[float], *, poses: Tensor | None = None
) -> tuple[Tensor, Tensor | None]:
    """Turn the camera of source s (images[1 + s]) by angles[s] radians of yaw.

    images [1+S,3,H,W] (target first, left as it is), K [3,3], poses [S,4,4] T_src_from_tgt.
    Returns (images, poses) with poses[s] <- T_new_from_old poses[s].
    """
    images = images.clone()
    poses = None if poses is None else poses.clone()
    for s, angle in enumerate(angles):
        if angle == 0.0:
            continue
        R = yaw_matrix(angle).to(images)
        images[1 + s] = rotate_views(images[1 + s][None], R[None, :3, :3], K[None].to(images))[0]
        if poses is not None:
            poses[s] = R.to(poses) @ poses[s]
    return images, poses


def color_jitter(images: Tensor, brightness: float, contrast: float, saturation: float) -> Tensor:
    """Brightness, contrast, saturation factors (1 = unchanged) on images [N,3,H,W] in [0,1].

    Each frame's contrast pivots on its own mean grey level, as torchvision's does.
    """
    weights = torch.tensor([0.299, 0.587, 0.114], dtype=images.dtype, device=images.device)
    # brightness then contrast in one pass: (b x - b m) c + b m = (b c) x + b m (1 - c)
    grey_mean = torch.einsum("...chw,c->...", images, weights) / images[0, 0].numel()
    offset = (brightness * (1.0 - contrast)) * grey_mean
    out = images * (brightness * contrast) + offset[..., None, None, None]
    grey = torch.einsum("...chw,c->...hw", out, weights).unsqueeze(-3)
    out.mul_(saturation).add_(grey, alpha=1.0 - saturation)
    return out.clamp_(0.0, 1.0)


# a mover's sides as fractions of the image's, and its top speed in image widths a frame
# (0.05: 10 px at 208 wide, as a car passing a few metres away at 208x64)
MOVER_SIZE = (0.15, 0.4)
MOVER_SPEED = 0.05


def apply(
    params: AugmentParams,
    images: Tensor,
    K: Tensor,
    *,
    depth: Tensor | None = None,
    motion: Tensor | None = None,
    poses: Tensor | None = None,
) -> tuple[Tensor, Tensor, Tensor | None, Tensor | None, Tensor | None]:
    """Apply one draw to a snippet: images [N,3,H,W] (all frames), K [3,3], target depth /
    motion [1,H,W], relative poses [S,4,4]. Returns (images, K, depth, motion, poses)."""
    if params.scale != 1.0 or params.x0 or params.y0:
        images, K, depth, motion = scale_crop(
            images, K, params.scale, params.x0, params.y0, depth=depth, motion=motion
        )
    if params.flip:
        images, K, depth, motion, poses = hflip(
            images, K, depth=depth, motion=motion, poses=poses
        )
    if (params.brightness, params.contrast, params.saturation) != (1.0, 1.0, 1.0):
        images = color_jitter(images, params.brightness, params.contrast, params.saturation)
    return images, K, depth, motion, poses
