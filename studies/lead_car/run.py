"""A realistic world: a KITTI odometry trajectory with a car keeping pace ahead (issue 52)

  .venv/bin/python studies/lead_car/run.py --out runs/lead_car/00 --trajectory 00 \
      [--traffic kitti-city|light] [--lead-car P] [--parked X] [--oncoming X] \
      [--config cpu_small] [--steps 2500] [--seed 0] [key=value ...]

Renders one world in the demo's shape (egodepth.demo.DemoSettings: 8 drives, drive 3 held
out, 416x128, its frames per drive) along a real trajectory (00-08, KITTI's own training
split, read from --poses-dir, or a poses file) with --traffic, prepares it, trains the
preset (resuming from OUT/run/last.pt), evaluates depth with the dense splits (static,
moving, and pace: the cars moving with the camera, with the hole detector beyond_2x) and
pose on the held-out drive beside a constant depth and constant velocity, and prints one
JSON line of the figures that matter (also written to OUT/figures.json). Rerunning with the
same --out resumes where it stopped; a world rendered with other traffic is refused.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from egodepth import pipeline
from egodepth.demo import DemoSettings, held_out
from egodepth.sizes import parse_size

POSES_DIR = Path(__file__).resolve().parents[3] / "shared" / "kitti_odometry_poses"
TRAIN_SEQUENCES = tuple(f"{i:02d}" for i in range(9))  # KITTI odometry's training split


def trajectory_path(text: str, poses_dir: Path) -> Path:
    """'00'..'08' -> poses_dir/NN.txt; anything else is a poses file's path."""
    if text in TRAIN_SEQUENCES or (text.isdigit() and f"{int(text):02d}" in TRAIN_SEQUENCES):
        return poses_dir / f"{int(text):02d}.txt"
    if text.isdigit():
        raise SystemExit(f"--trajectory {text}: expected one of 00-08 (KITTI's training split) "
                         "or a poses file")
    return Path(text)


def traffic_of(args):
    from egodepth.synth import TRAFFIC_PRESETS

    given = {k: v for k, v in (("lead_car", args.lead_car), ("parked", args.parked),
                               ("oncoming", args.oncoming)) if v is not None}
    return replace(TRAFFIC_PRESETS[args.traffic], pace_mask=True, **given)


def overlapping_drives(starts: list[int], frames: int) -> list[tuple[int, int]]:
    """Pairs of drives whose stretches of the poses file share frames."""
    return [(i, j) for i in range(len(starts)) for j in range(i + 1, len(starts))
            if abs(starts[i] - starts[j]) < frames]


def pace_coverage(world: pipeline.World) -> dict:
    """Over the held-out frames: the fraction with any pace pixel, and the mean fraction of
    pixels that are pace pixels (where the car moving with the camera is, how big)."""
    from egodepth.evaluation.depth import load_file_list, read_pace_mask

    masks = [read_pace_mask(world.raw_root, f) for f in load_file_list(world.test_files)]
    masks = [m for m in masks if m is not None]
    if not masks:
        return {"frames_with_pace": 0.0, "pace_pixel_fraction": 0.0}
    return {"frames_with_pace": float(np.mean([m.any() for m in masks])),
            "pace_pixel_fraction": float(np.mean([m.mean() for m in masks]))}


def figures(model: dict, baselines: dict) -> dict:
    """The figures of a model's read_metrics beside the trivial baselines'."""
    depth = model["depth"]
    dense = depth.get("dense", {})
    motion = pipeline.first_motion(model["pose"]) or {}
    ate = pipeline.mean_ate(model)
    ate_cv = pipeline.mean_ate(baselines["constant velocity"])

    def get(part, key):
        return dense.get(part, {}).get(key)

    return {
        "abs_rel": depth["mean"]["abs_rel"],
        "constant_depth_abs_rel": baselines["constant depth"]["depth"]["mean"]["abs_rel"],
        "dense_static_abs_rel": get("static", "abs_rel"),
        "dense_static_a1": get("static", "a1"),
        "pace_abs_rel": get("pace", "abs_rel"),
        "pace_beyond_2x": get("pace", "beyond_2x"),
        "moving_abs_rel": get("moving", "abs_rel"),
        "moving_beyond_2x": get("moving", "beyond_2x"),
        "constant_depth_pace_beyond_2x":
            baselines["constant depth"]["depth"].get("dense", {}).get("pace", {}).get(
                "beyond_2x"),
        "snippet_ate": ate,
        "constant_velocity_ate": ate_cv,
        "ate_over_constant_velocity": ate / ate_cv if ate_cv > 0 else None,
        "yaw_correlation": motion.get("axes", {}).get("yaw", {}).get("correlation"),
        "heading_predicted_deg": motion.get("heading_deg", {}).get("predicted"),
        "heading_true_deg": motion.get("heading_deg", {}).get("true"),
    }


