"""Single-view depth on the KITTI Eigen split (paper Table 1), by the published protocol.

The protocol is SfMLearner's `kitti_eval/eval_depth.py` + `depth_evaluation_utils.py`,
which monodepth2 reproduces (`export_gt_depth.py`, `evaluate_depth.py`), number for number:

1. Ground truth from the velodyne scan (`velodyne_depth_map`): points with velodyne x >= 0
   (the published code's filter; "in front of the scanner"), projected with
   P_rect_02 @ R_rect_00 @ [R|T]_velo->cam; pixel = round(u) - 1, round(v) - 1 with NumPy
   rounding (half to even; the -1 is the MATLAB devkit's 1-based index carried over);
   kept if 0 <= col < W and 0 <= row < H; where several points hit a pixel the smallest
   depth wins; negative depths become 0 (= no GT). The depth value is the velodyne x
   coordinate ("velo-x", SfMLearner `vel_depth=True` and monodepth2, the default) or the
   projected camera z ("proj-z", SfmLearner-Pytorch); they differ by about 0.27 m, the
   velodyne-to-camera offset. W, H come from the image itself (375x1242 etc.).
2. The predicted depth is resized to the GT size bilinearly (cv2.INTER_LINEAR semantics,
   see `resize_bilinear`).
3. Garg crop (`garg_crop`) and 1e-3 < gt < max_depth.
4. Per-image median scaling: pred *= median(gt) / median(pred) over the valid pixels
   (monocular depth has no scale), then pred is clipped to [1e-3, max_depth]. Or, with
   scaling="camera-height" (not the published protocol, and no ground truth used), pred *=
   camera height / the distance of the road plane fitted in pred's lower band through
   P_rect_02's K (`evaluation.scale`): metric depth, scored beside the median-scaled
   figures, with each image's scale error (the ratio over the median-scaling ratio, - 1).
5. AbsRel, SqRel, RMSE, RMSE log (natural log), delta < 1.25, 1.25^2, 1.25^3 per image,
   averaged over images (`compute_depth_metrics`).
"""

from __future__ import annotations

import hashlib
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from egodepth.errors import InputError
from egodepth.evaluation.gt_cache import _read_cached_gt, _write_cached_gt, gt_cache_key

MIN_DEPTH = 1e-3
# The hole detector of the moving and pace splits: the fraction of pixels predicted beyond
# this many times their true depth after scaling (a car moving with the camera that the
# photometric loss explains as infinitely far; see egodepth.synth.pace).
HOLE_FACTOR = 2.0
METRIC_NAMES = ("abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3")
GT_MODES = ("velo-x", "proj-z")
# Garg et al. (ECCV 2016) crop as fractions of the image size (SfMLearner's eval_depth.py).
GARG_CROP = (0.40810811, 0.99189189, 0.03594771, 0.96405229)


def compute_depth_metrics(gt: np.ndarray, pred: np.ndarray) -> dict[str, float]:
    """The 7 standard metrics on valid pixels. gt, pred: [M] positive depths (metres).

    Exactly SfMLearner's `compute_errors`: thresh = max(gt/pred, pred/gt); a_k =
    mean(thresh < 1.25^k); rmse = sqrt(mean((gt-pred)^2)); rmse_log with natural logs;
    abs_rel = mean(|gt-pred|/gt); sq_rel = mean((gt-pred)^2/gt).
    """
    gt = np.asarray(gt, dtype=np.float64)
    pred = np.asarray(pred, dtype=np.float64)
    if gt.ndim != 1 or gt.shape != pred.shape:
        raise ValueError(f"gt, pred: expected two [M] arrays, got {gt.shape} and {pred.shape}")
    if gt.size == 0:
        raise ValueError("gt: no valid pixels")
    if (gt <= 0).any() or (pred <= 0).any():
        raise ValueError("gt, pred: expected positive depths")
    thresh = np.maximum(gt / pred, pred / gt)
    diff = gt - pred
    return {
        "abs_rel": float(np.mean(np.abs(diff) / gt)),
        "sq_rel": float(np.mean(diff**2 / gt)),
        "rmse": float(np.sqrt(np.mean(diff**2))),
        "rmse_log": float(np.sqrt(np.mean((np.log(gt) - np.log(pred)) ** 2))),
        "a1": float(np.mean(thresh < 1.25)),
        "a2": float(np.mean(thresh < 1.25**2)),
        "a3": float(np.mean(thresh < 1.25**3)),
    }


