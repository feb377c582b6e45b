"""One prepared sequence: the job that describes it, the worker that writes it (frames
resized, cam.txt, poses.txt, depth/, motion/, then .done) and the pool that runs the jobs.
"""

from __future__ import annotations

import json
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from PIL import Image

from egodepth.data import kitti_odometry as odo
from egodepth.data.images import rgb8
from egodepth.errors import InputError


@dataclass
class SequenceResult:
    """What happened to one sequence. status: prepared | already prepared | skipped."""

    name: str
    status: str
    frames: int = 0
    reason: str = ""
    poses: bool = False
    depth: bool = False
    motion: bool = False
    warnings: list[str] = field(default_factory=list)


@dataclass
class _Job:
    """One sequence to write: source frames and ground truth at the original resolution."""

    name: str
    images: list[Path]
    K: np.ndarray  # [3,3] intrinsics of the source images
    out_dir: Path
    size: tuple[int, int]  # (H, W) of the prepared frames
    poses: np.ndarray | None = None  # [N,4,4] T_world_from_cam
    depth: list[Path] | None = None
    motion: list[Path] | None = None
    static: set[int] = field(default_factory=set)  # frame positions never used as targets
    warnings: list[str] = field(default_factory=list)
    K_from: str = ""  # the file (and key) or option K came from, for messages


def resize_intrinsics(
    K: np.ndarray, src_wh: tuple[int, int], dst_wh: tuple[int, int]
) -> np.ndarray:
    """[3,3] intrinsics after resizing an image from src (w, h) to dst (w, h).

    The same pixel-centre convention as egodepth.geometry.scale_intrinsics:
    c' = (c + 0.5) s - 0.5 (a test pins the two together).
    """
    sx, sy = dst_wh[0] / src_wh[0], dst_wh[1] / src_wh[1]
    K = np.array(K, dtype=np.float64)
    K[0, 0] *= sx
    K[0, 2] = (K[0, 2] + 0.5) * sx - 0.5
    K[1, 1] *= sy
    K[1, 2] = (K[1, 2] + 0.5) * sy - 0.5
    return K


def _load_image(path: Path) -> Image.Image:
    try:
        img = Image.open(path)
        img.load()
    except (OSError, SyntaxError, ValueError) as exc:
        raise InputError(f"{path}: not a readable image ({exc.__class__.__name__})") from None
    return img


def _load_frame(path: Path) -> Image.Image:
    """The camera frame at `path` as 8-bit RGB, by its real bit depth; InputError naming it."""
    return rgb8(_load_image(path), path)


def _frame_ids(paths: list[Path]) -> list[int] | None:
    try:
        return [int(p.stem) for p in paths]
    except ValueError:
        return None


def _gap(paths: list[Path]) -> str:
    """'' if the numbered frames are contiguous, else a reason naming the first gap."""
    ids = _frame_ids(paths)
    if ids is None:
        return ""  # not numbered (image folders): sorted order is the time order
    for prev, cur, p in zip(ids, ids[1:], paths[1:], strict=False):
        if cur != prev + 1:
            return f"{p.parent}: frame {prev + 1} missing (expected consecutive frame numbers)"
    return ""


def _remove_stale(out_dir: Path, n: int) -> None:
    """Drop frames (and their depth/motion) numbered >= n left by an earlier, longer attempt."""
    for pattern in ("[0-9]*.png", "depth/[0-9]*.npy", "motion/[0-9]*.png"):
        for p in out_dir.glob(pattern):
            if p.stem.isdigit() and int(p.stem) >= n:
                p.unlink()
    for name in ("poses.txt",):
        if (out_dir / name).exists():
            (out_dir / name).unlink()