def main(argv: list[str] | None = None) -> dict:
    demo = DemoSettings(out=Path("."))
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--trajectory", required=True, help="00-08, or a KITTI poses file")
    ap.add_argument("--poses-dir", type=Path, default=POSES_DIR,
                    help=f"where 00-08 are read (default {POSES_DIR})")
    ap.add_argument("--traffic", choices=("kitti-city", "light"), default="kitti-city")
    ap.add_argument("--lead-car", type=float, default=None, metavar="P",
                    help="override the preset's lead-car probability (1: every drive)")
    ap.add_argument("--parked", type=float, default=None, metavar="X")
    ap.add_argument("--oncoming", type=float, default=None, metavar="X")
    ap.add_argument("--config", default=demo.config, help="preset or YAML (default cpu_small)")
    ap.add_argument("--steps", type=int, default=demo.steps)
    ap.add_argument("--seed", type=int, default=demo.seed,
                    help="world and training seed (as the demo's --seed)")
    ap.add_argument("--drives", type=int, default=demo.drives)
    ap.add_argument("--frames", type=int, default=demo.frames)
    ap.add_argument("--size", default="x".join(map(str, demo.render_size)))
    ap.add_argument("--velo-azimuth-step", type=float, default=demo.velo_azimuth_step)
    ap.add_argument("--quiet", action="store_true", help="no progress bars")
    ap.add_argument("overrides", nargs="*", help="key=value config overrides")
    a = ap.parse_args(argv)

    from egodepth.config import load_config, preset_path
    from egodepth.paths import output_dir

    poses = trajectory_path(a.trajectory, a.poses_dir)
    if not poses.is_file():
        raise SystemExit(f"--trajectory {a.trajectory}: {poses} not found")
    traffic = traffic_of(a)
    size = parse_size(a.size, minimum=8)
    progress = not a.quiet
    # the config first: a bad override costs no rendering (as the demo)
    cfg = load_config(preset_path(a.config), [f"train.max_steps={a.steps}", *a.overrides,
                                              f"train.seed={a.seed}"])
    out = output_dir(a.out)
    world = pipeline.make_world(out / "world", drives=a.drives, frames=a.frames, size=size,
                                seed=a.seed, velo_azimuth_step=a.velo_azimuth_step,
                                progress=progress, test_drives=held_out(a.drives),
                                traffic=traffic, trajectory=poses)
    summary = json.loads((world.root / "synth_summary.json").read_text())
    starts = summary.get("trajectory_starts", [])
    overlaps = overlapping_drives(starts, a.frames)
    if overlaps:
        print(f"note: {poses} is too short for {a.drives} separate drives of {a.frames} "
              f"frames; drives sharing poses: {overlaps}", file=sys.stderr)
    prepared = pipeline.prepare_world(world, out / "prepared", height=cfg.data.height,
                                      width=cfg.data.width)
    cfg.data.root = str(prepared)
    run_dir = out / "run"
    if not (run_dir / "done.json").is_file():
        result = pipeline.train_run(cfg, run_dir, progress=progress)
        (run_dir / "done.json").write_text(json.dumps(
            {"steps": result.steps, "stopped_by": result.stopped_by}) + "\n")
    model = pipeline.evaluate_checkpoint(run_dir / "last.pt", world, out / "eval" / "model",
                                         name=cfg.variant, reading=cfg.model.pose_passes)
    baselines = pipeline.evaluate_trivial_baselines(world, out / "eval")
    row = {
        "trajectory": str(poses), "trajectory_starts": starts, "traffic": asdict(traffic),
        "config": a.config, "steps": json.loads((run_dir / "done.json").read_text())["steps"],
        "seed": a.seed, "test_sequences": world.test_sequences, **pace_coverage(world),
        **figures(model, baselines),
    }
    if not row["frames_with_pace"]:
        print("note: the held-out drive has no car moving with the camera (its drive drew no "
              "lead car); --lead-car 1 gives every drive one", file=sys.stderr)
    line = json.dumps(row)
    (out / "figures.json").write_text(line + "\n")
    print(line, flush=True)
    return row


if __name__ == "__main__":
    from egodepth.errors import InputError

    try:
        main()
    except InputError as exc:  # a bad file or a world of other traffic: one line, no trace
        raise SystemExit(f"error: {exc}") from None