def garg_crop(height: int, width: int) -> tuple[int, int, int, int]:
    """(row0, row1, col0, col1) of the Garg crop; each fraction * size truncated to int.

    For 375x1242 this is (153, 371, 44, 1197), as published.
    """
    if height <= 0 or width <= 0:
        raise ValueError(f"height, width: expected positive sizes, got {width}x{height} "
                         "(WIDTHxHEIGHT)")
    f = GARG_CROP
    # SfMLearner: np.array([...]).astype(np.int32), i.e. truncation of float64 products.
    c = np.array([f[0] * height, f[1] * height, f[2] * width, f[3] * width]).astype(np.int32)
    return int(c[0]), int(c[1]), int(c[2]), int(c[3])


def eval_mask(gt: np.ndarray, max_depth: float = 80.0, crop: bool = True) -> np.ndarray:
    """gt: [H,W] depth (0 = none) -> bool [H,W]: MIN_DEPTH < gt < max_depth within the crop."""
    gt = np.asarray(gt)
    if gt.ndim != 2:
        raise ValueError(f"gt: expected [H,W], got {list(gt.shape)}")
    mask = (gt > MIN_DEPTH) & (gt < max_depth)
    if crop:
        r0, r1, c0, c1 = garg_crop(*gt.shape)
        crop_mask = np.zeros_like(mask)
        crop_mask[r0:r1, c0:c1] = True
        mask &= crop_mask
    return mask


def resize_bilinear(x: np.ndarray, height: int, width: int) -> np.ndarray:
    """x: [h,w] -> [height,width] as cv2.resize(x, (width, height), INTER_LINEAR).

    Both cv2 and torch's interpolate(mode="bilinear", align_corners=False, antialias=False)
    sample at src = (dst + 0.5) * (in / out) - 0.5 with the source clamped to the border,
    so torch (in float64) reproduces cv2 without depending on OpenCV.
    """
    import torch
    import torch.nn.functional as F

    x = np.asarray(x)
    if x.ndim != 2:
        raise ValueError(f"x: expected [h,w], got {list(x.shape)}")
    if x.shape == (height, width):
        return x.astype(np.float64)
    t = torch.from_numpy(np.ascontiguousarray(x, dtype=np.float64))[None, None]
    out = F.interpolate(t, size=(height, width), mode="bilinear", align_corners=False)
    return out[0, 0].numpy()


SCALINGS = ("median", "none", "camera-height")


def scale_and_clip(
    gt: np.ndarray, pred: np.ndarray, mask: np.ndarray, max_depth: float, scaling: str,
    ratio: float | None = None,
) -> tuple[np.ndarray, np.ndarray, float]:
    """Valid-pixel (gt [M], pred [M], ratio) after scaling and clipping.

    gt, pred: [H,W]; mask: bool [H,W]. scaling: "median" (ratio = median(gt)/median(pred)
    on the valid pixels), "none" (ratio 1) or "camera-height" (the given `ratio`, from the
    road plane: `evaluation.scale.camera_height_scale`).
    """
    if scaling not in SCALINGS:
        raise ValueError(f"scaling: expected one of {SCALINGS}, got {scaling!r}")
    if scaling == "camera-height" and ratio is None:
        raise ValueError("scaling='camera-height': needs the ratio")
    g = np.asarray(gt, dtype=np.float64)[mask]
    p = np.asarray(pred, dtype=np.float64)[mask]
    if g.size == 0:
        raise ValueError("mask: no valid ground-truth pixels")
    if scaling != "camera-height":
        ratio = float(np.median(g) / np.median(p)) if scaling == "median" else 1.0
    p = np.clip(p * ratio, MIN_DEPTH, max_depth)
    return g, p, ratio


@dataclass
class ImageDepthResult:
    """Metrics of one image plus what produced them."""

    metrics: dict[str, float]
    ratio: float  # the scale applied to the prediction (1 with scaling=none)
    n_valid: int  # number of evaluated pixels


def evaluate_depth_image(
    gt: np.ndarray,
    pred: np.ndarray,
    max_depth: float = 80.0,
    scaling: str = "median",
    crop: bool = True,
    ratio: float | None = None,
) -> ImageDepthResult:
    """One image by the protocol. gt: [H,W] metres (0 = none); pred: [h,w] depth, any size
    (resized bilinearly to [H,W] first); ratio: the scale of scaling="camera-height"."""
    gt = np.asarray(gt, dtype=np.float64)
    if gt.ndim != 2:
        raise ValueError(f"gt: expected [H,W], got {list(gt.shape)}")
    pred = resize_bilinear(pred, *gt.shape)
    mask = eval_mask(gt, max_depth, crop)
    g, p, ratio = scale_and_clip(gt, pred, mask, max_depth, scaling, ratio)
    return ImageDepthResult(compute_depth_metrics(g, p), ratio, int(g.size))


