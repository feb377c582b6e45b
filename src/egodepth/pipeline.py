"""The chain synth -> prepare -> train -> eval-depth / eval-pose, shared by demo and reproduce.

Evaluation goes through the same `eval-depth` / `eval-pose` commands a user runs, so the
numbers in a demo or reproduce report are produced by exactly the published protocols and
land in the same metrics.json files. Every stage reuses its output when it is already
there, so an interrupted demo resumes where it stopped.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from egodepth.errors import InputError

# Test-time rotation refinement of demo and reproduce (eval-pose --refine-steps): Adam steps
# at eval-pose's rate 1e-3, by which the yaw has settled (demo world's held-out drive,
# cpu_small seed 2: yaw gain 1.09 / 1.05 / 1.06 / 1.06 after 25 / 50 / 100 / 200 steps;
# docs/learning.md section 17).
REFINE_STEPS = 50
# PoseNet read again on turned-back sources (eval-pose --pose-passes) in demo and reproduce,
# for a mirrored PoseNet: the heading of the demo world's held-out drive comes within
# 0.90-0.96x of the truth after 5 passes, against 0.79-0.93x after 3 (docs/learning.md
# section 21); each pass adds its own noise, so more are not better.
POSE_PASSES = 5


def pose_passes(asked: int | None, cfg) -> int:
    """The passes demo and reproduce score beside the single reading: as asked, or by default
    POSE_PASSES for a mirrored PoseNet, which they help, and 1 (none) for a plain one, to which
    every pass adds its offset again (docs/learning.md section 21)."""
    if asked is not None:
        return asked
    return POSE_PASSES if cfg.model.pose_mirrored else 1


@dataclass
class World:
    """A synthetic benchmark: raw layout (depth) and odometry layout (pose) of one render."""

    root: Path
    raw_root: Path
    odometry_root: Path
    test_files: Path  # Eigen-format list of the held-out drives' frames
    test_scenes: Path  # those drives, excluded from training by prepare
    test_sequences: list[str]  # the same drives in the odometry layout
    size: tuple[int, int]  # (W, H) of the rendered images
    # the held-out drives' raw names (DATE_drive_NNNN_sync), in test_sequences' order
    test_drives: list[str] = field(default_factory=list)


def held_out_names(world: World) -> str:
    """'sequence 03 (drive 2011_09_26_drive_0004_sync)', each held-out drive named once by both
    its names (odometry sequence, raw drive), for reports; later text says 'sequence 03'."""
    names = []
    for i, seq in enumerate(world.test_sequences):
        drive = world.test_drives[i] if i < len(world.test_drives) else None
        names.append(f"sequence {seq}" + (f" (drive {drive})" if drive else ""))
    return ("sequences " if len(names) > 1 else "") + ", ".join(
        n.removeprefix("sequence ") if len(names) > 1 else n for n in names)


def make_world(out: Path, *, drives: int, frames: int, size: tuple[int, int], seed: int,
               velo_azimuth_step: float = 0.08, progress: bool = True,
               test_drives: list[int] | None = None, traffic=None,
               trajectory: Path | None = None) -> World:
    """Render (or reuse) a world in both KITTI layouts under `out` (test_drives: synthesize's
    held-out drive indices, default the last quarter; traffic: a synth.Traffic, default
    Traffic(); trajectory: a KITTI odometry poses file to drive along, default procedural).
    A world already there with other traffic options is refused (InputError), not reused."""
    from dataclasses import asdict

    from egodepth.synth import Traffic, synthesize

    traffic = Traffic() if traffic is None else traffic
    summary_path = out / "synth_summary.json"
    if not summary_path.is_file() or json.loads(summary_path.read_text()).get("in_progress"):
        # Camera 2 only: demo and reproduce train and evaluate on it, and a second camera
        # would double the render time and change the training set their reports describe.
        # Scans for the held-out drives only: eval-depth reads nothing else of them.
        synthesize(out, layout="both", drives=drives, frames=frames, size=size, seed=seed,
                   velo_azimuth_step=velo_azimuth_step, force=out.exists(), progress=progress,
                   stereo=False, test_drives=test_drives, traffic=traffic,
                   trajectory=trajectory, velodyne_drives="test")
    s = json.loads(summary_path.read_text())
    recorded = s.get("traffic") or asdict(Traffic())
    if recorded != asdict(traffic):
        raise InputError(f"{summary_path}: the world there has traffic {recorded}, asked for "
                         f"{asdict(traffic)}; render it into another folder")
    if not s["test_sequences"]:
        raise InputError(f"{summary_path}: the world has no held-out test drive (drives >= 2)")
    return World(
        root=out, raw_root=out / s["raw_root"], odometry_root=out / s["odometry_root"],
        test_files=out / s["test_files"], test_scenes=out / s["test_scenes"],
        test_sequences=list(s["test_sequences"]), size=tuple(s["size"]),
        test_drives=[d if d.endswith("_sync") else f"{d}_sync" for d in s.get("test_drives", [])],
    )


def prepare_world(world: World, out: Path, *, height: int, width: int) -> Path:
    """Training snippets from the world's non-test drives (resumable, like `prepare`)."""
    from egodepth.data.prepare import prepare_kitti_raw

    prepare_kitti_raw(world.raw_root, out, size=(height, width), test_scenes=world.test_scenes,
                      static_frames=None, jobs=1)
    return out


