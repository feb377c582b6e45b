"""`egodepth prepare`: KITTI raw / KITTI odometry / an image folder -> the prepared format.

The prepared format is described in `egodepth.data` (train.txt, val.txt, summary.json,
one folder per sequence with frames, cam.txt, poses.txt, depth/, motion/, .done).

What is an error and what is a warning (the CLI's --help says the same):

- InputError (exit 2, nothing written): the root is missing or holds no
  drives/sequences/images; a calibration file is missing, malformed, not UTF-8 text or
  holds a focal length that is not positive and finite; an unreadable split list; bad
  --size / --intrinsics / --calib; a --size in the other order than the source frames
  (portrait for landscape); an output folder prepared at another size, or equal to or
  inside the root / folder it reads; a principal point outside the frames; a name in
  val_sequences that matches no sequence.
- InputError after the sequences were written (the lists and summary.json are not):
  every sequence was skipped, or no target is left for train.txt.
- Warning, and the sequence is skipped (reported in summary.json, no `.done`, redone by
  the next run): a corrupt or unreadable frame, a gap in the frame numbering, frames of
  different sizes within a sequence, fewer than 5 frames, a requested odometry sequence
  that is not there.
- Warning, and the sequence is prepared without that ground truth: poses (oxts or pose
  file) or depth/motion files missing or not one per frame.

Sequences with a `.done` marker are never touched again; a half-written one (no `.done`)
is rewritten in place.

This module finds the sequences of each source; `sequences` writes them, `prepare_checks`
holds the refusals above, and `targets` the train/val split and summary.json.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from egodepth.data import kitti_odometry as odo
from egodepth.data import kitti_raw as raw
from egodepth.data.prepare_checks import (
    _check_common,
    _check_orientation,
    _check_principal_points,
    _check_val_sequences,
)
from egodepth.data.sequences import SequenceResult, _frame_ids, _gap, _Job, _run_jobs
from egodepth.data.sequences import resize_intrinsics as resize_intrinsics
from egodepth.data.targets import SNIPPET_RADIUS, PrepareSummary, _finish
from egodepth.errors import InputError
from egodepth.paths import refuse_output_inside
from egodepth.splits import read_static_frames, read_test_scenes
from egodepth.textfile import read_text

SHIPPED = "shipped"  # use the list shipped in egodepth/splits
# The root's own list (e.g. a synthetic world's) when it carries one, else the shipped one,
# which then skips synthetic drives: their names collide with real KITTI drives.
AUTO = "auto"
ROOT_LISTS = {"test_scenes": "test_scenes_eigen.txt", "static_frames": "static_frames.txt",
              "test_sequences": "test_sequences.txt"}  # the last in an odometry root
SYNTHETIC_MARK = "egodepth_gt"  # a drive folder holding this was rendered by egodepth synth
MIN_FRAMES = 2 * SNIPPET_RADIUS + 1
VAL_SEED = 8964  # SfMLearner's prepare_train_data.py: np.random.seed(8964), p = 0.1
IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".bmp", ".ppm")


def _ground_truth(
    job: _Job, gt_dir: Path, depth_name: str, motion_name: str, ids: list[int] | None, fmt: str
) -> None:
    """Attach synthetic depth/motion if there is one file per frame; warn if partial."""
    if ids is None:
        return
    for attr, sub, ext in (("depth", depth_name, ".npy"), ("motion", motion_name, ".png")):
        folder = gt_dir / sub
        if not folder.is_dir():
            continue
        paths = [folder / (fmt % i + ext) for i in ids]
        missing = [p for p in paths if not p.exists()]
        if missing:
            job.warnings.append(f"{missing[0]}: missing, {attr} ground truth left out")
        else:
            setattr(job, attr, paths)


def _poses_from_file(path: Path, n: int, job: _Job) -> np.ndarray | None:
    try:
        poses = odo.read_poses(path)
    except InputError as exc:
        job.warnings.append(f"{exc}; poses left out")
        return None
    if len(poses) != n:
        job.warnings.append(f"{path}: {len(poses)} poses for {n} frames; poses left out")
        return None
    return poses


@dataclass
class _SplitList:
    """One split list as prepare applies it."""

    entries: set
    source: str  # where it came from, for the summary's notes
    synthetic_too: bool = True  # False: the shipped list picked by AUTO, for real drives only

    def applies(self, drive: Path) -> bool:
        return self.synthetic_too or not (drive / SYNTHETIC_MARK).is_dir()


def _split_list(root: Path, choice, key: str, reader, drives: list[Path]) -> _SplitList:
    """Read the test-scene or static-frame list that `choice` (AUTO, SHIPPED, None or a
    path) names for the drives under `root`."""
    if choice is None:
        return _SplitList(set(), "none")
    if choice == AUTO:
        own = root / ROOT_LISTS[key]
        if own.is_file():
            return _SplitList(reader(own), f"{own} (the root's own list; the shipped one is "
                                           "not used)")
        synthetic = sum((d / SYNTHETIC_MARK).is_dir() for d in drives)
        source = "the shipped KITTI list"
        if synthetic:
            source += f", not applied to the {synthetic} synthetic drives (names only collide)"
        return _SplitList(reader(None), source, synthetic_too=False)
    if choice == SHIPPED:
        return _SplitList(reader(None), "the shipped KITTI list")
    return _SplitList(reader(choice), str(choice))


def prepare_kitti_raw(
    root: str | Path,
    out: str | Path,
    *,
    size: tuple[int, int] = (128, 416),
    cameras: Sequence[int] = (2, 3),
    static_frames: str | Path | None = AUTO,
    test_scenes: str | Path | None = AUTO,
    val_fraction: float = 0.1,
    val_sequences: Sequence[str] = (),
    seed: int = VAL_SEED,
    jobs: int = 1,
) -> PrepareSummary:
    """Prepare a KITTI raw root (`<root>/<date>/<date>_drive_NNNN_sync/...`), SfMLearner style.

    Cameras 02 and 03 become separate sequences `<drive>_02`, `<drive>_03`; frames are
    resized to size = (H, W) with P_rect_0X's intrinsics scaled to match. Drives in
    `test_scenes` are not prepared; frames in `static_frames` are kept (as neighbours) but
    never listed as targets. Each list is a file path, SHIPPED (the lists in
    egodepth/splits), None (no exclusion) or AUTO: `<root>/test_scenes_eigen.txt` /
    `<root>/static_frames.txt` when the root carries them (a synthetic world does), else
    the shipped list for the real drives only. Which list was used is in `notes`.

    Poses (T_world_from_cam of that camera, world = the camera at frame 0): from
    `egodepth_gt/poses_0X.txt` when a synthetic world provides it (exact), else from oxts
    (`oxts_to_poses`). Depth / motion ground truth from `egodepth_gt/depth_0X`,
    `motion_0X` when present. val: each target with probability val_fraction (fixed
    seed), and every target of `val_sequences` (sequence names or drive names, which
    hold out both cameras). Runs `jobs` sequences in parallel.
    """
    out, size = _check_common(out, size, val_fraction, jobs)
    refuse_output_inside(out, {"--root": root})
    for c in cameras:
        if c not in (2, 3):
            raise ValueError(f"cameras: expected 2 and/or 3, got {cameras!r}")
    root = Path(root)
    drives = raw.list_drives(root)
    if not drives:
        raise InputError(
            f"{root}: no KITTI raw drives found (expected <date>/<date>_drive_NNNN_sync)"
        )
    scenes = _split_list(root, test_scenes, "test_scenes", read_test_scenes, drives)
    static = _split_list(root, static_frames, "static_frames", read_static_frames, drives)
    notes = [f"test scenes: {scenes.source}", f"static frames: {static.source}"]
    calibs = {d.parent: raw.read_raw_calib(d.parent) for d in drives}

    jobs_list: list[_Job] = []
    excluded: list[dict[str, str]] = []
    warnings: list[str] = []
    skipped: list[tuple[_Job, SequenceResult]] = []
    for drive in drives:
        if drive.name.removesuffix("_sync") in scenes.entries and scenes.applies(drive):
            excluded.append({"name": drive.name, "reason": "test scene"})
            continue
        drive_static = static.entries if static.applies(drive) else set()
        found = False
        for cam in cameras:
            job = _raw_job(drive, cam, calibs[drive.parent], out, size, drive_static)
            if job is None:
                warnings.append(_no_frames(drive / f"image_{cam:02d}" / "data", cam))
                continue
            found = True
            reason = _too_short(job.images)
            if reason:
                skipped.append((job, SequenceResult(job.name, "skipped", reason=reason)))
            else:
                jobs_list.append(job)
        if not found:
            warnings.append(f"{drive}: no image_02/ image_03 frames; drive skipped")
    all_jobs = jobs_list + [j for j, _ in skipped]
    _check_val_sequences(val_sequences, [j.name for j in all_jobs],
                         [e["name"] for e in excluded])
    _check_orientation(size, all_jobs)
    _check_principal_points(all_jobs)
    results = _run_jobs(jobs_list, jobs, "prepare kitti-raw")
    return _finish(
        "kitti-raw", root, out, size, all_jobs, results + [r for _, r in skipped], excluded,
        warnings, val_fraction=val_fraction, val_sequences=val_sequences, seed=seed,
        notes=notes,
    )


def _no_frames(folder: Path, cam: int) -> str:
    """Why camera `cam` of a drive has no frames, for the warning that it is left out."""
    if not folder.is_dir():
        return f"{folder}: not found; camera {cam} of this drive left out"
    others = sorted({p.suffix or p.name for p in folder.iterdir()})
    found = f"holds {', '.join(others)} files but" if others else "is empty:"
    return (f"{folder}: {found} no .png frames (KITTI raw frames are lowercase .png); "
            f"camera {cam} of this drive left out")


def _too_short(images: list[Path]) -> str:
    """Why a sequence cannot be prepared ('' if it can): a numbering gap or < 5 frames."""
    if len(images) < MIN_FRAMES:
        return f"{images[0].parent}: {len(images)} frames, expected at least {MIN_FRAMES}"
    return _gap(images)


def _raw_job(drive: Path, cam: int, calib: raw.RawCalib, out: Path, size: tuple[int, int],
             static: set[tuple[str, int]]) -> _Job | None:
    """The job for camera `cam` of a raw drive, with its ground truth; None if no frames."""
    images = raw.image_paths(drive, cam)
    if not images:
        return None
    name = f"{drive.name}_{cam:02d}"
    job = _Job(name=name, images=images, K=calib.K(cam), out_dir=out / name, size=size,
               K_from=f"{drive.parent / 'calib_cam_to_cam.txt'} (P_rect_{cam:02d})")
    if _too_short(images):
        return job
    ids = _frame_ids(images)
    first = ids[0] if ids else 0
    job.static = {fid - first for (d, fid) in static if d == drive.name}
    gt_dir = drive / SYNTHETIC_MARK
    if (gt_dir / f"poses_{cam:02d}.txt").exists():
        job.poses = _poses_from_file(gt_dir / f"poses_{cam:02d}.txt", len(images), job)
    else:
        job.poses = _oxts_poses(drive, ids, calib, cam, job)
    _ground_truth(job, gt_dir, f"depth_{cam:02d}", f"motion_{cam:02d}", ids, "%010d")
    return job


def _oxts_poses(
    drive: Path, ids: list[int] | None, calib: raw.RawCalib, cam: int, job: _Job
) -> np.ndarray | None:
    oxts_dir = drive / "oxts" / "data"
    if not oxts_dir.is_dir() or ids is None:
        job.warnings.append(f"{oxts_dir}: no oxts records; poses left out")
        return None
    paths = [oxts_dir / f"{i:010d}.txt" for i in ids]
    missing = [p for p in paths if not p.exists()]
    if missing:
        job.warnings.append(f"{missing[0]}: oxts record missing; poses left out")
        return None
    try:
        packets = [raw.read_oxts(p) for p in paths]
    except InputError as exc:
        job.warnings.append(f"{exc}; poses left out")
        return None
    return raw.oxts_to_poses(packets, calib, camera=cam)


def prepare_kitti_odometry(
    root: str | Path,
    out: str | Path,
    *,
    sequences: Sequence[str] | str = "00-08",
    size: tuple[int, int] = (128, 416),
    cameras: Sequence[int] = (2,),
    val_fraction: float = 0.1,
    val_sequences: Sequence[str] = (),
    seed: int = VAL_SEED,
    jobs: int = 1,
    test_sequences: str | Path | None = AUTO,
) -> PrepareSummary:
    """Prepare KITTI odometry sequences (`<root>/sequences/NN/image_2`, calib.txt).

    Sequence names are `NN_2` (camera 2) / `NN_3`. Intrinsics from P2 / P3 of calib.txt.
    Poses, T_world_from_cam of that camera: `sequences/NN/egodepth_gt/poses_2.txt` when a
    synthetic world provides it (exact, preferred), else KITTI's `poses/NN.txt` (camera 0)
    moved to camera 2 through P2's offset: T_world_from_cam2 = T_world_from_cam0 @
    inv(T_cam2_from_cam0); the world stays KITTI's (camera 0 at frame 0). Depth / motion
    from `egodepth_gt/depth_2`, `motion_2` when present. Sequences listed in
    `test_sequences` (a file, None, or AUTO: `<root>/test_sequences.txt` when the root
    carries one, as a synthetic world does) are left out even when `sequences` names them;
    real KITTI has no such file: there `sequences` (00-08) keeps 09 and 10 out.
    """
    out, size = _check_common(out, size, val_fraction, jobs)
    refuse_output_inside(out, {"--root": root})
    if isinstance(sequences, str):
        sequences = odo.parse_sequences(sequences)
    for c in cameras:
        if c not in (2, 3):
            raise ValueError(f"cameras: expected 2 and/or 3, got {cameras!r}")
    root = Path(root)
    available = set(odo.list_sequences(root))
    held_out, source = _odometry_test_sequences(root, test_sequences)
    warnings: list[str] = []
    present, excluded = [], []
    for s in sequences:
        if s not in available:
            warnings.append(f"{root / 'sequences' / s}: sequence not found; skipped")
        elif s in held_out:
            excluded.append({"name": s, "reason": "test sequence"})
        else:
            present.append(s)
    if not present and not excluded:
        raise InputError(
            f"{root / 'sequences'}: none of the sequences {', '.join(sequences)} found"
        )
    calibs = {s: odo.read_odometry_calib(root / "sequences" / s / "calib.txt") for s in present}
    jobs_list: list[_Job] = []
    skipped: list[tuple[_Job, SequenceResult]] = []
    for s in present:
        seq_dir = root / "sequences" / s
        for cam in cameras:
            images = odo.image_paths(root, s, cam)
            name = f"{s}_{cam}"
            P = calibs[s][f"P{cam}"]
            job = _Job(name=name, images=images, K=P[:, :3].copy(), out_dir=out / name, size=size,
                       K_from=f"{seq_dir / 'calib.txt'} (P{cam})")
            if not images:
                warnings.append(f"{seq_dir / f'image_{cam}'}: no frames; skipped")
                continue
            reason = _too_short(images)
            if reason:
                skipped.append((job, SequenceResult(name, "skipped", reason=reason)))
                continue
            gt_dir = seq_dir / SYNTHETIC_MARK
            if (gt_dir / f"poses_{cam}.txt").exists():
                job.poses = _poses_from_file(gt_dir / f"poses_{cam}.txt", len(images), job)
            elif (root / "poses" / f"{s}.txt").exists():
                cam0 = _poses_from_file(root / "poses" / f"{s}.txt", len(images), job)
                if cam0 is not None:
                    job.poses = cam0 @ np.linalg.inv(odo.T_cam_from_cam0(P))
            _ground_truth(job, gt_dir, f"depth_{cam}", f"motion_{cam}", _frame_ids(images), "%06d")
            jobs_list.append(job)
    if not jobs_list and not skipped and not excluded:
        raise InputError(f"{root / 'sequences'}: no image_{cameras[0]} frames found")
    all_jobs = jobs_list + [j for j, _ in skipped]
    _check_val_sequences(val_sequences, [j.name for j in all_jobs],
                         [e["name"] for e in excluded])
    _check_orientation(size, all_jobs)
    _check_principal_points(all_jobs)
    results = _run_jobs(jobs_list, jobs, "prepare kitti-odometry")
    return _finish(
        "kitti-odometry", root, out, size, all_jobs, results + [r for _, r in skipped],
        excluded, warnings, val_fraction=val_fraction, val_sequences=val_sequences, seed=seed,
        notes=[f"test sequences: {source}"],
    )


def _odometry_test_sequences(root: Path, choice) -> tuple[set[str], str]:
    """(held-out sequence ids, where they came from) for prepare_kitti_odometry."""
    if choice == AUTO:
        own = root / ROOT_LISTS["test_sequences"]
        if not own.is_file():
            return set(), "none (the root carries no test_sequences.txt; --sequences chooses)"
        choice, source = own, f"{own} (the root's own list)"
    elif choice is None:
        return set(), "none"
    else:
        source = str(choice)
    text = read_text(choice, "a list of odometry sequence ids, one a line")
    return {line.split()[0] for line in text.splitlines() if line.strip()}, source


def read_intrinsics(spec: str | None = None, calib: str | Path | None = None) -> np.ndarray:
    """[3,3] intrinsics from `fx,fy,cx,cy` or a calibration file.

    The file may be: 9 numbers (a 3x3 K), 12 numbers (a 3x4 P), or a KITTI calibration
    file with P_rect_02 (raw calib_cam_to_cam.txt), P2 (odometry calib.txt) or K.
    """
    if (spec is None) == (calib is None):
        raise InputError("give exactly one of --intrinsics fx,fy,cx,cy and --calib FILE")
    if spec is not None:
        try:
            fx, fy, cx, cy = (float(v) for v in spec.split(","))
        except ValueError:
            raise InputError(f"--intrinsics {spec!r}: expected fx,fy,cx,cy (4 numbers)") from None
        K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]], dtype=np.float64)
        return raw.check_projection(K, f"--intrinsics {spec!r}", "fx,fy,cx,cy")
    path = Path(calib)
    if not path.is_file():
        raise InputError(f"{path}: calibration file not found")
    text = read_text(path, "a 3x3 K, a 3x4 P or a KITTI calibration file")
    if ":" in text:
        values = raw.read_calib_file(path)
        for key in ("P_rect_02", "P2", "K", "P"):
            v = values.get(key)
            if isinstance(v, np.ndarray) and v.size in (9, 12):
                return raw.check_projection(v.reshape(3, -1)[:, :3].copy(), path, key)
        raise InputError(f"{path}: expected a key P_rect_02, P2 or K with 9 or 12 numbers")
    try:
        v = np.array([float(x) for x in text.split()])
    except ValueError:
        v = np.array([])
    if v.size not in (9, 12):
        raise InputError(f"{path}: expected 9 numbers (3x3 K) or 12 numbers (3x4 P)")
    return raw.check_projection(v.reshape(3, -1)[:, :3].copy(), path, "K")


def prepare_images(
    folder: str | Path,
    out: str | Path,
    *,
    intrinsics: np.ndarray,
    size: tuple[int, int] = (128, 416),
    val_fraction: float = 0.1,
    val_sequences: Sequence[str] = (),
    seed: int = VAL_SEED,
    jobs: int = 1,
    intrinsics_from: str = "intrinsics",
) -> PrepareSummary:
    """Prepare a user's own video frames: a folder of images (sorted names = time order).

    If `folder` holds images, it is one sequence named after it; otherwise each subfolder
    holding images is a sequence. intrinsics: [3,3] K of the images as they are on disk;
    intrinsics_from: where it came from (a file, --intrinsics), for messages.
    No ground truth.
    """
    out, size = _check_common(out, size, val_fraction, jobs)
    refuse_output_inside(out, {"--folder": folder})
    K = np.asarray(intrinsics, dtype=np.float64)
    if K.shape != (3, 3):
        raise ValueError(f"intrinsics: expected [3,3], got {list(K.shape)}")
    if not np.isfinite(K).all() or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise ValueError(f"intrinsics: expected finite values and fx, fy > 0, got {K.tolist()}")
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"{folder}: image folder not found")

    def images_in(d: Path) -> list[Path]:
        return sorted(p for p in d.iterdir() if p.suffix.lower() in IMAGE_EXTENSIONS)

    groups = [(folder.name, images_in(folder))]
    if not groups[0][1]:
        groups = [(d.name, images_in(d)) for d in sorted(folder.iterdir()) if d.is_dir()]
        groups = [g for g in groups if g[1]]
    if not groups:
        raise InputError(f"{folder}: no images found (expected {', '.join(IMAGE_EXTENSIONS)})")
    jobs_list, skipped = [], []
    for name, images in groups:
        job = _Job(name=name, images=images, K=K, out_dir=out / name, size=size,
                   K_from=intrinsics_from)
        if len(images) < MIN_FRAMES:
            reason = f"{images[0].parent}: {len(images)} frames, expected at least {MIN_FRAMES}"
            skipped.append((job, SequenceResult(name, "skipped", reason=reason)))
        else:
            jobs_list.append(job)
    all_jobs = jobs_list + [j for j, _ in skipped]
    _check_val_sequences(val_sequences, [j.name for j in all_jobs])
    _check_orientation(size, all_jobs)
    _check_principal_points(all_jobs)
    results = _run_jobs(jobs_list, jobs, "prepare images")
    return _finish(
        "images", folder, out, size, all_jobs, results + [r for _, r in skipped], [], [],
        val_fraction=val_fraction, val_sequences=val_sequences, seed=seed,
    )