def mean_metrics(per_image: list[dict[str, float]]) -> dict[str, float]:
    """Average each metric over images (the protocol averages per-image metrics)."""
    if not per_image:
        return {}
    return {k: float(np.mean([m[k] for m in per_image])) for k in per_image[0]}


def velodyne_depth_map(
    velo: np.ndarray,
    P_velo_to_img: np.ndarray,
    shape: tuple[int, int],
    mode: str = "velo-x",
) -> np.ndarray:
    """Sparse GT depth [H,W] (float32, 0 = none) from a scan, as SfMLearner's generate_depth_map.

    velo: [N,3] or [N,4] velodyne points (x forward, reflectance ignored);
    P_velo_to_img: [3,4] = P_rect_02 @ R_rect_00 @ T_cam0_from_velo[:, :]; shape: (H, W).
    """
    if mode not in GT_MODES:
        raise ValueError(f"mode: expected one of {GT_MODES}, got {mode!r}")
    velo = np.asarray(velo, dtype=np.float64)
    if velo.ndim != 2 or velo.shape[1] not in (3, 4):
        raise ValueError(f"velo: expected [N,3] or [N,4], got {list(velo.shape)}")
    P = np.asarray(P_velo_to_img, dtype=np.float64)
    if P.shape != (3, 4):
        raise ValueError(f"P_velo_to_img: expected [3,4], got {list(P.shape)}")
    H, W = int(shape[0]), int(shape[1])
    velo = velo[velo[:, 0] >= 0]
    pts = np.concatenate([velo[:, :3], np.ones((len(velo), 1))], axis=1)
    im = pts @ P.T
    with np.errstate(divide="ignore", invalid="ignore"):
        u = im[:, 0] / im[:, 2]
        v = im[:, 1] / im[:, 2]
    z = velo[:, 0] if mode == "velo-x" else im[:, 2]
    col = np.round(u) - 1
    row = np.round(v) - 1
    ok = np.isfinite(col) & np.isfinite(row) & (col >= 0) & (row >= 0) & (col < W) & (row < H)
    col, row, z = col[ok].astype(np.int64), row[ok].astype(np.int64), z[ok]
    # Nearest wins: write in order of decreasing depth so the smallest is written last
    # (equivalent to SfMLearner's min over duplicates).
    order = np.argsort(-z, kind="stable")
    depth = np.zeros((H, W), dtype=np.float64)
    depth[row[order], col[order]] = z[order]
    depth[depth < 0] = 0
    return depth.astype(np.float32)


def velo_to_image_matrix(date_dir: str | Path, cam: int = 2) -> np.ndarray:
    """P_rect_0{cam} @ R_rect_00 @ T_cam0_from_velo, [3,4], from a KITTI raw date folder."""
    from egodepth.data.kitti_raw import read_raw_calib

    return read_raw_calib(date_dir).P_velo_to_image(cam)


@dataclass
class EigenFrame:
    """One test frame of the KITTI raw layout (camera 2)."""

    date: str
    drive: str  # e.g. 2011_09_26_drive_0002_sync
    frame: int

    @property
    def key(self) -> str:
        return f"{self.drive}/{self.frame:010d}"

    def image_path(self, root: Path) -> Path:
        return root / self.date / self.drive / "image_02" / "data" / f"{self.frame:010d}.png"

    def velo_path(self, root: Path) -> Path:
        return (
            root / self.date / self.drive / "velodyne_points" / "data" / f"{self.frame:010d}.bin"
        )

    def gt_dir(self, root: Path) -> Path:
        return root / self.date / self.drive / "egodepth_gt"