def train_run(cfg, run_dir: Path, *, progress: bool = True):
    """Train `cfg` into `run_dir`, resuming from its last.pt if there is one.

    A run stopped by Ctrl-C or SIGTERM raises KeyboardInterrupt instead of returning: the
    caller would otherwise score it, or mark it done, as if it had trained its full budget,
    and a rerun would never resume it.
    """
    from egodepth.training.trainer import train

    result = train(cfg, run_dir, resume=(run_dir / "last.pt").is_file(), progress=progress)
    if result.stopped_by == "interrupt":
        raise KeyboardInterrupt
    return result


def _cli(*argv: str) -> None:
    from egodepth.cli import main

    code = main([str(a) for a in argv])
    if code != 0:
        raise RuntimeError(f"egodepth {argv[0]} failed with exit code {code}")


def evaluate_checkpoint(checkpoint: Path, world: World, out: Path, *, name: str,
                        refine_steps: int = 0, motion_prior: str = "none",
                        pose_passes: int = 1, reading: int = 1) -> dict:
    """eval-depth and eval-pose of a checkpoint on the world's test drives, PoseNet read in
    `reading` passes (the config's model.pose_passes); with refine_steps also eval-pose
    --refine-steps [--motion-prior] into out/pose_refined (read_metrics's "pose_refined"),
    with pose_passes > 1 also eval-pose --pose-passes into out/pose_passes ("pose_passes").
    Results already in out are reused where they were scored the same way."""
    if not (out / "depth" / "metrics.json").is_file():
        _cli("eval-depth", "--checkpoint", checkpoint, "--kitti-raw", world.raw_root,
             "--files", world.test_files, "--out", out / "depth", "--name", name)
    pose = ["eval-pose", "--checkpoint", checkpoint, "--kitti-odometry", world.odometry_root,
            "--sequences", *world.test_sequences, "--name", name]
    if _protocol(out / "pose").get("pose_passes") != reading:
        _cli(*pose, "--out", out / "pose", "--pose-passes", str(reading))
    if refine_steps and not _refined_with(out / "pose_refined", refine_steps, motion_prior):
        _cli(*pose, "--out", out / "pose_refined", "--refine-steps", str(refine_steps),
             "--motion-prior", motion_prior)
    if pose_passes > 1 and _protocol(out / "pose_passes").get("pose_passes") != pose_passes:
        _cli(*pose, "--out", out / "pose_passes", "--pose-passes", str(pose_passes))
    metrics = read_metrics(out)
    if not refine_steps:  # an earlier run's refined results are not this run's
        metrics.pop("pose_refined", None)
    if pose_passes == 1:
        metrics.pop("pose_passes", None)
    return metrics


