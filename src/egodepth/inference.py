"""Run a trained checkpoint on images, a folder or a video: depth, attention, trajectory.

`egodepth infer --checkpoint CKPT INPUT --out DIR` (library: `infer(...)`) writes, for
every frame NAME (the image's file stem; `000000`, `000001`, ... for video frames):

    DIR/
      depth_npy_scale_free/NAME.npy    depth, float32 [H,W], in network units (scale-free)
      depth_png16_scale_free/NAME.png  the same as 16-bit PNG: uint16 = round(depth * f),
                                       f in frames.json (a power of two, 512 for the
                                       presets' DispNet), 0 = no depth
        or, where a metric scale is known (--camera-height, --scale):
      depth_npy/NAME.npy               depth in metres
      depth_png16/NAME.png             KITTI's convention: uint16 = metres * 256
      depth_color/NAME.png   disparity (1 / depth) through the magma colormap, 8-bit RGB
      attention/NAME_aK.png  attention models only: alpha of gate K (0 = finest), 8-bit
                             gray, value = alpha * 255 (white = high alpha, as in the eval
                             figures); gates under 8 px on a side are not written
      trajectory_kitti.txt   sequences only: T_world_from_cam per frame, 12 floats a row
      trajectory_tum.txt     sequences only: "timestamp tx ty tz qx qy qz qw" per frame
      frames.json            the depth's unit, scale and PNG factor, the attention gates,
                             the camera, what the timestamps are; per frame: name, source
                             file, input size, timestamp

Every map is at one size: the network resolution (the checkpoint's `data.height` x
`data.width`, the size its predictions are best at), or with `full_resolution=True`
(`--full-res`) each input image's size, depth and attention both resized bilinearly.
Both the depth and the trajectory of a monocular network are known up to one scale factor
per model (paper Section III). `camera_height` (`--camera-height`, metres) recovers it:
the road plane is fitted in the lower image band of every frame's depth, through the
camera (`intrinsics`), and scale = camera height / the plane's distance, the median over
the frames (`evaluation.scale`); `depth_scale` (`--scale`) gives it by hand.

A folder (frames sorted by name, numbers compared as numbers) or a video is a sequence:
PoseNet runs on every snippet of `cfg.data.snippet_length` consecutive frames and the
relative poses between neighbours are chained into T_world_from_cam, with the first frame
at the origin. TUM timestamps are a folder's own times where KITTI keeps them (times.txt or
timestamps.txt in the folder or beside it), a video's frame times, else frame indices;
frames.json says which. A sequence's frames, and frames seen through one camera
(`intrinsics`), must have one size.

Video: animated GIFs are read with Pillow; other formats (mp4, avi, ...) need the optional
`imageio[ffmpeg]` dependency (`pip install "egodepth[video]"`).

Reading the inputs is `inference_inputs`, the PNG and trajectory writers `inference_outputs`.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from egodepth.errors import InputError
from egodepth.errors import exception_detail as _detail
from egodepth.inference_inputs import (
    IMAGE_EXTENSIONS,
    VIDEO_EXTENSIONS,
    Frame,
    FrameSource,
    _batched,
    load_image,
    open_inputs,
)
from egodepth.inference_outputs import PNG16_SCALE, _write_trajectory, read_png16, write_png16

# what other modules import from here, some of it from the modules this one is split into
__all__ = [
    "IMAGE_EXTENSIONS",
    "PNG16_SCALE",
    "VIDEO_EXTENSIONS",
    "Frame",
    "FrameSource",
    "InferResult",
    "camera_matrix",
    "chain_snippet_poses",
    "infer",
    "load_image",
    "load_networks",
    "network_camera",
    "open_inputs",
    "predict",
    "predict_depth",
    "predict_snippet_poses",
    "read_png16",
    "resolve_device",
    "write_png16",
]


@dataclass
class InferResult:
    """What `infer` wrote. Lists are per frame, in input order; absent outputs are empty."""

    out_dir: Path
    names: list[str] = field(default_factory=list)
    depth_png16: list[Path] = field(default_factory=list)
    depth_npy: list[Path] = field(default_factory=list)
    depth_color: list[Path] = field(default_factory=list)
    attention: list[list[Path]] = field(default_factory=list)  # [frame][gate]
    trajectory_kitti: Path | None = None
    trajectory_tum: Path | None = None
    poses: np.ndarray | None = None  # [N,4,4] float64 T_world_from_cam, depth_scale applied
    timestamps: np.ndarray | None = None  # [N] float64
    pose_passes: int = 1  # PoseNet's readings a snippet (the checkpoint's with intrinsics)
    model_pose_passes: int = 1  # the checkpoint's model.pose_passes
    depth_scale: float = 1.0  # metres per network unit where depth_unit is "metre"
    depth_unit: str = "scale-free"  # or "metre" (--scale or --camera-height)
    attention_gates: list[int] = field(default_factory=list)  # the gates written, finest 0
    warnings: list[str] = field(default_factory=list)


def resolve_device(device: str | torch.device | None) -> torch.device:
    """'auto' / None -> cuda when available, else cpu; anything else as torch.device."""
    if device is None or str(device) == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        dev = torch.device(device)
    except RuntimeError:
        raise InputError(f"--device {device!r}: expected auto, cpu, cuda or cuda:N") from None
    if dev.type not in ("cpu", "cuda"):
        raise InputError(f"--device {device}: expected auto, cpu, cuda or cuda:N")
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            raise InputError(f"--device {device}: CUDA is not available on this machine "
                             f"(torch {torch.__version__})")
        if dev.index is not None and dev.index >= torch.cuda.device_count():
            raise InputError(f"--device {device}: this machine has "
                             f"{torch.cuda.device_count()} CUDA device(s)")
    return dev


def load_networks(checkpoint: str | Path, device: str | torch.device = "cpu"):
    """(disp_net, pose_net, cfg) from a checkpoint, in eval mode on `device`.

    What eval-depth, eval-pose, infer and export load. A file that passes
    `torch.load(weights_only=True)` can still be the wrong data: a config outside the
    schema, no 'disp_net', weights of another width, NaN weights (which gave all-NaN depth
    maps with exit 0). Each is an InputError naming the checkpoint.
    """
    from egodepth.checkpoint import load_checkpoint
    from egodepth.models import build_disp_net, build_pose_net

    payload = load_checkpoint(checkpoint)
    where = f"checkpoint {checkpoint}"
    cfg = _checkpoint_config(payload["config"], where)
    disp_net = _load_network(payload, "disp_net", build_disp_net, cfg, where)
    pose_net = _load_network(payload, "pose_net", build_pose_net, cfg, where)
    return disp_net.to(device).eval(), pose_net.to(device).eval(), cfg


def _load_network(payload: dict, name: str, build, cfg, where: str) -> torch.nn.Module:
    """build(cfg) with payload[name] loaded into it; InputError for anything that does not fit."""
    state = payload.get(name)
    if not isinstance(state, dict) or not all(isinstance(v, Tensor) for v in state.values()):
        raise InputError(f"{where}: expected a {name!r} state dict of tensors")
    bad = [k for k, v in state.items() if v.is_floating_point() and not v.isfinite().all()]
    if bad:
        raise InputError(f"{where}: non-finite weights ({name}.{bad[0]})")
    try:
        net = build(cfg)
    except (ValueError, ZeroDivisionError) as exc:  # constructors check their arguments
        raise InputError(f"{where}: its config builds no {name} ({_detail(exc)})") from None
    try:
        net.load_state_dict(state)
    except RuntimeError as exc:  # missing / unexpected keys, size mismatch
        raise InputError(f"{where}: {name} weights do not fit its config ({_detail(exc)})") \
            from None
    return net


def _checkpoint_config(raw, where: str):
    """The checkpoint's Config, checked as far as running the networks needs it."""
    from omegaconf.errors import OmegaConfBaseException

    from egodepth.config import config_from_dict

    if not isinstance(raw, dict):
        raise InputError(f"{where}: expected a config dict, got {type(raw).__name__}")
    try:
        cfg = config_from_dict(raw)
    except InputError as exc:
        raise InputError(f"{where}: {exc}") from None
    except (OmegaConfBaseException, ValueError, TypeError) as exc:
        raise InputError(f"{where}: config does not fit the schema ({_detail(exc)})") from None
    for key in ("height", "width"):
        value = getattr(cfg.data, key)
        if value < 1:
            raise InputError(f"{where}: data.{key}={value}, expected >= 1")
    return cfg


