"""`egodepth prepare`: KITTI raw / KITTI odometry / an image folder -> the prepared format.

The prepared format is described in `egodepth.data` (train.txt, val.txt, summary.json,
one folder per sequence with frames, cam.txt, poses.txt, depth/, motion/, .done).

What is an error and what is a warning (the CLI's --help says the same):

- InputError (exit 2, nothing written): the root is missing or holds no
  drives/sequences/images; a calibration file is missing, malformed, not UTF-8 text or
  holds a focal length that is not positive and finite; an unreadable split list; bad
  --size / --intrinsics / --calib; a --size in the other order than the source frames
  (portrait for landscape); an output folder prepared at another size; a name in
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
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from PIL import Image

from egodepth import atomic
from egodepth.data import kitti_odometry as odo
from egodepth.data import kitti_raw as raw
from egodepth.errors import InputError
from egodepth.sizes import check_orientation
from egodepth.splits import read_static_frames, read_test_scenes
from egodepth.textfile import read_text

SHIPPED = "shipped"  # use the list shipped in egodepth/splits
# The root's own list (e.g. a synthetic world's) when it carries one, else the shipped one,
# which then skips synthetic drives: their names collide with real KITTI drives.
AUTO = "auto"
ROOT_LISTS = {"test_scenes": "test_scenes_eigen.txt", "static_frames": "static_frames.txt",
              "test_sequences": "test_sequences.txt"}  # the last in an odometry root
SYNTHETIC_MARK = "egodepth_gt"  # a drive folder holding this was rendered by egodepth synth
SNIPPET_RADIUS = 2  # train.txt lists targets with 2 neighbours each side (5-frame snippets)
MIN_FRAMES = 2 * SNIPPET_RADIUS + 1
VAL_SEED = 8964  # SfMLearner's prepare_train_data.py: np.random.seed(8964), p = 0.1
IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".bmp", ".ppm")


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
class PrepareSummary:
    """The result of a prepare run, also written to `<out>/summary.json`."""

    dataset: str
    out: str
    size: tuple[int, int]
    sequences: list[SequenceResult]
    excluded: list[dict[str, str]]  # {"name", "reason"}: left out on purpose (test scenes)
    train: int = 0
    val: int = 0
    static_targets_excluded: int = 0
    warnings: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)  # which split lists were used, and why

    @property
    def prepared(self) -> list[SequenceResult]:
        return [s for s in self.sequences if s.status != "skipped"]

    @property
    def skipped(self) -> list[SequenceResult]:
        return [s for s in self.sequences if s.status == "skipped"]

    def to_dict(self) -> dict:
        return asdict(self)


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


def _check_size(size: Sequence[int]) -> tuple[int, int]:
    if len(size) != 2 or min(size) < 2:
        raise ValueError(f"size: expected (height, width) >= 2, got {size!r}")
    return int(size[0]), int(size[1])


def _load_image(path: Path) -> Image.Image:
    try:
        img = Image.open(path)
        img.load()
    except (OSError, SyntaxError, ValueError) as exc:
        raise InputError(f"{path}: not a readable image ({exc.__class__.__name__})") from None
    return img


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
            img = _load_image(path)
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
        img = img.convert("RGB").resize((w, h), Image.Resampling.BILINEAR)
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


def _held_out(name: str, v: str) -> bool:
    """Whether sequence `name` is `v` or one of its cameras (`v` a drive or sequence id)."""
    return name == v or name.startswith(v + "_")


def _split(
    jobs: list[_Job], results: list[SequenceResult], *, val_fraction: float,
    val_sequences: Sequence[str], seed: int,
) -> tuple[list[str], list[str], int]:
    """(train lines, val lines, static targets left out): SfMLearner's frame-level split."""
    rng = np.random.RandomState(seed)
    train, val = [], []
    static_excluded = 0
    for job, res in sorted(zip(jobs, results, strict=True), key=lambda jr: jr[0].name):
        if res.status == "skipped":
            continue
        whole_val = any(_held_out(job.name, v) for v in val_sequences)
        for t in range(SNIPPET_RADIUS, res.frames - SNIPPET_RADIUS):
            if t in job.static:
                static_excluded += 1
                continue
            # One draw per target whatever the outcome, so holding out a sequence does not
            # reshuffle the split of the others.
            to_val = rng.rand() < val_fraction
            (val if whole_val or to_val else train).append(f"{job.name} {t}")
    return train, val, static_excluded


