"""Learning curves of a preset on a synthetic world: does it collapse, does its pose beat the
trivial motions, and when (issue #11: the paper presets at 128x416 over their first 3000 steps).

  .venv/bin/python studies/learning/learning_curve.py --preset baseline --steps 3000 --every 500 \
      [--world-seed 0] [--drives 4] [--frames 150] [--out runs/curve] [--refine-steps 50] \
      [key=value ...]

Trains in chunks of --every steps (resume is exact, so the chunks are one run), and after
each chunk scores the checkpoint on the world's held-out drive with eval-depth / eval-pose.
Rerunning the same command continues: a chunk already scored prints its saved line
(eval_STEPS/curve.json); a chunk cut short (Ctrl-C, SIGTERM) stops the script unscored.
Prints one JSON object per chunk: steps, AbsRel, the fraction of disparities at the cap
(collapse), snippet ATE beside zero motion and constant velocity, yaw gain/correlation and
the heading change; with --refine-steps the same pose figures again after test-time rotation
refinement (eval-pose --refine-steps), under "refined". A step budget, not wall time, so the
curve is the same on any machine.
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

from egodepth import pipeline
from egodepth.config import load_config, preset_path
from egodepth.training import environment
from egodepth.training.trainer import train


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="baseline")
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--every", type=int, default=500)
    ap.add_argument("--world-seed", type=int, default=0)
    ap.add_argument("--drives", type=int, default=4)
    ap.add_argument("--frames", type=int, default=150)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="runs/curve")
    ap.add_argument("--refine-steps", type=int, default=0,
                    help="also score the pose refined with this many steps (0 = raw only)")
    ap.add_argument("overrides", nargs="*", metavar="key=value")
    a = ap.parse_intermixed_args()

    out = Path(a.out)
    world = pipeline.make_world(out / "world", drives=a.drives, frames=a.frames,
                                size=(416, 128), seed=a.world_seed, velo_azimuth_step=0.16)
    base = pipeline.evaluate_trivial_baselines(world, out / "baselines")
    cfg0 = load_config(preset_path(a.preset), a.overrides)
    prepared = pipeline.prepare_world(world, out / f"prepared_{cfg0.data.height}x{cfg0.data.width}",
                                      height=cfg0.data.height, width=cfg0.data.width)
    run = out / f"{a.preset}_seed{a.seed}"
    for steps in range(a.every, a.steps + 1, a.every):
        ev = run / f"eval_{steps}"
        if (ev / "curve.json").is_file():
            print((ev / "curve.json").read_text().strip(), flush=True)
            continue
        cfg = load_config(preset_path(a.preset), [*a.overrides, f"train.max_steps={steps}",
                                              f"train.seed={a.seed}"])
        cfg.data.root = str(prepared)
        result = train(cfg, run, resume=(run / "last.pt").is_file(), progress=False)
        if result.stopped_by != "steps" or result.steps != steps:
            raise SystemExit(f"{run}: training stopped at step {result.steps} "
                             f"({result.stopped_by}), not {steps}; rerun to continue")
        shutil.rmtree(ev, ignore_errors=True)
        m = pipeline.evaluate_checkpoint(run / "last.pt", world, ev, name=a.preset,
                                         refine_steps=a.refine_steps)
        row = {
            "preset": a.preset, "steps": steps, "abs_rel": m["depth"]["mean"]["abs_rel"],
            "disparity_at_cap": m["depth"].get("disparity_at_cap"),
            "disparity_at_floor": m["depth"].get("disparity_at_floor"),
            "constant_depth_abs_rel": base["constant depth"]["depth"]["mean"]["abs_rel"],
            "zero_motion_ate": pipeline.mean_ate(base["zero motion"]),
            "constant_velocity_ate": pipeline.mean_ate(base["constant velocity"]),
            **_pose_figures(m, "pose"),
            "environment": environment.last(run),  # chaotic: compare runs of one machine
        }
        if a.refine_steps:
            row["refined"] = _pose_figures(m, "pose_refined")
        line = json.dumps(row)
        (ev / "curve.json").write_text(line + "\n")
        print(line, flush=True)


def _pose_figures(metrics: dict, part: str) -> dict:
    motion = pipeline.first_motion(metrics[part])
    return {"snippet_ate": pipeline.mean_ate(metrics, part),
            "yaw_gain": motion["axes"]["yaw"]["gain"],
            "yaw_correlation": motion["axes"]["yaw"]["correlation"],
            "heading_deg": motion["heading_deg"]}


if __name__ == "__main__":
    main()