def _check_images(images: Tensor, name: str = "images") -> None:
    if not isinstance(images, Tensor) or images.dim() != 4 or images.shape[1] != 3:
        shape = list(images.shape) if isinstance(images, Tensor) else type(images).__name__
        raise ValueError(f"{name}: expected [B,3,H,W], got {shape}")
    if not images.is_floating_point():
        raise ValueError(f"{name}: expected float RGB in [0,1], got dtype {images.dtype}")
    # Catches the classic uint8-range-in-a-float-tensor mistake (SfmLearner-Pytorch #134).
    if images.numel() and (images.min() < -1e-3 or images.max() > 1 + 1e-3):
        raise ValueError(
            f"{name}: expected values in [0,1], got [{images.min():.3g}, {images.max():.3g}]"
        )


@torch.inference_mode()
def predict(disp_net: torch.nn.Module, images: Tensor) -> tuple[Tensor, list[Tensor]]:
    """(depth [B,1,H,W], attention maps finest first, each [B,1,h_k,w_k]) for images.

    images: [B,3,H,W] float RGB in [0,1]. depth = 1 / disp of the finest scale; the coarser
    scales only serve the multi-scale training loss.
    """
    _check_images(images)
    out = disp_net(images)
    depth = 1.0 / out.disps[0].float()
    return depth, [a.float() for a in out.attention]


