"""`synthesize`: render drives of the synthetic world and write them as KITTI raw/odometry."""

from __future__ import annotations

import json
import shutil
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from egodepth.errors import InputError
from egodepth.paths import output_dir
from egodepth.synth import render as R
from egodepth.synth import trajectory as tr
from egodepth.synth import writers as wr
from egodepth.synth.calib import kitti_rig
from egodepth.synth.pace import pace_pixels, pace_vehicles
from egodepth.synth.world import Traffic, build_world

LAYOUTS = ("raw", "odometry", "both")
# SfMLearner never uses a frame where the car stands as a training target (the warp is the
# identity, whatever the depth). The world lists its own: camera 2 moving under 5 cm to and
# from its neighbours, i.e. below 0.5 m/s at 10 Hz, which marks the trajectory's stops.
STATIC_STEP_M = 0.05


@dataclass
class SynthSummary:
    """What `synthesize` wrote. Paths are absolute; `drives` are raw folder names
    (`2011_09_26_drive_0001_sync`), `sequences` odometry ids (`00`); drive i and
    sequence i are the same rendering."""

    out: Path
    layout: str
    raw_root: Path | None
    odometry_root: Path | None
    drives: list[str] = field(default_factory=list)
    sequences: list[str] = field(default_factory=list)
    test_drives: list[str] = field(default_factory=list)  # `2011_09_26_drive_NNNN`
    test_sequences: list[str] = field(default_factory=list)
    test_files: Path | None = None  # raw: Eigen-style test_files_eigen.txt
    test_scenes: Path | None = None  # raw: test_scenes_eigen.txt (prepare reads it from the root)
    static_frames: Path | None = None  # raw: static_frames.txt, frames where the car is still
    static_count: int = 0
    test_sequence_list: Path | None = None  # odometry: test_sequences.txt (prepare reads it)
    frames: int = 0
    size: tuple[int, int] = (416, 128)
    seed: int = 0
    stereo: bool = True
    velodyne: bool = True
    preview: Path | None = None
    # only in worlds with traffic options (a default world's summary is what it always was)
    traffic: dict | None = None
    trajectory_starts: list[int] | None = None  # first pose of each drive in the file
    # only where the scans were rendered for the held-out drives alone ("test")
    velodyne_drives: str | None = None

    def to_json(self) -> dict:
        d = asdict(self)
        for k in ("traffic", "trajectory_starts", "velodyne_drives"):
            if d[k] is None:
                del d[k]
        for k, v in d.items():
            if isinstance(v, Path):
                d[k] = str(v.relative_to(self.out)) if v != self.out else "."
        d["out"] = "."
        d["size"] = list(self.size)
        return d