def _check_prepared(source: Path, results: list[SequenceResult], excluded: list[dict],
                    warnings: list[str]) -> None:
    """InputError unless some sequence is usable: a run that skipped everything failed,
    whatever it wrote on the way (its half-written sequences are redone by the next run)."""
    if any(r.status != "skipped" for r in results):
        return
    if results:
        first = sorted(results, key=lambda r: r.name)[0]
        raise InputError(
            f"{source}: every sequence was skipped ({len(results)}), nothing to train on; "
            f"first, {first.name}: {first.reason}"
        )
    why = (f"all {len(excluded)} left out as {excluded[0]['reason']}s" if excluded
           else warnings[0] if warnings else "nothing found")
    raise InputError(f"{source}: no sequence to prepare ({why})")


def _finish(
    dataset: str,
    source: Path,
    out: Path,
    size: tuple[int, int],
    jobs: list[_Job],
    results: list[SequenceResult],
    excluded: list[dict[str, str]],
    warnings: list[str],
    *,
    val_fraction: float,
    val_sequences: Sequence[str],
    seed: int,
    notes: Sequence[str] = (),
) -> PrepareSummary:
    """Targets -> train.txt / val.txt, summary.json; InputError (and none of the three
    written) when nothing was prepared or no target is left to train on."""
    _check_prepared(source, results, excluded, warnings)
    train, val, static_excluded = _split(jobs, results, val_fraction=val_fraction,
                                         val_sequences=val_sequences, seed=seed)
    if not train:
        raise InputError(
            f"{out / 'train.txt'}: would be empty ({len(val)} targets all in val.txt); "
            "expected a smaller --val-fraction or fewer --val-sequences"
        )
    summary = PrepareSummary(
        dataset=dataset,
        out=str(out),
        size=size,
        sequences=results,
        excluded=excluded,
        train=len(train),
        val=len(val),
        static_targets_excluded=static_excluded,
        warnings=warnings + [f"{r.name}: {w}" for r in results for w in r.warnings],
        notes=list(notes),
    )
    atomic.write_text(out / "train.txt", "".join(line + "\n" for line in train))
    atomic.write_text(out / "val.txt", "".join(line + "\n" for line in val))
    atomic.write_text(out / "summary.json", json.dumps(summary.to_dict(), indent=2) + "\n")
    return summary


def _prepared_sizes(out: Path) -> list[tuple[Path, tuple[int, int]]]:
    """(file, (H, W)) of what an earlier run wrote to `out`: summary.json, then each .done."""
    found = []
    for path in [out / "summary.json", *sorted(out.glob("*/.done"))]:
        try:
            h, w = json.loads(read_text(path, "JSON"))["size"]
            found.append((path, (int(h), int(w))))
        except (InputError, ValueError, KeyError, TypeError):
            continue  # absent, damaged or from before sizes were recorded: nothing to compare
    return found


def _check_output(out: Path, size: tuple[int, int]) -> None:
    """InputError when `out` holds frames of another size: finished sequences are kept as
    they are, so resuming there would mix sizes under a summary.json naming one."""
    if not out.is_dir():
        return
    for path, (h0, w0) in _prepared_sizes(out):
        if (h0, w0) != size:
            raise InputError(
                f"{out}: already prepared at {w0}x{h0} ({path.relative_to(out)}), asked for "
                f"{size[1]}x{size[0]} (WIDTHxHEIGHT); expected the same --size, another --out "
                "or the folder removed"
            )