def predict_depth(disp_net: torch.nn.Module, images: Tensor) -> Tensor:
    """depth [B,1,H,W] (network units, up to scale) for images [B,3,H,W] in [0,1]."""
    return predict(disp_net, images)[0]


@torch.inference_mode()
def predict_snippet_poses(
    pose_net: torch.nn.Module, snippets: Tensor, rotation: str, *, passes: int = 1,
    K: Tensor | None = None,
) -> Tensor:
    """T_src_from_tgt [B,L-1,4,4] for snippets [B,L,3,H,W] of L consecutive frames.

    The target is the middle frame (index L // 2); the sources are the others in temporal
    order, as in training (SfMLearner's snippet layout). passes > 1 reads PoseNet again on
    the sources turned back by the rotation so far (model.pose_passes), which needs K [3,3],
    the camera at the snippets' size; the translations stay the first reading's.
    """
    from egodepth.evaluation.derotate import derotated_poses
    from egodepth.geometry import pose_vec_to_mat

    if not isinstance(snippets, Tensor) or snippets.dim() != 5 or snippets.shape[2] != 3:
        shape = list(snippets.shape) if isinstance(snippets, Tensor) else type(snippets).__name__
        raise ValueError(f"snippets: expected [B,L,3,H,W], got {shape}")
    c = snippets.shape[1] // 2
    tgt = snippets[:, c]
    srcs = torch.cat([snippets[:, :c], snippets[:, c + 1 :]], 1)
    vec = pose_net(tgt, srcs, with_masks=False).pose_vec.float()
    if passes > 1:
        if K is None:
            raise ValueError(f"passes={passes}: needs K, the camera at the snippets' size")
        Kb = K.to(tgt).expand(len(tgt), 3, 3)
        vec = derotated_poses(pose_net, tgt, srcs, Kb, vec, passes=passes)
    return pose_vec_to_mat(vec, rotation)


def _metric_poses(poses: np.ndarray, scale: float, ratios: list[float | None] | None,
                  mean_depth: list[float], normalized: bool, length: int) -> np.ndarray:
    """The chained trajectory [N,4,4] in the depth's unit. Trained with loss.normalize_depth
    the warp uses depth / its mean, so a translation is in units of its target frame's mean
    depth: each pair's translation is scaled by that frame's mean depth times its own
    camera-height ratio (the run's median where the frame has no road plane) or `scale`
    (--scale); otherwise every translation by `scale`. (One factor for a normalize_depth
    model put the demo's metric trajectory 41 % off; per frame 10 %.)"""
    from egodepth.evaluation.pose import chain_relative
    from egodepth.evaluation.scale import scaled_translations

    if not normalized:
        poses = poses.copy()
        poses[:, :3, 3] *= scale
        return poses
    per = [scale if r is None else r for r in (ratios or [None] * len(mean_depth))]
    factors = [k * m for k, m in zip(per, mean_depth, strict=True)]
    rel = np.linalg.inv(poses[:-1]) @ poses[1:]
    return chain_relative(scaled_translations(rel, factors, length))


