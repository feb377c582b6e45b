"""`egodepth prepare kitti-raw|kitti-odometry --check`: what a KITTI root holds for training
and for evaluation, and what is missing, one line each. Read only: nothing is written.

What each use needs (the same readers and refusals as prepare, eval-depth and eval-pose):

- KITTI raw, training (prepare kitti-raw): per date folder the three calib_*.txt; per
  training drive (not an Eigen test scene) image_02/data and image_03/data, at least 5
  frames without a gap, a principal point inside the frames. Not needed, reported as
  warnings: image_0X/timestamps.txt (infer's TUM times), oxts/data (prepare then leaves the
  drive's poses out).
- KITTI raw, eval-depth: the Eigen test files (the root's own test_files_eigen.txt, which a
  synthetic world carries, else the 697 shipped with egodepth), each its image_02 frame,
  its velodyne_points/data scan and its date's calibration.
- KITTI odometry, training (prepare kitti-odometry --sequences, 00-08): per sequence
  image_2 (or the --cameras), calib.txt; times.txt is a warning.
- KITTI odometry, eval-pose (09 and 10, or the root's own test_sequences.txt): image_2,
  calib.txt, times.txt and poses/NN.txt with one pose and one time per frame; poses/NN.txt
  of the training sequences too (KITTI publishes 00-10), for eval-pose --sequences NN.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from PIL import Image

from egodepth.data import kitti_odometry as odo
from egodepth.data import kitti_raw as raw
from egodepth.errors import InputError

FIRST_MISSING = 3  # missing Eigen test files named in the report
RAW_CALIB = ("calib_cam_to_cam.txt", "calib_velo_to_cam.txt", "calib_imu_to_velo.txt")
ODOMETRY_EVAL = ("09", "10")  # eval-pose's default --sequences


@dataclass
class CheckReport:
    """What a root holds (`found`), what blocks a use (`problems`: (use, line)) and what is
    missing without blocking one (`warnings`); `uses` in the order they are summarised."""

    root: Path
    source: str  # "KITTI raw" / "KITTI odometry"
    uses: tuple[str, ...]
    found: list[str] = field(default_factory=list)
    problems: list[tuple[str, str]] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    counts: dict[str, str] = field(default_factory=dict)  # use -> what is ready, for the summary

    def problem(self, use: str, line: str) -> None:
        self.problems.append((use, line))

    def ready(self, use: str) -> bool:
        return not any(u == use for u, _ in self.problems)

    @property
    def ok(self) -> bool:
        return not self.problems

    def lines(self) -> list[str]:
        """The report: present, missing (per use) and warning lines, then the summary."""
        out = [f"present: {line}" for line in self.found]
        out += [f"missing for {use}: {line}" for use, line in self.problems]
        out += [f"warning: {line}" for line in self.warnings]
        parts = []
        for use in self.uses:
            n = sum(u == use for u, _ in self.problems)
            state = "ready" if not n else f"NOT ready ({n} problem{'s' * (n != 1)})"
            detail = self.counts.get(use)
            parts.append(f"{use} {state}" + (f", {detail}" if detail else ""))
        out.append(
            f"{self.root} ({self.source}, checked, nothing written): " + "; ".join(parts)
            + f"; {len(self.warnings)} warning{'s' * (len(self.warnings) != 1)}"
        )
        return out


def _frame_size(path: Path) -> tuple[int, int] | None:
    """(width, height) of an image from its header, None if it cannot be read."""
    try:
        with Image.open(path) as img:
            return img.size
    except (OSError, SyntaxError, ValueError):
        return None


def _frames_problem(images: list[Path], folder: Path, K, K_from: str) -> str:
    """Why prepare could not use these frames ('' if it can): none, too few, a gap, an
    unreadable first frame, a principal point outside them."""
    from egodepth.data.prepare import _too_short

    if not images:
        if not folder.is_dir():
            return f"{folder}: not found"
        return f"{folder}: no .png frames"
    reason = _too_short(images)
    if reason:
        return reason
    size = _frame_size(images[0])
    if size is None:
        return f"{images[0]}: cannot be read as an image"
    try:
        raw.check_principal_point(K, size, K_from, folder)
    except InputError as exc:
        return str(exc)
    return ""


def check_kitti_raw(root: str | Path, *, cameras=(2, 3), test_scenes="auto") -> CheckReport:
    """Check a KITTI raw root for prepare kitti-raw (training) and eval-depth."""
    from egodepth.data.prepare import _split_list
    from egodepth.evaluation.depth import load_file_list
    from egodepth.splits import read_test_scenes

    root = Path(root)
    report = CheckReport(root, "KITTI raw", ("training", "eval-depth"))
    if not root.is_dir():
        report.problem("training", f"{root}: KITTI raw root folder not found")
        report.problem("eval-depth", f"{root}: KITTI raw root folder not found")
        return report
    drives = raw.list_drives(root)
    if not drives:
        report.problem("training", f"{root}: no drives (expected DATE/DATE_drive_NNNN_sync)")
    scenes = _split_list(root, test_scenes, "test_scenes", read_test_scenes, drives)

    calibs: dict[Path, raw.RawCalib | str] = {}  # date folder -> calibration or its error

    def calib(date_dir: Path) -> raw.RawCalib | str:
        if date_dir not in calibs:
            try:
                calibs[date_dir] = raw.read_raw_calib(date_dir)
            except InputError as exc:
                calibs[date_dir] = str(exc)
        return calibs[date_dir]

    training = []
    for drive in drives:
        if drive.name.removesuffix("_sync") in scenes.entries and scenes.applies(drive):
            report.found.append(f"{drive.relative_to(root)}: Eigen test scene (eval-depth only)")
        else:
            training.append(drive)
    for date_dir in sorted({d.parent for d in training}):
        c = calib(date_dir)
        if isinstance(c, str):
            report.problem("training", c)
        else:
            report.found.append(f"{date_dir.name}: {', '.join(RAW_CALIB)}")
    sequences = 0
    for drive in training:
        c = calib(drive.parent)
        have = []
        for cam in cameras:
            folder = drive / f"image_{cam:02d}" / "data"
            images = raw.image_paths(drive, cam)
            K = c.K(cam) if not isinstance(c, str) else None
            why = _frames_problem(
                images, folder, K, f"{drive.parent / 'calib_cam_to_cam.txt'} (P_rect_{cam:02d})"
            ) if K is not None or not images else ""
            if why:
                report.problem("training", why)
                continue
            sequences += K is not None
            have.append(f"image_{cam:02d} {len(images)} frames")
            stamps = drive / f"image_{cam:02d}" / "timestamps.txt"
            if not stamps.is_file():
                report.warnings.append(f"{stamps}: not found (not needed by prepare; infer's "
                                       "TUM times are frame indices without it)")
        oxts = raw.oxts_paths(drive)
        first = raw.image_paths(drive, cameras[0]) or raw.image_paths(drive, 2)
        if not oxts:
            report.warnings.append(f"{drive / 'oxts' / 'data'}: no oxts records (prepare "
                                   "leaves this drive's poses out; training runs without them)")
        elif first and len(oxts) < len(first):
            report.warnings.append(f"{drive / 'oxts' / 'data'}: {len(oxts)} records for "
                                   f"{len(first)} frames (prepare leaves the poses out)")
        else:
            have.append(f"oxts {len(oxts)}")
        velo = raw.velodyne_paths(drive)
        have.append(f"velodyne {len(velo)}" if velo else "no velodyne (eval-depth only)")
        if have:
            report.found.append(f"{drive.relative_to(root)}: {', '.join(have)}")
    if drives and not training:
        report.problem("training", f"{root}: every drive is an Eigen test scene "
                       f"({scenes.source}); nothing to train on")
    report.counts["training"] = f"{len(training)} drive{'s' * (len(training) != 1)}, " \
        f"{sequences} sequence{'s' * (sequences != 1)}"

    own = root / "test_files_eigen.txt"
    files = own if own.is_file() else None
    listed = f"{own} (the root's own list)" if files else "the shipped Eigen list"
    try:
        frames = load_file_list(files)
    except InputError as exc:
        report.problem("eval-depth", str(exc))
        return report
    images = [f for f in frames if f.image_path(root).is_file()]
    scans = [f for f in frames if f.velo_path(root).is_file()]
    n = len(frames)
    report.found.append(f"Eigen test files ({listed}, {n}): {len(images)} images, "
                        f"{len(scans)} velodyne scans")
    for what, have, path in (("images", images, lambda f: f.image_path(root)),
                             ("velodyne scans", scans, lambda f: f.velo_path(root))):
        if len(have) < n:
            kept = set(map(id, have))
            missing = [str(path(f).relative_to(root)) for f in frames if id(f) not in kept]
            report.problem(
                "eval-depth", f"Eigen test {what}: {len(have)} of {n} present ({listed}); "
                f"first missing: {', '.join(missing[:FIRST_MISSING])}"
            )
    for date in sorted({f.date for f in frames if f.image_path(root).is_file()}):
        c = calib(root / date)
        if isinstance(c, str) and (root / date) not in {d.parent for d in training}:
            report.problem("eval-depth", c)  # a training date's error is listed once above
    both = len(set(map(id, images)) & set(map(id, scans)))
    report.counts["eval-depth"] = f"{both} of {n} test frames"
    return report


def check_kitti_odometry(root: str | Path, *, sequences="00-08", cameras=(2,),
                         test_sequences="auto") -> CheckReport:
    """Check a KITTI odometry root for prepare kitti-odometry (training) and eval-pose."""
    from egodepth.data.prepare import _odometry_test_sequences
    from egodepth.evaluation.pose import check_gt_poses

    root = Path(root)
    report = CheckReport(root, "KITTI odometry", ("training", "eval-pose"))
    seq_root = root / "sequences"
    if not seq_root.is_dir():
        for use in report.uses:
            report.problem(use, f"{seq_root}: KITTI odometry 'sequences' folder not found")
        return report
    held_out, _ = _odometry_test_sequences(root, test_sequences)
    if isinstance(sequences, str):
        sequences = odo.parse_sequences(sequences)
    train = [s for s in sequences if s not in held_out]
    own_list = bool(held_out)  # a synthetic world's (or the given) test sequences
    evals = sorted(held_out) if own_list else list(ODOMETRY_EVAL)

    def calib(s: str, use: str) -> dict | None:
        try:
            return odo.read_odometry_calib(seq_root / s / "calib.txt")
        except InputError as exc:
            report.problem(use, str(exc))
            return None

    def frames(s: str, cam: int, use: str, c: dict | None) -> list[Path] | None:
        images = odo.image_paths(root, s, cam)
        folder = seq_root / s / f"image_{cam}"
        K = c[f"P{cam}"][:, :3] if c is not None else None
        why = _frames_problem(images, folder, K, f"{seq_root / s / 'calib.txt'} (P{cam})") \
            if K is not None or not images else ""
        if why:
            report.problem(use, why)
            return None
        return images

    ready_train = 0
    for s in train:
        if not (seq_root / s).is_dir():
            report.problem("training", f"{seq_root / s}: sequence not found")
            continue
        c = calib(s, "training")
        have = ["calib.txt"] if c is not None else []
        for cam in cameras:
            images = frames(s, cam, "training", c)
            if images is not None:
                have.append(f"image_{cam} {len(images)} frames")
                ready_train += c is not None
        if not (seq_root / s / "times.txt").is_file():
            report.warnings.append(f"{seq_root / s / 'times.txt'}: not found (not needed by "
                                   f"prepare; eval-pose --sequences {s} needs it)")
        pose_file = root / "poses" / f"{s}.txt"
        if pose_file.is_file():
            have.append(f"poses/{s}.txt")
        elif not own_list:  # KITTI's ground truth covers 00-10
            report.problem("eval-pose", f"{pose_file}: not found (KITTI's ground truth for "
                           f"00-10; eval-pose --sequences {s} needs it, prepare leaves the "
                           "poses out)")
        if have:
            report.found.append(f"sequences/{s}: {', '.join(have)}")
    report.counts["training"] = f"{ready_train} of {len(train) * len(cameras)} sequences " \
        f"({', '.join(train) or 'none'})"

    ready_eval = 0
    for s in evals:
        if not (seq_root / s).is_dir():
            report.problem("eval-pose", f"{seq_root / s}: sequence not found")
            continue
        c = calib(s, "eval-pose")
        images = frames(s, 2, "eval-pose", c)
        if images is None or c is None:
            continue
        pose_file, times_file = root / "poses" / f"{s}.txt", seq_root / s / "times.txt"
        try:
            gt = odo.read_poses(pose_file)
            check_gt_poses(gt, pose_file)
            times = odo.read_times(times_file)
        except InputError as exc:
            report.problem("eval-pose", str(exc))
            continue
        if len(gt) != len(images) or len(times) != len(images):
            report.problem("eval-pose", f"sequences/{s}: {len(images)} frames, {len(gt)} poses "
                           f"({pose_file.name}), {len(times)} times (expected one each a frame)")
            continue
        ready_eval += 1
        report.found.append(f"sequences/{s} (eval-pose): image_2 {len(images)} frames, "
                            f"calib.txt, times.txt, poses/{s}.txt")
    report.counts["eval-pose"] = f"{ready_eval} of {len(evals)} sequences ({', '.join(evals)})"
    return report