def _protocol(folder: Path) -> dict:
    """The "protocol" of the eval-pose results in folder ({} if there are none)."""
    f = folder / "metrics.json"
    return json.loads(f.read_text())["protocol"] if f.is_file() else {}


def _refined_with(folder: Path, steps: int, motion_prior: str) -> bool:
    """Whether folder holds eval-pose results refined with this many steps and this prior."""
    protocol = _protocol(folder)
    return (protocol.get("refine_steps"), protocol.get("motion_prior", "none")) == \
        (steps, motion_prior)


def evaluate_trivial_baselines(world: World, out: Path) -> dict[str, dict]:
    """The two yardsticks a trained model must beat clearly.

    constant depth: the same depth everywhere; median scaling turns it into the GT median of
    each image, i.e. the best depth that knows nothing about the image.
    zero motion: every pose the identity (the snippet ATE is then the GT path length term).
    constant velocity: straight ahead at constant speed; the snippet scale alignment picks
    the best speed per snippet, so this is "knows the car drives forward, nothing more".
    """
    from egodepth.data.kitti_odometry import read_poses
    from egodepth.evaluation.depth import load_file_list
    from egodepth.evaluation.pose import SNIPPET_LENGTH, snippet_starts, write_snippets

    results = {}
    frames = load_file_list(world.test_files)
    w, h = world.size
    const = out / "constant_depth"
    if not (const / "depth" / "metrics.json").is_file():
        const.mkdir(parents=True, exist_ok=True)
        np.save(const / "predictions.npy", np.ones((len(frames), h, w), np.float32))
        _cli("eval-depth", "--predictions", const / "predictions.npy", "--kitti-raw",
             world.raw_root, "--files", world.test_files, "--out", const / "depth",
             "--name", "constant depth", "--figures", "0")
    results["constant depth"] = read_metrics(const)

    for name, step in (("zero motion", 0.0), ("constant velocity", 1.0)):
        folder = out / name.replace(" ", "_")
        if not (folder / "pose" / "metrics.json").is_file():
            for seq in world.test_sequences:
                n = len(read_poses(world.odometry_root / "poses" / f"{seq}.txt"))
                times = np.loadtxt(world.odometry_root / "sequences" / seq / "times.txt", ndmin=1)
                snippet = np.repeat(np.eye(4)[None], SNIPPET_LENGTH, 0)
                snippet[:, 2, 3] = step * np.arange(SNIPPET_LENGTH)  # z forward
                write_snippets(folder / "snippets" / seq,
                               {first: snippet for first in snippet_starts(n)}, times)
            _cli("eval-pose", "--predictions", folder / "snippets", "--kitti-odometry",
                 world.odometry_root, "--sequences", *world.test_sequences,
                 "--out", folder / "pose", "--name", name)
        results[name] = read_metrics(folder)
    return results


def read_metrics(folder: Path) -> dict:
    """{"depth": eval-depth metrics.json, "pose": eval-pose metrics.json, "pose_refined":
    eval-pose --refine-steps metrics.json, "pose_passes": eval-pose --pose-passes
    metrics.json} where present."""
    out = {}
    for part in ("depth", "pose", "pose_refined", "pose_passes"):
        f = folder / part / "metrics.json"
        if f.is_file():
            out[part] = json.loads(f.read_text())
    return out


def snippet_ate(metrics: dict, part: str = "pose") -> dict[str, tuple[float, float]]:
    """sequence -> (mean, std) snippet ATE from read_metrics's part "pose" (or
    "pose_refined")."""
    return {
        seq: (r["snippet"]["ate_mean"], r["snippet"]["ate_std"])
        for seq, r in metrics[part]["sequences"].items()
    }


def first_motion(pose_metrics: dict) -> dict | None:
    """eval-pose's motion diagnostics of the first sequence (None without ground truth)."""
    return next(iter(pose_metrics["sequences"].values())).get("motion")


def mean_ate(metrics: dict, part: str = "pose") -> float:
    return float(np.mean([m for m, _ in snippet_ate(metrics, part).values()]))