def chain_snippet_poses(rel: Tensor | np.ndarray, num_frames: int) -> np.ndarray:
    """Chain per-snippet relative poses into T_world_from_cam [N,4,4] (float64), frame 0 = I.

    rel: [N-L+1, L-1, 4,4], for the snippet starting at frame s (frames s..s+L-1, target
    s + L//2) the T_src_from_tgt of its sources in temporal order, as returned by
    `predict_snippet_poses`. For each neighbour pair (t, t+1) the snippet starting at
    clamp(t - L//2, 0, N-L) is used: the one whose target is t where it exists (so the
    pair is target -> its next source, SfMLearner's choice), the first or last snippet at
    the ends. Within a snippet with target g: T_t_from_t1 = T_t_from_g @ inv(T_t1_from_g).
    """
    rel = np.asarray(rel.cpu() if isinstance(rel, Tensor) else rel, dtype=np.float64)
    if rel.ndim != 4 or rel.shape[-2:] != (4, 4):
        raise ValueError(f"rel: expected [M,L-1,4,4], got {list(rel.shape)}")
    num_snippets, length = rel.shape[0], rel.shape[1] + 1
    if num_frames < length or num_snippets != num_frames - length + 1:
        raise ValueError(
            f"rel: {num_snippets} snippets of {length} frames do not fit num_frames={num_frames}"
        )
    c = length // 2
    eye = np.eye(4)
    poses = np.empty((num_frames, 4, 4))
    poses[0] = eye
    for t in range(num_frames - 1):
        s = min(max(t - c, 0), num_frames - length)
        # T_k_from_g for every frame k of the snippet, identity at the target itself.
        from_tgt = [*rel[s, :c], eye, *rel[s, c:]]
        T_t_from_t1 = from_tgt[t - s] @ _se3_inv(from_tgt[t + 1 - s])
        poses[t + 1] = poses[t] @ T_t_from_t1
    return poses