def _test_drives(drives: int, test_drives: Sequence[int] | None) -> set[int]:
    """The held-out drive indices: the last quarter by default, else `test_drives` checked."""
    if test_drives is None:
        n_test = 0 if drives < 2 else max(1, drives // 4)
        return set(range(drives - n_test, drives))
    held = {int(d) for d in test_drives}
    if not held or not held <= set(range(drives)) or len(held) == drives:
        shown = ",".join(str(d) for d in test_drives)  # as typed after --test-drives
        raise InputError(f"--test-drives {shown}: expected drive indices in 0..{drives - 1}, "
                         "leaving at least one drive to train on")
    return held


def _check(layout, drives, frames, size, supersample, velo_azimuth_step):
    if layout not in LAYOUTS:
        raise ValueError(f"layout: expected one of {LAYOUTS}, got {layout!r}")
    if drives < 1:
        raise ValueError(f"drives: expected >= 1, got {drives}")
    if frames < 1:
        raise ValueError(f"frames: expected >= 1, got {frames}")
    if len(size) != 2 or min(size) < 8:
        raise ValueError(f"size: expected (W, H) with W, H >= 8, got {size}")
    if supersample < 1:
        raise ValueError(f"supersample: expected >= 1, got {supersample}")
    if not 0 < velo_azimuth_step <= 10:
        raise ValueError(f"velo_azimuth_step: expected in (0, 10] degrees, got {velo_azimuth_step}")


def synthesize(
    out: Path,
    *,
    layout: str = "raw",
    drives: int = 4,
    frames: int = 200,
    size: tuple[int, int] = (416, 128),
    seed: int = 0,
    trajectory: Path | None = None,
    stereo: bool = True,
    force: bool = False,
    progress: bool = False,
    velodyne: bool = True,
    velo_azimuth_step: float = 0.08,
    depth_png: bool = False,
    supersample: int = 1,
    preview: bool = False,
    threads: int = 1,
    test_drives: Sequence[int] | None = None,
    traffic: Traffic | None = None,
    velodyne_drives: str = "all",
) -> SynthSummary:
    """Render `drives` drives of `frames` frames at `size` = (W, H) and write them.

    layout "raw" writes the KITTI raw layout in `out`, "odometry" the odometry layout in
    `out`, "both" writes `out/raw` and `out/odometry` from the same renderings.
    trajectory: a KITTI odometry poses file to drive along (drive i starts at pose
    i * frames, or where the file is too short for that, the drives' starts are spread
    evenly over it: `trajectory_start`); default procedural. stereo: render cameras 2 and
    3 (KITTI raw has both; False renders camera 2 only). velo_azimuth_step: degrees
    between velodyne firings (KITTI 0.08; coarser makes tiny test worlds fast).
    Deterministic in `seed`.
    test_drives: 0-based drive indices (= odometry sequence numbers) held out as the test
    split; default the last quarter (at least one when drives >= 2). Each drive is drawn from
    its own generator, so drive d is the same whatever the number of drives: an 8-drive
    world holding out drive 3 tests on the 4-drive world's test drive with 7 to train on.
    traffic: world.Traffic options (default Traffic(): the traffic every world had; other
    options draw from the generator [seed, drive, 7], never the drive's own). With
    traffic.pace_mask, egodepth_gt/pace_0C masks mark the vehicles moving with the camera.
    velodyne_drives: "all", or "test" for the held-out drives only, the ones eval-depth
    scores: the scans are 217 MB and about half the render time of a 100-frame drive, and
    the training drives' are read by nothing (demo, reproduce); every other file is the same.
    threads: torch intra-op threads while rendering (restored afterwards); the per-tile
    tensors are small: two threads gain about 10 % on an idle 2-core machine and lose up to
    10x when another job holds a core, so one is the default.
    Raises InputError when `out` is a non-empty folder and not `force`, or the trajectory
    file is unreadable or too short; in both cases before anything is written or removed.
    """
    import torch

    previous = torch.get_num_threads()
    torch.set_num_threads(max(1, int(threads)))
    try:
        return _synthesize(out, layout=layout, drives=drives, frames=frames, size=size,
                           seed=seed, trajectory=trajectory, stereo=stereo, force=force,
                           progress=progress, velodyne=velodyne,
                           velo_azimuth_step=velo_azimuth_step, depth_png=depth_png,
                           supersample=supersample, preview=preview, test_drives=test_drives,
                           traffic=Traffic() if traffic is None else traffic,
                           velodyne_drives=velodyne_drives)
    finally:
        torch.set_num_threads(previous)


def _synthesize(out, *, layout, drives, frames, size, seed, trajectory, stereo, force,
                progress, velodyne, velo_azimuth_step, depth_png, supersample, preview,
                test_drives, traffic, velodyne_drives):
    out = Path(out)
    _check(layout, drives, frames, tuple(size), supersample, velo_azimuth_step)
    held_out = _test_drives(drives, test_drives)
    size = (int(size[0]), int(size[1]))
    if out.exists() and not out.is_dir():
        raise InputError(f"{out}: exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not force:
        raise InputError(f"{out}: folder is not empty (use --force to overwrite)")
    # Read the trajectory before --force clears anything: a bad file must cost nothing.
    file_poses = None
    if trajectory is not None:
        file_poses = tr.read_kitti_poses(trajectory)
        if len(file_poses) < frames:
            raise InputError(f"{trajectory}: has {len(file_poses)} poses, need {frames}")
    if force and out.is_dir():
        _clear_own(out)
    output_dir(out)  # a read-only parent: one line, and no traceback
    if layout == "both":
        raw_root, odo_root = out / "raw", out / "odometry"
    else:
        raw_root = out if layout == "raw" else None
        odo_root = out if layout == "odometry" else None

    # What this run will write, before it writes it: a killed render leaves a world that a
    # later --force (demo's and reproduce's resume) can still clear without touching
    # anything else; the complete summary replaces it at the end.
    planned = {"out": ".", "layout": layout, "in_progress": True,
               "raw_root": _rel(raw_root, out), "odometry_root": _rel(odo_root, out),
               "drives": [f"{wr.DATE}_drive_{d + 1:04d}_sync" for d in range(drives)],
               "sequences": [f"{d:02d}" for d in range(drives)]}
    wr.write_text(out / "synth_summary.json", json.dumps(planned, indent=2) + "\n")

    rig = kitti_rig(size)
    cams = (2, 3) if stereo else (2,)
    summary = SynthSummary(out=out.resolve(), layout=layout, raw_root=_abs(raw_root),
                           odometry_root=_abs(odo_root), frames=frames, size=size, seed=seed,
                           stereo=stereo, velodyne=velodyne)
    if velodyne_drives not in ("all", "test"):
        raise ValueError(f"velodyne_drives: expected all or test, got {velodyne_drives!r}")
    if velodyne and velodyne_drives != "all":
        summary.velodyne_drives = velodyne_drives
    if not traffic.is_default:
        summary.traffic = asdict(traffic)
    if file_poses is not None and not traffic.is_default:
        summary.trajectory_starts = [trajectory_start(d, drives, frames, len(file_poses))
                                     for d in range(drives)]
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=drives * frames, desc="synth", unit="frame")
    preview_frames = []
    static_lines: list[str] = []
    for d in range(drives):
        rng = np.random.default_rng([seed, d])
        if file_poses is None:
            T_imu = tr.procedural_trajectory(frames, rng)
        else:
            start = trajectory_start(d, drives, frames, len(file_poses))
            T_imu = tr.trajectory_from_kitti_poses(file_poses, rig.T_cam_from_imu(0), start,
                                                   frames)
        world = build_world(T_imu, rng, traffic, None if traffic.is_default
                            else np.random.default_rng([seed, d, 7]))
        T_cam = {c: T_imu @ np.linalg.inv(rig.T_cam_from_imu(c)) for c in (0, 2, 3)}
        pace = {c: pace_vehicles(world, T_cam[c]) for c in cams} if traffic.pace_mask else None
        T_velo = T_imu @ np.linalg.inv(rig.T_velo_from_imu)
        drive = f"{wr.DATE}_drive_{d + 1:04d}_sync"
        seq = f"{d:02d}"
        summary.drives.append(drive)
        summary.sequences.append(seq)
        static_lines += [f"{wr.DATE} {drive} {f:010d}\n" for f in static_frame_ids(T_cam[2])]
        if d in held_out:
            summary.test_drives.append(drive[:-5])
            summary.test_sequences.append(seq)
        raw_dir = raw_root / wr.DATE / drive if raw_root is not None else None
        scans = velodyne and (velodyne_drives == "all" or d in held_out)
        odo_dir = odo_root / "sequences" / seq if odo_root is not None else None
        for f in range(frames):
            prims = world.primitives(f)
            for c in cams:
                view = R.render_camera(world, f, T_cam[c][f], rig.K, size, prims=prims,
                                       supersample=supersample)
                png = wr.png_bytes(wr.to_uint8(view.image))
                mask = wr.png_bytes(np.where(view.motion, 255, 0).astype(np.uint8))
                if pace is not None:
                    with_cam = pace_pixels(world, f, T_cam[c][f], rig.K, view.depth,
                                           view.motion, pace[c][:, f], supersample)
                    mask = (mask, wr.png_bytes(np.where(with_cam, 255, 0).astype(np.uint8)))
                if raw_dir is not None:
                    _write_gt(raw_dir / "egodepth_gt", f"{f:010d}", f"_0{c}", view, mask,
                              depth_png)
                    wr.atomic_write(raw_dir / f"image_0{c}" / "data" / f"{f:010d}.png", png)
                if odo_dir is not None:
                    _write_gt(odo_dir / "egodepth_gt", f"{f:06d}", f"_{c}", view, mask,
                              depth_png)
                    wr.atomic_write(odo_dir / f"image_{c}" / f"{f:06d}.png", png)
                if c == 2 and d == 0 and preview and f in _preview_ids(frames):
                    preview_frames.append(view)
            if raw_dir is not None and scans:
                pts = R.render_velodyne(world, f, T_velo[f], prims=prims,
                                        azimuth_step_deg=velo_azimuth_step)
                wr.atomic_write(raw_dir / "velodyne_points" / "data" / f"{f:010d}.bin",
                                wr.velodyne_bytes(pts))
            if bar is not None:
                bar.update(1)
        oxts = tr.poses_to_oxts(T_imu)
        if raw_dir is not None:
            for f in range(frames):
                wr.write_text(raw_dir / "oxts" / "data" / f"{f:010d}.txt",
                              wr.oxts_line(oxts[f]) + "\n")
            wr.write_text(raw_dir / "oxts" / "dataformat.txt", wr.OXTS_DATAFORMAT)
            wr.write_text(raw_dir / "oxts" / "timestamps.txt", wr.timestamps_text(frames))
            for c in cams:
                wr.write_text(raw_dir / f"image_0{c}" / "timestamps.txt",
                              wr.timestamps_text(frames))
                rel = np.linalg.inv(T_cam[c][0]) @ T_cam[c]
                wr.write_text(raw_dir / "egodepth_gt" / f"poses_0{c}.txt", wr.poses_text(rel))
            if scans:
                vdir = raw_dir / "velodyne_points"
                wr.write_text(vdir / "timestamps.txt", wr.timestamps_text(frames))
                wr.write_text(vdir / "timestamps_start.txt", wr.timestamps_text(frames, -0.05))
                wr.write_text(vdir / "timestamps_end.txt", wr.timestamps_text(frames, 0.05))
        if odo_dir is not None:
            wr.write_text(odo_dir / "calib.txt", wr.odometry_calib_text(rig))
            wr.write_text(odo_dir / "times.txt", wr.times_text(frames))
            for c in cams:
                rel = np.linalg.inv(T_cam[c][0]) @ T_cam[c]
                wr.write_text(odo_dir / "egodepth_gt" / f"poses_{c}.txt", wr.poses_text(rel))
            rel0 = np.linalg.inv(T_cam[0][0]) @ T_cam[0]
            wr.write_text(odo_root / "poses" / f"{seq}.txt", wr.poses_text(rel0))
    if bar is not None:
        bar.close()
    if odo_root is not None:
        summary.test_sequence_list = (odo_root / "test_sequences.txt").resolve()
        wr.write_text(summary.test_sequence_list,
                      "".join(q + "\n" for q in summary.test_sequences))
    if raw_root is not None:
        date_dir = raw_root / wr.DATE
        wr.write_text(date_dir / "calib_cam_to_cam.txt", wr.calib_cam_to_cam_text(rig))
        wr.write_text(date_dir / "calib_velo_to_cam.txt", wr.calib_velo_to_cam_text())
        wr.write_text(date_dir / "calib_imu_to_velo.txt", wr.calib_imu_to_velo_text())
        lines = [f"{wr.DATE}/{t}_sync/image_02/data/{f:010d}.png\n"
                 for t in summary.test_drives for f in range(frames)]
        summary.test_files = (raw_root / "test_files_eigen.txt").resolve()
        summary.test_scenes = (raw_root / "test_scenes_eigen.txt").resolve()
        wr.write_text(summary.test_files, "".join(lines))
        wr.write_text(summary.test_scenes, "".join(t + "\n" for t in summary.test_drives))
        summary.static_frames = (raw_root / "static_frames.txt").resolve()
        summary.static_count = len(static_lines)
        wr.write_text(summary.static_frames, "".join(static_lines))
    if preview_frames:
        from egodepth.synth.preview import contact_sheet

        summary.preview = (out / "synth_preview.png").resolve()
        wr.write_png(summary.preview, contact_sheet(preview_frames))
    wr.write_text(out / "synth_summary.json", json.dumps(summary.to_json(), indent=2) + "\n")
    return summary


def trajectory_start(drive: int, drives: int, frames: int, n_poses: int) -> int:
    """First pose of `drive` in a poses file of n_poses: drive * frames, back-to-back
    stretches, while the file holds all the drives; where it is shorter, the starts are
    spread evenly from its first pose to its last possible one, so the drives overlap as
    little as the file allows (before, they wrapped around: (drive * frames) mod
    (n_poses - frames + 1), which could start two drives a few poses apart)."""
    if drives * frames <= n_poses:
        return drive * frames
    return int(round(drive * (n_poses - frames) / (drives - 1)))  # drives >= 2 here


def static_frame_ids(T_world_from_cam: np.ndarray) -> list[int]:
    """Frames [F] of a drive where the camera moved under STATIC_STEP_M from the previous
    frame and to the next one (only the one neighbour at either end)."""
    step = np.linalg.norm(np.diff(T_world_from_cam[:, :3, 3], axis=0), axis=1)
    if step.size == 0:
        return []
    before = np.concatenate([step[:1], step])  # frame 0 has no predecessor: use its successor
    after = np.concatenate([step, step[-1:]])
    return np.flatnonzero(np.maximum(before, after) < STATIC_STEP_M).tolist()


def _abs(p: Path | None) -> Path | None:
    return None if p is None else p.resolve()


def _preview_ids(frames: int) -> set[int]:
    return {int(round(x)) for x in np.linspace(0, frames - 1, min(4, frames))}


def _write_gt(gt: Path, name: str, suffix: str, view, mask, depth_png: bool) -> None:
    """mask: the motion PNG's bytes, or (motion, pace) PNG bytes in a world with pace masks."""
    wr.write_npy(gt / f"depth{suffix}" / f"{name}.npy", view.depth)
    if depth_png:
        mm = np.clip(np.round(view.depth * 1000.0), 0, 65535).astype(np.uint16)
        wr.write_png(gt / f"depth{suffix}" / f"{name}.png", mm)
    if isinstance(mask, tuple):
        mask, pace = mask
        wr.atomic_write(gt / f"pace{suffix}" / f"{name}.png", pace)
    wr.atomic_write(gt / f"motion{suffix}" / f"{name}.png", mask)


def _rel(path: Path | None, out: Path) -> str | None:
    return None if path is None else (str(path.relative_to(out)) if path != out else ".")


def _clear_own(out: Path) -> None:
    """--force: remove what the previous synth run into `out` wrote, as its
    synth_summary.json names it, and nothing else (a user's own drives, sequences or notes
    beside it stay); InputError if `out` holds no synth world. Clearing by folder name
    deleted a KITTI root's other drives."""
    summary = out / "synth_summary.json"
    try:
        s = json.loads(summary.read_text())
        drives, sequences = [str(d) for d in s["drives"]], [str(q) for q in s["sequences"]]
    except (OSError, ValueError, KeyError, TypeError):
        raise InputError(f"{out}: holds no world synth wrote (no readable synth_summary.json); "
                         "--force overwrites only a synth world: give an empty or new --out"
                         ) from None
    root = out.resolve()

    def own(rel) -> Path | None:  # a path the summary names, if it lies inside `out`
        if not rel:
            return None
        path = (out / rel).resolve()
        return path if path == root or root in path.parents else None

    def remove(path: Path | None) -> None:  # paths under own()'s, or None
        if path is None:
            return
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path)
        elif path.exists() or path.is_symlink():
            path.unlink()

    raw, odo = own(s.get("raw_root")), own(s.get("odometry_root"))
    if raw is not None:
        date = raw / wr.DATE
        for d in drives:
            remove(date / Path(d).name)
        if date.is_dir() and all(p.name.startswith("calib_") for p in date.iterdir()):
            remove(date)  # nothing but the date's calibration, which synth wrote, is left
    if odo is not None:
        for q in sequences:
            remove(odo / "sequences" / Path(q).name)
            remove(odo / "poses" / f"{Path(q).name}.txt")
    for key in ("test_files", "test_scenes", "static_frames", "test_sequence_list", "preview"):
        remove(own(s.get(key)))
    summary.unlink()
    for folder in ([odo / "sequences", odo / "poses"] if odo else []) + [raw, odo]:
        if folder not in (None, root) and folder.is_dir() and not any(folder.iterdir()):
            folder.rmdir()  # the folders it leaves empty