def _check_common(out, size, val_fraction, jobs) -> tuple[Path, tuple[int, int]]:
    size = _check_size(size)
    if not 0.0 <= val_fraction <= 1.0:
        raise ValueError(f"val_fraction: expected in [0, 1], got {val_fraction!r}")
    if val_fraction == 1.0:
        raise InputError(
            "--val-fraction 1: every target would go to val.txt and leave train.txt empty "
            "(expected a fraction below 1)"
        )
    if jobs < 1:
        raise ValueError(f"jobs: expected >= 1, got {jobs!r}")
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InputError(f"{out}: exists and is not a folder (expected the output folder)")
    _check_output(out, size)
    return out, size


def _check_val_sequences(val_sequences: Sequence[str], names: Sequence[str],
                         excluded: Sequence[str] = ()) -> None:
    """InputError for a --val-sequences entry that matches no sequence (a typo would leave
    the intended validation drive in train.txt) or for entries holding out every one."""
    if names and val_sequences and all(
        any(_held_out(n, v) for v in val_sequences) for n in names
    ):
        raise InputError(f"--val-sequences {','.join(val_sequences)}: holds out every sequence, "
                         "leaving train.txt empty (expected some left for training)")
    for v in val_sequences:
        if any(_held_out(n, v) for n in names):
            continue
        if any(_held_out(n, v) for n in excluded):
            raise InputError(f"--val-sequences {v}: is a test scene, not prepared at all "
                             "(expected a training sequence or drive)")
        known = sorted(set(names))
        shown = ", ".join(known[:4]) + (", ..." if len(known) > 4 else "")
        raise InputError(f"--val-sequences {v}: no such sequence or drive (expected one of "
                         f"{shown or 'none'})")


def _check_orientation(size: tuple[int, int], jobs: list[_Job]) -> None:
    """InputError when --size is portrait for landscape source frames (or the other way):
    the sign of a size given in the other order (see egodepth.sizes)."""
    h, w = size
    for job in jobs:
        try:
            with Image.open(job.images[0]) as img:
                src_w, src_h = img.size
        except (OSError, SyntaxError, ValueError):
            continue  # reported (and the sequence skipped) when it is prepared
        check_orientation(w, h, src_w, src_h, f"frames in {job.images[0].parent}")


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
    results = _run_jobs(jobs_list, jobs, "prepare kitti-raw")
    return _finish(
        "kitti-raw", root, out, size, all_jobs, results + [r for _, r in skipped], excluded,
        warnings, val_fraction=val_fraction, val_sequences=val_sequences, seed=seed,
        notes=notes,
    )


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
    job = _Job(name=name, images=images, K=calib.K(cam), out_dir=out / name, size=size)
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
            job = _Job(name=name, images=images, K=P[:, :3].copy(), out_dir=out / name, size=size)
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
) -> PrepareSummary:
    """Prepare a user's own video frames: a folder of images (sorted names = time order).

    If `folder` holds images, it is one sequence named after it; otherwise each subfolder
    holding images is a sequence. intrinsics: [3,3] K of the images as they are on disk.
    No ground truth.
    """
    out, size = _check_common(out, size, val_fraction, jobs)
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
        job = _Job(name=name, images=images, K=K, out_dir=out / name, size=size)
        if len(images) < MIN_FRAMES:
            reason = f"{images[0].parent}: {len(images)} frames, expected at least {MIN_FRAMES}"
            skipped.append((job, SequenceResult(name, "skipped", reason=reason)))
        else:
            jobs_list.append(job)
    all_jobs = jobs_list + [j for j, _ in skipped]
    _check_val_sequences(val_sequences, [j.name for j in all_jobs])
    _check_orientation(size, all_jobs)
    results = _run_jobs(jobs_list, jobs, "prepare images")
    return _finish(
        "images", folder, out, size, all_jobs, results + [r for _, r in skipped], [], [],
        val_fraction=val_fraction, val_sequences=val_sequences, seed=seed,
    )