def _se3_inv(T: np.ndarray) -> np.ndarray:
    inv = np.eye(4)
    inv[:3, :3] = T[:3, :3].T
    inv[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return inv


def camera_matrix(intrinsics: Sequence[float] | np.ndarray) -> np.ndarray:
    """[3,3] K from (fx, fy, cx, cy) or a [3,3] matrix; ValueError if neither."""
    K = np.asarray(intrinsics, dtype=np.float64)
    if K.shape == (4,):
        fx, fy, cx, cy = K
        K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    if K.shape != (3, 3) or not np.isfinite(K).all() or min(K[0, 0], K[1, 1]) <= 0:
        raise ValueError(f"intrinsics: expected fx, fy, cx, cy or a [3,3] K with fx, fy > 0, "
                         f"got {np.asarray(intrinsics).tolist()}")
    return K


def network_camera(K: np.ndarray, size: tuple[int, int], width: int, height: int) -> Tensor:
    """K [3,3] at the network's width x height from K [3,3] of an input of size (w, h)
    (pixel centres at integers: c' = (c + 0.5) s - 0.5, `geometry.scale_intrinsics`)."""
    from egodepth.geometry import scale_intrinsics

    return scale_intrinsics(torch.as_tensor(K, dtype=torch.float32), width / size[0],
                            height / size[1])


# what a missing camera costs (issue #50, item 4: measured on ten held-out KITTI frames)
SINGLE_PASS_COST = ("the yaw over 9 steps of ten held-out KITTI frames was 2.46 deg read "
                    "once, 3.43 deg in 2 passes, 3.50 deg true")


def _stderr_warning(message: str) -> None:
    import sys

    print(f"egodepth infer: warning: {message}", file=sys.stderr)


def infer(
    checkpoint: str | Path,
    inputs: str | Path | Sequence[str | Path],
    out_dir: str | Path,
    *,
    batch_size: int = 8,
    save_npy: bool = True,
    save_png16: bool = True,
    save_color: bool = True,
    save_attention: bool = True,
    trajectory: bool | None = None,
    full_resolution: bool = False,
    depth_scale: float | None = None,
    intrinsics: Sequence[float] | np.ndarray | None = None,
    camera_height: float | None = None,
    device: str | torch.device | None = "auto",
    progress: bool = True,
    warn=_stderr_warning,
    engine: str = "torch",
    onnx_dir: str | Path | None = None,
    int8: bool = False,
    threads: int | None = None,
) -> InferResult:
    """Depth (+ attention, + trajectory) for `inputs`, written under `out_dir`.

    See the module docstring for the files and their units. `trajectory=None` chains poses
    for sequences (a folder, a video) only; True forces it for a list of images (taken in
    the given order), False turns it off. `intrinsics` (fx, fy, cx, cy or a [3,3] K, in
    pixels of the input frames) lets PoseNet read in the checkpoint's model.pose_passes,
    which turn the sources back with the camera; without them it reads once and `warn`
    says what that costs. Depth is metric where a scale is known: `depth_scale` (metres per
    network unit, the user's) or `camera_height` (metres; needs `intrinsics`), which fits
    the road plane in every frame (`evaluation.scale`) and takes the median of the frames'
    scales, one factor for the run. Without either it is scale-free, and the folders say so.
    `warn(message)` gets each warning (default: one line on stderr). `engine="onnxruntime"`
    runs DispNet in onnxruntime (`onnx_engine.engine_disp_net`: the files of `onnx_dir`,
    the INT8 one with `int8`, on `threads` threads); PoseNet stays in PyTorch.
    """
    from tqdm import tqdm

    from egodepth.evaluation.scale import camera_height_scale, sequence_scale
    from egodepth.inference_outputs import (
        MIN_ATTENTION_SIDE,
        depth_folders,
        scale_free_png16_factor,
    )
    from egodepth.paths import output_dir, owned_outputs
    from egodepth.progress import cleared_on_error
    from egodepth.visualize import colorize, save_png

    if batch_size < 1:
        raise ValueError(f"batch_size: expected >= 1, got {batch_size}")
    if depth_scale is not None and not (np.isfinite(depth_scale) and depth_scale > 0):
        raise ValueError(f"depth_scale: expected > 0, got {depth_scale}")
    if camera_height is not None:
        if not (np.isfinite(camera_height) and camera_height > 0):
            raise ValueError(f"camera_height: expected > 0 metres, got {camera_height}")
        if depth_scale is not None:
            raise ValueError("depth_scale, camera_height: give one scale, not both")
        if intrinsics is None:
            raise ValueError("camera_height: needs intrinsics (the road is fitted through K)")
    K_in = camera_matrix(intrinsics) if intrinsics is not None else None
    dev = resolve_device(device)
    from egodepth.checkpoint import resolve_checkpoint

    checkpoint = resolve_checkpoint(checkpoint)  # a run folder: its last.pt, as frames.json says
    disp_net, pose_net, cfg = load_networks(checkpoint, dev)
    height, width, length = cfg.data.height, cfg.data.width, cfg.data.snippet_length
    from egodepth.onnx_engine import engine_disp_net

    disp_net = engine_disp_net(engine, disp_net, checkpoint, height, width, onnx_dir=onnx_dir,
                               int8=int8, threads=threads)
    why = ("a trajectory" if trajectory else
           "one camera (--intrinsics / --calib)" if K_in is not None else None)

    def open_source() -> FrameSource:
        return open_inputs(inputs, height=height, width=width, one_size=why)

    source = open_source()
    with_poses = source.is_sequence if trajectory is None else trajectory
    if trajectory and source.count is not None and source.count < length:
        raise InputError(
            f"{inputs}: a trajectory needs at least {length} frames "
            f"(data.snippet_length), got {source.count}"
        )
    result = InferResult(out_dir=Path(out_dir), model_pose_passes=cfg.model.pose_passes)

    def warning(message: str) -> None:
        result.warnings.append(message)
        if warn is not None:
            warn(message)

    for message in source.warnings:
        warning(message)
    if with_poses and K_in is None and cfg.model.pose_passes > 1:
        warning(f"no camera (--intrinsics or --calib): PoseNet reads each snippet once, not "
                f"in the checkpoint's {cfg.model.pose_passes} passes (model.pose_passes), "
                f"which turn the sources back through K; {SINGLE_PASS_COST}")

    scale_source = "--scale" if depth_scale is not None else None
    ratios: list[float | None] = []  # --camera-height: each frame's, None without a road
    if camera_height is not None:  # first pass: the road plane of every frame, no writes
        K_net = None
        bar = tqdm(total=source.count, unit="frame", disable=not progress, desc="infer: scale")
        with cleared_on_error(bar):
            for chunk in _batched(source.frames, batch_size):
                if K_net is None:
                    K_net = network_camera(K_in, chunk[0].size, width, height).numpy()
                depth = predict_depth(disp_net, torch.stack([f.image for f in chunk]).to(dev))
                ratios += [camera_height_scale(d[0].cpu().numpy(), K_net, camera_height)
                           for d in depth]
                bar.update(len(chunk))
        depth_scale, fitted = sequence_scale(ratios)
        if depth_scale is None:
            raise InputError(f"{inputs}: no road plane in the lower image band of any frame; "
                             "--camera-height needs the road in view (or give --scale)")
        if fitted < len(ratios) / 2:
            warning(f"--camera-height: the road plane was found in {fitted} of {len(ratios)} "
                    "frames only; the metric scale rests on those")
        scale_source = (f"--camera-height {camera_height:g} m: the road plane fitted in the "
                        f"lower band of {fitted} of {len(ratios)} frames, median scale")
        source = open_source()
    metric = depth_scale is not None
    scale = float(depth_scale) if metric else 1.0
    png_folder, npy_folder = depth_folders(metric)
    # scale-free depth reaches 1 / beta (DispNet's smallest disparity) network units
    png_factor = PNG16_SCALE if metric else scale_free_png16_factor(
        1.0 / float(getattr(disp_net, "beta", 0.01)))

    out = output_dir(out_dir, "out_dir")
    result.out_dir = out
    records: list[dict] = []
    stamps: list[float] = []
    mean_depth: list[float] = []  # per frame, of the network's depth at the network's size
    window: list[Tensor] = []  # frames not yet consumed by every snippet that needs them
    rel: list[Tensor] = []  # per snippet: T_src_from_tgt [L-1,4,4]
    gates: dict = {}  # gate index -> native (w, h), of the gates written

    passes, K = 1, None

    def run_snippets(n: int) -> None:
        snippets = torch.stack([torch.stack(window[i : i + length]) for i in range(n)])
        T = predict_snippet_poses(pose_net, snippets.to(dev), cfg.model.rotation,
                                  passes=passes, K=K)
        rel.extend(T.double().cpu().unbind(0))
        del window[:n]

    def save_frame(frame, d: np.ndarray, alphas: list[np.ndarray]) -> None:
        result.names.append(frame.name)
        if save_png16:
            result.depth_png16.append(
                write_png16(out / png_folder / f"{frame.name}.png", d, png_factor))
        if save_npy:
            path = out / npy_folder / f"{frame.name}.npy"
            path.parent.mkdir(parents=True, exist_ok=True)
            np.save(path, d)
            result.depth_npy.append(path)
        if save_color:
            path = out / "depth_color" / f"{frame.name}.png"
            result.depth_color.append(save_png(path, colorize(1.0 / d, cmap="magma")))
        if alphas:
            gray = {k: (np.clip(a, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
                    for k, a in alphas}
            result.attention.append([save_png(out / "attention" / f"{frame.name}_a{k}.png", g)
                                     for k, g in gray.items()])
        records.append({"name": frame.name, "source": frame.source,
                        "size": list(frame.size), "timestamp": frame.timestamp})
        stamps.append(frame.timestamp)

    def resized(x: Tensor, size: tuple[int, int]) -> Tensor:
        """x [1,1,h,w] -> [1,1,size[1],size[0]], bilinear (the maps' one output size)."""
        if tuple(x.shape[-2:]) == (size[1], size[0]):
            return x
        return torch.nn.functional.interpolate(x, size=(size[1], size[0]), mode="bilinear",
                                               align_corners=False)

    # the inputs opened and the checkpoint loaded: from here on this folder is written
    with owned_outputs(out, "infer", str(checkpoint)):
        bar = tqdm(total=source.count, unit="frame", disable=not progress, desc="infer")
        with cleared_on_error(bar):
            for chunk in _batched(source.frames, batch_size):
                images = torch.stack([f.image for f in chunk]).to(dev)
                depth, attention = predict(disp_net, images)
                # network units: what a frame's translations are measured in
                mean_depth += depth.mean((1, 2, 3)).tolist()
                depth = depth * scale
                for b, frame in enumerate(chunk):
                    size = frame.size if full_resolution else (width, height)
                    d = resized(depth[b : b + 1], size)
                    alphas = []
                    for k, a in enumerate(attention if save_attention else []):
                        if min(a.shape[-2:]) < MIN_ATTENTION_SIDE:
                            continue  # a 4x1 map says nothing; upsampled it would lie
                        gates.setdefault(k, [int(a.shape[-1]), int(a.shape[-2])])
                        alphas.append((k, resized(a[b : b + 1], size)[0, 0].cpu().numpy()))
                    save_frame(frame, d[0, 0].cpu().numpy().astype(np.float32), alphas)
                if with_poses:
                    if K is None and K_in is not None:  # the first frame's size
                        passes = cfg.model.pose_passes  # sets the scale
                        K = network_camera(K_in, chunk[0].size, width, height)
                    window.extend(f.image for f in chunk)
                    while len(window) >= length - 1 + batch_size:
                        run_snippets(batch_size)
                bar.update(len(chunk))

        num_frames = len(result.names)
        if with_poses and len(window) >= length:
            run_snippets(len(window) - length + 1)
        if with_poses and num_frames >= length:
            poses = chain_snippet_poses(torch.stack(rel), num_frames)
            poses = _metric_poses(poses, scale, ratios if camera_height is not None else None,
                                  mean_depth, cfg.loss.normalize_depth, length)
            result.poses, result.timestamps = poses, np.asarray(stamps, dtype=np.float64)
            result.pose_passes = passes
            result.trajectory_kitti, result.trajectory_tum = _write_trajectory(
                out, poses, result.timestamps
            )
        result.depth_scale, result.depth_unit = scale, "metre" if metric else "scale-free"
        result.attention_gates = sorted(gates)
        size_rule = ("each input's size (--full-res)" if full_resolution
                     else f"the network's {width}x{height}")
        (out / "frames.json").write_text(json.dumps({
            "checkpoint": str(checkpoint), "network_size": [width, height],
            "full_resolution": full_resolution,
            "depth": {
                "unit": "metre" if metric else
                "scale-free network units (no --scale or --camera-height given)",
                "scale": scale, "scale_from": scale_source,
                "png16": {"folder": png_folder, "value": "round(depth * factor), 0 = invalid",
                          "factor": png_factor} if save_png16 else None,
                "npy": {"folder": npy_folder, "value": "float32 depth"} if save_npy else None,
                "size": size_rule,
            },
            "attention": {
                "value": "alpha * 255 (white = high alpha)",
                "gates": {str(k): {"native_size": v} for k, v in sorted(gates.items())},
                "size": f"{size_rule}, upsampled bilinearly; gates under "
                        f"{MIN_ATTENTION_SIDE} px on a side are not written",
            } if gates else None,
            "intrinsics": K_in.tolist() if K_in is not None else None,
            "camera_height": camera_height,
            "trajectory": result.trajectory_kitti is not None,
            # PoseNet's readings a snippet: the checkpoint's model.pose_passes with a camera
            "pose_passes": result.pose_passes if result.trajectory_kitti is not None else None,
            "timestamps": source.timestamps,
            "warnings": result.warnings,
            "frames": records,
        }, indent=1))
    return result
