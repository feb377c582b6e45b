"""Run a trained checkpoint on images, a folder or a video: depth, attention, trajectory.

`egodepth infer --checkpoint CKPT INPUT --out DIR` (library: `infer(...)`) writes, for
every frame NAME (the image's file stem; `000000`, `000001`, ... for video frames):

    DIR/
      depth_png16/NAME.png   depth as 16-bit PNG, KITTI's convention: uint16 value =
                             depth in metres * 256 (so 1/256 m steps, at most 255.996 m),
                             0 = no depth (never written for a valid prediction)
      depth_npy/NAME.npy     depth, float32 [H,W], the exact network output
      depth_color/NAME.png   disparity (1 / depth) through the magma colormap, 8-bit RGB
      attention/NAME_aK.png  attention models only: alpha of gate K (0 = finest), 8-bit
                             gray (value = alpha * 255) at the gate's own resolution
      trajectory_kitti.txt   sequences only: T_world_from_cam per frame, 12 floats a row
      trajectory_tum.txt     sequences only: "timestamp tx ty tz qx qy qz qw" per frame
      frames.json            per frame: name, source file, input size, timestamp

Depth maps are at the network resolution (the checkpoint's `data.height` x `data.width`,
the size the network was trained at and the size its predictions are best at), unless
`full_resolution=True` (`--full-res`), which resizes depth bilinearly back to each input
image's size. Both the depth and the trajectory of a monocular network are only known up
to one unknown scale factor per model (paper Section III): the metres in these files are
the network's units times `depth_scale` (`--scale`), which you set from a known
measurement (e.g. camera height or median ground-truth depth) to get real metres.

A folder (frames sorted by name, numbers compared as numbers) or a video is a sequence:
PoseNet runs on every snippet of `cfg.data.snippet_length` consecutive frames and the
relative poses between neighbours are chained into T_world_from_cam, with the first frame
at the origin. TUM timestamps are the frame index, or seconds for a video whose frame
rate is known.

Video: animated GIFs are read with Pillow; other formats (mp4, avi, ...) need the optional
`imageio[ffmpeg]` dependency (`pip install "egodepth[video]"`).
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from egodepth.errors import InputError

PNG16_SCALE = 256.0  # KITTI depth PNGs: uint16 value = metres * 256
IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".bmp", ".ppm", ".tif", ".tiff", ".webp")
VIDEO_EXTENSIONS = (".mp4", ".avi", ".mov", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg", ".gif")


@dataclass
class Frame:
    """One input frame, resized for the network."""

    name: str  # output file stem
    image: Tensor  # [3,H,W] float32 RGB in [0,1] at the network resolution
    source: str  # the file it came from
    size: tuple[int, int]  # (width, height) of the original image
    timestamp: float  # frame index, or seconds for a video with a known frame rate


@dataclass
class FrameSource:
    """Where frames come from: an iterator, its length if known, and whether it is ordered."""

    frames: Iterator[Frame]
    count: int | None
    is_sequence: bool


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


def resolve_device(device: str | torch.device | None) -> torch.device:
    """'auto' / None -> cuda when available, else cpu; anything else as torch.device."""
    if device is None or str(device) == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        return torch.device(device)
    except RuntimeError:
        raise InputError(f"--device {device!r}: expected auto, cpu, cuda or cuda:N") from None


def load_networks(checkpoint: str | Path, device: str | torch.device = "cpu"):
    """(disp_net, pose_net, cfg) from a checkpoint, in eval mode on `device`.

    What eval-depth, eval-pose, infer and export load. A file that passes
    `torch.load(weights_only=True)` can still be the wrong data: a config outside the
    schema, no 'disp_net', weights of another width, NaN weights (which gave all-NaN depth
    maps with exit 0). Each is an InputError naming the checkpoint (issue #12).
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


def _detail(exc: Exception) -> str:
    """The first informative line of an exception (load_state_dict puts it second)."""
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
    if not lines:
        return type(exc).__name__
    line = lines[1] if len(lines) > 1 and lines[0].startswith("Error(s) in") else lines[0]
    return line if len(line) <= 200 else line[:197] + "..."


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
    K: Tensor | None = None, translation: str = "first",
) -> Tensor:
    """T_src_from_tgt [B,L-1,4,4] for snippets [B,L,3,H,W] of L consecutive frames.

    The target is the middle frame (index L // 2); the sources are the others in temporal
    order, as in training (SfMLearner's snippet layout). passes > 1 reads PoseNet again on
    the sources turned back by the rotation so far (model.pose_passes), which needs K [3,3],
    the camera at the snippets' size; translation says which pass's translation is kept
    (model.pose_pass_translation).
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
        vec = derotated_poses(pose_net, tgt, srcs, Kb, vec, passes=passes,
                              translation=translation)
    return pose_vec_to_mat(vec, rotation)


def _network_camera(intrinsics: Sequence[float], size: tuple[int, int], width: int,
                    height: int) -> Tensor:
    """K [3,3] at the network's width x height from fx, fy, cx, cy at an input of `size`."""
    from egodepth.geometry import scale_intrinsics

    fx, fy, cx, cy = (float(v) for v in intrinsics)
    K = torch.tensor([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    return scale_intrinsics(K, width / size[0], height / size[1])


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


def _natural_key(path: Path) -> list:
    return [int(p) if p.isdigit() else p.lower() for p in re.split(r"(\d+)", path.name)]


def _to_tensor(img, height: int, width: int) -> Tensor:
    """PIL image -> [3,H,W] float32 in [0,1] at the network size (bilinear, antialiased)."""
    from PIL import Image

    img = img.convert("RGB")
    if img.size != (width, height):
        img = img.resize((width, height), Image.Resampling.BILINEAR)
    arr = np.asarray(img, dtype=np.float32) / 255.0
    return torch.from_numpy(arr).permute(2, 0, 1).contiguous()


def load_image(path: str | Path, height: int, width: int) -> tuple[Tensor, tuple[int, int]]:
    """(image [3,height,width] float32 in [0,1], original (width, height)); InputError if bad."""
    from PIL import Image, UnidentifiedImageError

    path = Path(path)
    try:
        with Image.open(path) as img:
            img.load()
            return _to_tensor(img, height, width), img.size
    except FileNotFoundError:
        raise InputError(f"{path}: image not found") from None
    except (UnidentifiedImageError, OSError, ValueError) as exc:
        raise InputError(f"{path}: not a readable image ({type(exc).__name__})") from None


def _image_frames(paths: list[Path], height: int, width: int) -> Iterator[Frame]:
    names = [p.stem for p in paths]
    if len(set(names)) != len(names):  # same stem in two folders: keep outputs apart
        names = [f"{i:06d}_{n}" for i, n in enumerate(names)]
    for i, (path, name) in enumerate(zip(paths, names, strict=True)):
        image, size = load_image(path, height, width)
        yield Frame(name=name, image=image, source=str(path), size=size, timestamp=float(i))


def _gif_frames(path: Path, height: int, width: int) -> FrameSource:
    from PIL import Image, ImageSequence, UnidentifiedImageError

    try:
        with Image.open(path) as img:
            count = getattr(img, "n_frames", 1)
            duration_ms = img.info.get("duration") or 0
            # Decode every frame once up front (cheap for a GIF): a truncated file fails
            # here, before any depth map is written, not after its first frames (#12).
            for frame in ImageSequence.Iterator(img):
                frame.load()
    except (UnidentifiedImageError, OSError, EOFError, ValueError) as exc:
        raise InputError(f"{path}: not a readable GIF ({_detail(exc)})") from None

    def frames() -> Iterator[Frame]:
        with Image.open(path) as img:
            for i, frame in enumerate(ImageSequence.Iterator(img)):
                stamp = i * duration_ms / 1000.0 if duration_ms else float(i)
                yield Frame(f"{i:06d}", _to_tensor(frame, height, width), str(path),
                            frame.size, stamp)

    return FrameSource(frames(), count, is_sequence=True)


def _video_frames(path: Path, height: int, width: int) -> FrameSource:
    try:
        import imageio.v3 as iio
    except ImportError:
        raise InputError(
            f"{path}: reading video needs the optional dependency imageio[ffmpeg] "
            "(pip install 'egodepth[video]'), or extract the frames to a folder of images"
        ) from None
    from PIL import Image

    try:
        meta = iio.immeta(path)
    except Exception as exc:  # imageio raises plugin-specific errors
        raise InputError(f"{path}: not a readable video ({type(exc).__name__})") from None
    fps = meta.get("fps") or 0.0
    duration = meta.get("duration") or 0.0
    count = round(fps * duration) if fps and duration else None

    def frames() -> Iterator[Frame]:
        try:
            for i, arr in enumerate(iio.imiter(path)):
                img = Image.fromarray(np.asarray(arr)[..., :3])
                stamp = i / fps if fps else float(i)
                yield Frame(f"{i:06d}", _to_tensor(img, height, width), str(path), img.size,
                            stamp)
        except InputError:
            raise
        except Exception as exc:
            raise InputError(f"{path}: video decoding failed ({type(exc).__name__})") from None

    return FrameSource(frames(), count, is_sequence=True)


def open_inputs(
    inputs: str | Path | Sequence[str | Path], *, height: int, width: int
) -> FrameSource:
    """Frames from one image, a list of images, a folder of images or a video file.

    A folder's images are sorted by name with numbers compared as numbers; a folder or a
    video is a sequence, a list of image files is not (the caller may say otherwise).
    """
    paths = [Path(inputs)] if isinstance(inputs, (str, Path)) else [Path(p) for p in inputs]
    if not paths:
        raise InputError("no input given: expected images, a folder or a video")
    for p in paths:
        if not p.exists():
            raise InputError(f"{p}: input not found")
    if len(paths) == 1 and paths[0].is_dir():
        folder = paths[0]
        images = sorted(
            (p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_EXTENSIONS),
            key=_natural_key,
        )
        if not images:
            raise InputError(
                f"{folder}: no images in folder (expected {', '.join(IMAGE_EXTENSIONS)})"
            )
        return FrameSource(_image_frames(images, height, width), len(images), is_sequence=True)
    if len(paths) == 1 and paths[0].suffix.lower() in VIDEO_EXTENSIONS:
        if paths[0].suffix.lower() == ".gif":
            return _gif_frames(paths[0], height, width)
        return _video_frames(paths[0], height, width)
    for p in paths:
        if p.is_dir():
            raise InputError(f"{p}: a folder among several inputs; give one folder or files")
        if p.suffix.lower() not in IMAGE_EXTENSIONS:
            raise InputError(
                f"{p}: not an image file (expected {', '.join(IMAGE_EXTENSIONS)})"
            )
    return FrameSource(_image_frames(paths, height, width), len(paths), is_sequence=False)


def _batched(frames: Iterable[Frame], n: int) -> Iterator[list[Frame]]:
    chunk: list[Frame] = []
    for f in frames:
        chunk.append(f)
        if len(chunk) == n:
            yield chunk
            chunk = []
    if chunk:
        yield chunk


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
    depth_scale: float = 1.0,
    intrinsics: Sequence[float] | None = None,
    device: str | torch.device | None = "auto",
    progress: bool = True,
) -> InferResult:
    """Depth (+ attention, + trajectory) for `inputs`, written under `out_dir`.

    See the module docstring for the files and their units. `trajectory=None` chains poses
    for sequences (a folder, a video) only; True forces it for a list of images (taken in
    the given order), False turns it off. `depth_scale` multiplies depth and translations.
    `intrinsics` (fx, fy, cx, cy in pixels of the input frames) lets PoseNet read in the
    checkpoint's model.pose_passes, which turn the sources back with the camera; without
    them it reads once, and frames.json says which.
    """
    from tqdm import tqdm

    from egodepth.paths import output_dir
    from egodepth.progress import cleared_on_error
    from egodepth.visualize import colorize, save_png

    if batch_size < 1:
        raise ValueError(f"batch_size: expected >= 1, got {batch_size}")
    if not depth_scale > 0:
        raise ValueError(f"depth_scale: expected > 0, got {depth_scale}")
    dev = resolve_device(device)
    disp_net, pose_net, cfg = load_networks(checkpoint, dev)
    height, width, length = cfg.data.height, cfg.data.width, cfg.data.snippet_length
    source = open_inputs(inputs, height=height, width=width)
    with_poses = source.is_sequence if trajectory is None else trajectory
    if trajectory and source.count is not None and source.count < length:
        raise InputError(
            f"{inputs}: a trajectory needs at least {length} frames "
            f"(data.snippet_length), got {source.count}"
        )

    out = output_dir(out_dir, "out_dir")
    result = InferResult(out_dir=out, model_pose_passes=cfg.model.pose_passes)
    records: list[dict] = []
    stamps: list[float] = []
    window: list[Tensor] = []  # frames not yet consumed by every snippet that needs them
    rel: list[Tensor] = []  # per snippet: T_src_from_tgt [L-1,4,4]

    passes, K = 1, None

    def run_snippets(n: int) -> None:
        snippets = torch.stack([torch.stack(window[i : i + length]) for i in range(n)])
        T = predict_snippet_poses(pose_net, snippets.to(dev), cfg.model.rotation,
                                  passes=passes, K=K,
                                  translation=cfg.model.pose_pass_translation)
        rel.extend(T.double().cpu().unbind(0))
        del window[:n]

    def save_frame(frame, d: np.ndarray, alphas: list[np.ndarray]) -> None:
        result.names.append(frame.name)
        if save_png16:
            result.depth_png16.append(write_png16(out / "depth_png16" / f"{frame.name}.png", d))
        if save_npy:
            path = out / "depth_npy" / f"{frame.name}.npy"
            path.parent.mkdir(parents=True, exist_ok=True)
            np.save(path, d)
            result.depth_npy.append(path)
        if save_color:
            path = out / "depth_color" / f"{frame.name}.png"
            result.depth_color.append(save_png(path, colorize(1.0 / d, cmap="magma")))
        if alphas:
            gray = [(np.clip(a, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8) for a in alphas]
            result.attention.append([save_png(out / "attention" / f"{frame.name}_a{k}.png", g)
                                     for k, g in enumerate(gray)])
        records.append({"name": frame.name, "source": frame.source,
                        "size": list(frame.size), "timestamp": frame.timestamp})
        stamps.append(frame.timestamp)

    bar = tqdm(total=source.count, unit="frame", disable=not progress, desc="infer")
    with cleared_on_error(bar):
        for chunk in _batched(source.frames, batch_size):
            images = torch.stack([f.image for f in chunk]).to(dev)
            depth, attention = predict(disp_net, images)
            depth = depth * depth_scale
            for b, frame in enumerate(chunk):
                d = depth[b : b + 1]
                if full_resolution and frame.size != (width, height):
                    d = torch.nn.functional.interpolate(
                        d, size=(frame.size[1], frame.size[0]), mode="bilinear",
                        align_corners=False,
                    )
                alphas = [a[b, 0].cpu().numpy() for a in attention] if save_attention else []
                save_frame(frame, d[0, 0].cpu().numpy().astype(np.float32), alphas)
            if with_poses:
                if K is None and intrinsics is not None:  # the first frame's size sets the scale
                    passes, K = cfg.model.pose_passes, _network_camera(intrinsics, chunk[0].size,
                                                                       width, height)
                window.extend(f.image for f in chunk)
                while len(window) >= length - 1 + batch_size:
                    run_snippets(batch_size)
            bar.update(len(chunk))

    num_frames = len(result.names)
    if with_poses and len(window) >= length:
        run_snippets(len(window) - length + 1)
    if with_poses and num_frames >= length:
        poses = chain_snippet_poses(torch.stack(rel), num_frames)
        poses[:, :3, 3] *= depth_scale
        result.poses, result.timestamps = poses, np.asarray(stamps, dtype=np.float64)
        result.pose_passes = passes
        result.trajectory_kitti, result.trajectory_tum = _write_trajectory(
            out, poses, result.timestamps
        )
    (out / "frames.json").write_text(json.dumps({
        "checkpoint": str(checkpoint), "network_size": [width, height],
        "depth_scale": depth_scale, "full_resolution": full_resolution,
        "png16_scale": PNG16_SCALE,
        "trajectory": result.trajectory_kitti is not None,
        # PoseNet's readings a snippet: the checkpoint's model.pose_passes with --intrinsics
        "pose_passes": result.pose_passes if result.trajectory_kitti is not None else None,
        "frames": records,
    }, indent=1))
    return result