def _prepare_sequence(job: _Job) -> SequenceResult:
    """Write one sequence (runs in a worker process). Never raises for bad frames."""
    result = SequenceResult(name=job.name, status="skipped", warnings=list(job.warnings))
    h, w = job.size
    n = len(job.images)
    out = job.out_dir
    out.mkdir(parents=True, exist_ok=True)
    _remove_stale(out, n)
    first_size = None
    for i, path in enumerate(job.images):
        try:
            img = _load_frame(path)
        except InputError as exc:
            result.reason = str(exc)
            return result
        if first_size is None:
            first_size = img.size
        elif img.size != first_size:
            result.reason = (
                f"{path}: image size {img.size[0]}x{img.size[1]}, expected "
                f"{first_size[0]}x{first_size[1]} like {job.images[0].name}"
            )
            return result
        img = img.resize((w, h), Image.Resampling.BILINEAR)
        img.save(out / f"{i:06d}.png", compress_level=1)

    if job.depth is not None:
        (out / "depth").mkdir(exist_ok=True)
        for i, path in enumerate(job.depth):
            try:
                d = np.load(path).astype(np.float32)
            except (OSError, ValueError) as exc:
                result.reason = f"{path}: not a readable .npy depth map ({exc.__class__.__name__})"
                return result
            if d.shape != (first_size[1], first_size[0]):
                result.reason = (
                    f"{path}: depth of shape {list(d.shape)}, expected "
                    f"[{first_size[1]}, {first_size[0]}] like the images"
                )
                return result
            # Nearest neighbour: averaging depths across an occlusion edge invents surfaces.
            small = np.asarray(Image.fromarray(d).resize((w, h), Image.Resampling.NEAREST))
            np.save(out / "depth" / f"{i:06d}.npy", small.astype(np.float32))
    if job.motion is not None:
        (out / "motion").mkdir(exist_ok=True)
        for i, path in enumerate(job.motion):
            try:
                m = _load_image(path).convert("L")
            except InputError as exc:
                result.reason = str(exc)
                return result
            m = m.resize((w, h), Image.Resampling.NEAREST).point(lambda v: 255 if v >= 128 else 0)
            m.save(out / "motion" / f"{i:06d}.png")

    K = resize_intrinsics(job.K, first_size, (w, h))
    (out / "cam.txt").write_text("".join(" ".join(f"{v:.9g}" for v in row) + "\n" for row in K))
    if job.poses is not None:
        odo.write_poses(out / "poses.txt", job.poses)
    # .done last: its presence is the promise that everything above is complete.
    (out / ".done").write_text(json.dumps({"frames": n, "size": [h, w]}) + "\n")
    result.status = "prepared"
    result.frames = n
    result.poses = job.poses is not None
    result.depth = job.depth is not None
    result.motion = job.motion is not None
    return result


def _done_result(job: _Job) -> SequenceResult:
    info = json.loads((job.out_dir / ".done").read_text() or "{}")
    return SequenceResult(
        name=job.name,
        status="already prepared",
        frames=int(info.get("frames", len(job.images))),
        poses=(job.out_dir / "poses.txt").exists(),
        depth=(job.out_dir / "depth").is_dir(),
        motion=(job.out_dir / "motion").is_dir(),
    )


def _run_jobs(jobs: list[_Job], num_workers: int, desc: str) -> list[SequenceResult]:
    from tqdm import tqdm

    results: dict[str, SequenceResult] = {}
    todo = []
    for job in jobs:
        if (job.out_dir / ".done").exists():
            results[job.name] = _done_result(job)
        else:
            todo.append(job)
    # disable=None: a bar on a terminal, none in logs and pipes, where its carriage-return
    # updates would bury the one-line messages.
    bar = tqdm(total=len(todo), desc=desc, unit="seq", disable=None if todo else True)
    if num_workers <= 1 or len(todo) <= 1:
        for job in todo:
            results[job.name] = _prepare_sequence(job)
            bar.update()
    else:
        with ProcessPoolExecutor(max_workers=num_workers) as pool:
            futures = {pool.submit(_prepare_sequence, job): job.name for job in todo}
            for fut in as_completed(futures):
                results[futures[fut]] = fut.result()
                bar.update()
    bar.close()
    return [results[job.name] for job in jobs]