def parse_file_list(lines: list[str], source: str = "file list") -> list[EigenFrame]:
    """Eigen-split lines in SfMLearner's form (`DATE/DRIVE/image_02/data/FRAME.png`) or
    monodepth2's (`DATE/DRIVE FRAME l`) -> frames."""
    frames = []
    for n, line in enumerate(lines, 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        try:
            if " " in line:  # monodepth2: "2011_09_26/2011_09_26_drive_0002_sync 69 l"
                folder, frame_s, *_ = line.split()
                date, drive = folder.split("/")[:2]
                frame = int(frame_s)
            else:
                parts = line.split("/")
                date, drive, frame = parts[0], parts[1], int(Path(parts[-1]).stem)
        except (ValueError, IndexError):
            raise InputError(
                f"{source}:{n}: expected 'DATE/DRIVE/image_02/data/FRAME.png' or "
                f"'DATE/DRIVE FRAME l', got {line[:60]!r}"
            ) from None
        frames.append(EigenFrame(date, drive, frame))
    return frames


def load_file_list(path: str | Path | None = None) -> list[EigenFrame]:
    """The given list, or the Eigen test split shipped as egodepth.splits/test_files_eigen.txt."""
    if path is None:
        from importlib import resources

        try:
            text = resources.files("egodepth.splits").joinpath("test_files_eigen.txt").read_text()
        except (ModuleNotFoundError, FileNotFoundError):
            raise InputError(
                "egodepth.splits/test_files_eigen.txt: the Eigen test list is not installed; "
                "pass --files LIST"
            ) from None
        return parse_file_list(text.splitlines(), "test_files_eigen.txt")
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: file list not found")
    from egodepth.textfile import read_text

    text = read_text(path, "an Eigen-format file list (date/drive_sync frame l|r per line)")
    return parse_file_list(text.splitlines(), str(path))


def image_size(path: Path) -> tuple[int, int]:
    """(H, W) of an image file, read from its header."""
    from PIL import Image

    if not path.is_file():
        raise InputError(f"{path}: image not found")
    with Image.open(path) as im:
        w, h = im.size
    return h, w


def gt_depth_for_frame(
    root: str | Path, frame: EigenFrame, mode: str = "velo-x", cache_dir: str | Path | None = None
) -> np.ndarray:
    """Velodyne GT [H,W] for one frame; cached as a sparse npz keyed by `gt_cache_key`."""
    from egodepth.data.kitti_raw import read_velodyne

    root = Path(root)
    velo_path = frame.velo_path(root)
    if not velo_path.is_file():
        raise InputError(f"{velo_path}: velodyne scan not found")
    shape = image_size(frame.image_path(root))
    P = velo_to_image_matrix(root / frame.date)
    cache_file = key = None
    if cache_dir is not None:
        key = gt_cache_key(velo_path, P, shape, mode)
        # one entry per scan and mode: a changed input overwrites it instead of piling up
        name = hashlib.sha1(str(velo_path.resolve()).encode()).hexdigest()[:16]
        cache_file = Path(cache_dir) / f"{frame.drive}_{frame.frame:010d}_{mode}_{name}.npz"
        depth = _read_cached_gt(cache_file, key, shape)
        if depth is not None:
            return depth
    depth = velodyne_depth_map(read_velodyne(velo_path), P, shape, mode)
    if cache_file is not None:
        _write_cached_gt(cache_file, key, depth)
    return depth


def read_dense_gt(root: str | Path, frame: EigenFrame) -> tuple[np.ndarray, np.ndarray] | None:
    """Synthetic worlds: (dense depth [H,W] metres, moving mask bool [H,W]) or None."""
    from PIL import Image

    d = frame.gt_dir(Path(root))
    dp = d / "depth_02" / f"{frame.frame:010d}.npy"
    mp = d / "motion_02" / f"{frame.frame:010d}.png"
    if not dp.is_file():
        return None
    depth = np.load(dp).astype(np.float64)
    if mp.is_file():
        moving = np.asarray(Image.open(mp)) > 127
        if moving.ndim == 3:
            moving = moving[..., 0]
    else:
        moving = np.zeros(depth.shape, dtype=bool)
    return depth, moving


def read_pace_mask(root: str | Path, frame: EigenFrame) -> np.ndarray | None:
    """Synthetic worlds with pace masks: bool [H,W], the pixels of vehicles moving with the
    camera (egodepth_gt/pace_02, egodepth.synth.pace); None where the world has none."""
    from PIL import Image

    mp = frame.gt_dir(Path(root)) / "pace_02" / f"{frame.frame:010d}.png"
    if not mp.is_file():
        return None
    pace = np.asarray(Image.open(mp)) > 127
    return pace[..., 0] if pace.ndim == 3 else pace


@dataclass
class DepthEvaluation:
    """The Eigen-split result: mean metrics plus one row per frame."""

    protocol: dict
    mean: dict[str, float]
    per_frame: list[dict] = field(default_factory=list)
    # all / static / moving, and pace where the world has pace masks
    dense: dict[str, dict[str, float]] = field(default_factory=dict)
    # scaling="camera-height": the same frames median-scaled, and the scale's error
    median_scaled: dict[str, float] = field(default_factory=dict)
    scale: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return asdict(self)


def evaluate_dense(
    depth: np.ndarray, moving: np.ndarray, pred: np.ndarray, max_depth: float, scaling: str,
    pace: np.ndarray | None = None, ratio: float | None = None,
) -> dict[str, dict[str, float]]:
    """Dense-GT metrics of one image, split into all / static / moving pixels, and pace
    pixels (vehicles moving with the camera, a part of the moving ones) where given.

    depth: [H,W] (0 = none); moving, pace: bool [H,W]; pred: [h,w]. Same crop, mask, median
    scaling (ratio from all valid pixels) and clip as the velodyne protocol. The moving and
    pace splits add beyond_2x: the fraction of their pixels predicted beyond HOLE_FACTOR
    times the true depth (after scaling and the clip at max_depth).
    """
    pred = resize_bilinear(pred, *depth.shape)
    mask = eval_mask(depth, max_depth, crop=True)
    _, _, ratio = scale_and_clip(depth, pred, mask, max_depth, scaling, ratio)
    p_all = np.clip(pred * ratio, MIN_DEPTH, max_depth)
    splits = [("all", mask), ("static", mask & ~moving), ("moving", mask & moving)]
    if pace is not None:
        splits.append(("pace", mask & pace))
    out = {}
    for name, m in splits:
        if m.any():
            out[name] = compute_depth_metrics(depth[m], p_all[m])
            if name in ("moving", "pace"):
                out[name]["beyond_2x"] = float(np.mean(p_all[m] > HOLE_FACTOR * depth[m]))
    return out


def camera_02(root: Path, frame: EigenFrame, shape: tuple[int, int]) -> np.ndarray:
    """K [3,3] of rectified camera 02 (P_rect_02) at an image of shape (H, W)."""
    from egodepth.data.kitti_raw import check_principal_point, read_raw_calib
    from egodepth.geometry import scale_intrinsics

    calib = read_raw_calib(root / frame.date)
    K = calib.K(2)
    w0, h0 = calib.S_rect_02
    check_principal_point(K, (w0, h0), root / frame.date / "calib_cam_to_cam.txt (P_rect_02)",
                          f"camera 02 (S_rect_02 {w0}x{h0})")
    if (h0, w0) != tuple(shape):
        import torch

        K = scale_intrinsics(torch.from_numpy(K), shape[1] / w0, shape[0] / h0).numpy()
    return K


def evaluate_eigen(
    root: str | Path,
    frames: list[EigenFrame],
    predictions,
    *,
    gt_mode: str = "velo-x",
    max_depth: float = 80.0,
    scaling: str = "median",
    cache_dir: str | Path | None = None,
    progress: bool = True,
    source: str = "predictions",
    camera_height: float | None = None,
) -> DepthEvaluation:
    """Score predicted depths on KITTI raw frames by the protocol in the module docstring.

    predictions: a sequence (array [N,h,w] or iterable) of depth maps in the order of
    `frames`; `source` names them in errors (the --predictions file, say). Synthetic worlds
    (egodepth_gt/ present) add dense and static/moving metrics, and the pace split where
    they have pace masks (egodepth_gt/pace_02). scaling="camera-height" needs
    `camera_height` (metres); a frame whose road plane is not found is scored with the
    median of the other frames' scales.
    """
    from tqdm import tqdm

    from egodepth.evaluation.scale import camera_height_scale, sequence_scale
    from egodepth.progress import cleared_on_error

    if gt_mode not in GT_MODES:
        raise ValueError(f"gt_mode: expected one of {GT_MODES}, got {gt_mode!r}")
    if max_depth <= MIN_DEPTH:
        raise ValueError(f"max_depth: expected > {MIN_DEPTH}, got {max_depth}")
    if scaling not in SCALINGS:
        raise ValueError(f"scaling: expected one of {SCALINGS}, got {scaling!r}")
    by_height = scaling == "camera-height"
    if by_height and not (camera_height is not None and camera_height > 0):
        raise ValueError(f"scaling='camera-height': needs camera_height > 0, got {camera_height}")
    if hasattr(predictions, "__len__") and len(predictions) != len(frames):
        raise InputError(f"{source}: expected {len(frames)} depth maps, got {len(predictions)}")
    root = Path(root)
    rows: dict[int, dict] = {}
    per_metrics, median_metrics = [], []
    dense_acc: dict[str, list[dict[str, float]]] = {
        "all": [], "static": [], "moving": [], "pace": []}
    ratios: list[float] = []  # camera-height scales of the frames with a road plane
    pending: list[tuple[int, EigenFrame, np.ndarray, np.ndarray]] = []  # no road plane

    def score(i: int, frame: EigenFrame, pred: np.ndarray, gt: np.ndarray,
              ratio: float | None, plane: bool) -> None:
        try:
            res = evaluate_depth_image(gt, pred, max_depth, scaling, ratio=ratio)
            med = evaluate_depth_image(gt, pred, max_depth, "median") if by_height else None
        except ValueError as exc:
            raise InputError(f"{frame.velo_path(root)}: {exc}") from None
        per_metrics.append(res.metrics)
        row = {"file": frame.key, "ratio": res.ratio, "n_valid": res.n_valid, **res.metrics}
        if med is not None:
            median_metrics.append(med.metrics)
            row.update(road_plane=plane, ratio_median=med.ratio,
                       scale_error=res.ratio / med.ratio - 1.0, abs_rel_median=med.metrics[
                           "abs_rel"])
        dense = read_dense_gt(root, frame)
        if dense is not None:
            pace = read_pace_mask(root, frame)
            for name, m in evaluate_dense(*dense, pred, max_depth, scaling, pace,
                                          ratio=res.ratio).items():
                dense_acc[name].append(m)
                row.update({f"dense_{name}_{k}": v for k, v in m.items()})
        rows[i] = row

    it = zip(frames, predictions, strict=False)
    n = 0
    # updated by hand: a bar iterated over is closed, and kept, by the loop's own unwinding
    bar = tqdm(total=len(frames), desc="eval-depth", disable=not progress)
    with cleared_on_error(bar):
        for frame, pred in it:
            n += 1
            pred = np.asarray(pred, dtype=np.float64)
            if pred.ndim == 3 and pred.shape[0] == 1:
                pred = pred[0]
            if pred.ndim != 2 or not np.all(np.isfinite(pred)) or (pred <= 0).any():
                raise InputError(
                    f"{source}[{n - 1}] ({frame.key}): expected a positive finite depth map [H,W]"
                )
            gt = gt_depth_for_frame(root, frame, gt_mode, cache_dir)
            ratio = None
            if by_height:
                K = camera_02(root, frame, gt.shape)
                ratio = camera_height_scale(resize_bilinear(pred, *gt.shape), K, camera_height)
                if ratio is None:  # scored at the end, with the other frames' median
                    pending.append((n - 1, frame, pred, gt))
                    bar.update()
                    continue
                ratios.append(ratio)
            score(n - 1, frame, pred, gt, ratio, True)
            bar.update()
    if n != len(frames):
        raise InputError(f"predictions: expected {len(frames)} depth maps, got {n}")
    if pending:
        fallback, _ = sequence_scale(ratios)
        if fallback is None:
            raise InputError(f"{source}: no road plane in the lower image band of any frame; "
                             "scaling by the camera height needs the road in view")
        for i, frame, pred, gt in pending:
            score(i, frame, pred, gt, fallback, False)
    per_frame = [rows[i] for i in sorted(rows)]
    protocol = {
        "name": "KITTI Eigen split (SfMLearner / monodepth2 protocol)",
        "gt_depth": gt_mode,
        "max_depth": max_depth,
        "min_depth": MIN_DEPTH,
        "scaling": scaling,
        "crop": "garg",
        "n_frames": len(frames),
    }
    scale: dict = {}
    if by_height:
        err = np.array([r["scale_error"] for r in per_frame])
        protocol["camera_height"] = camera_height
        protocol["scaling_rule"] = (
            "per image, camera height / the distance of the road plane fitted (RANSAC, then "
            "least squares) in the lower 40 % of the predicted depth through P_rect_02's K; "
            "no ground truth; a frame without a road plane takes the others' median")
        scale = {"road_plane_frames": len(ratios), "frames": len(per_frame),
                 "error_mean_abs": float(np.mean(np.abs(err))),
                 "error_median": float(np.median(err)),
                 "error_rms": float(np.sqrt(np.mean(err**2)))}
    dense = {k: mean_metrics(v) for k, v in dense_acc.items() if v}
    return DepthEvaluation(protocol, mean_metrics(per_metrics), per_frame, dense,
                           mean_metrics(median_metrics), scale)
