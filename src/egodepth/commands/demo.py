"""Run the whole chain on a small synthetic world (about 21 min on 2 cores, AMD EPYC,
measured): render, prepare, train cpu_small (the attention variant) for --steps optimizer
steps, evaluate depth and pose by the paper's protocols, and write report.md and report.html
beside two trivial baselines (constant depth; zero / constant-velocity motion).
Rerunning with the same --out resumes where it stopped; --fresh starts over."""

from __future__ import annotations

import argparse
from pathlib import Path

from egodepth.demo import DEFAULT_STEPS, DEFAULT_TEST_DRIVE
from egodepth.pipeline import POSE_PASSES, REFINE_STEPS


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from egodepth.commands.synth import drive_indices

    parser.add_argument("--out", default="runs/demo", help="output folder (default runs/demo)")
    parser.add_argument("--steps", type=int, default=None,
                        help=f"training steps (default {DEFAULT_STEPS}: the demo takes about 21 "
                        "min on 2 cores (AMD EPYC), measured, 18 of them training, as the "
                        "README's run; "
                        "the same schedule on any machine: the same numbers on the same CPU "
                        "type and thread count, another run within the seed spread elsewhere, "
                        "as rounding differs)")
    parser.add_argument("--minutes", type=float, default=0.0,
                        help="optional wall-time cap on training (default none; a cap makes the "
                        "result depend on the machine)")
    parser.add_argument("--drives", type=int, default=8, help="drives to render (default 8)")
    parser.add_argument("--test-drives", type=drive_indices, default=None, metavar="I[,J...]",
                        help="held-out drives, 0-based, comma-separated (default "
                        f"{DEFAULT_TEST_DRIVE}: sequence 03, drive 2011_09_26_drive_0004_sync; "
                        "or the last of fewer drives)")
    parser.add_argument("--frames", type=int, default=100, help="frames per drive")
    parser.add_argument("--seed", type=int, default=0,
                        help="seed of the world and of training")
    parser.add_argument("--config", default="cpu_small", help="preset name or YAML file")
    parser.add_argument("--refine-steps", type=int, default=REFINE_STEPS,
                        help="also score pose with its rotations refined at test time by this "
                        f"many steps (eval-pose --refine-steps; default {REFINE_STEPS}, 0 = "
                        "the raw output only)")
    parser.add_argument("--pose-passes", type=int, default=None,
                        help="also score PoseNet read this many times on its sources turned "
                        "back by the rotation read so far (eval-pose --pose-passes; default "
                        f"{POSE_PASSES} for a mirrored PoseNet, model.pose_mirrored, else 1: no "
                        "such rows)")
    parser.add_argument("--fresh", action="store_true",
                        help="delete --out first (only a folder the demo wrote)")
    parser.add_argument("overrides", nargs="*", metavar="key=value",
                        help="config overrides, space-separated key=value words")


def run(args) -> int:
    from egodepth.commands import at_least
    from egodepth.demo import DemoSettings, run_demo

    steps = DEFAULT_STEPS if args.steps is None else args.steps
    at_least(args, steps=1, minutes=0, drives=2, frames=10, refine_steps=0, pose_passes=1)
    settings = DemoSettings(out=Path(args.out), steps=steps, minutes=args.minutes,
                            drives=args.drives, test_drives=args.test_drives,
                            frames=args.frames, seed=args.seed, config=args.config,
                            overrides=list(args.overrides), refine_steps=args.refine_steps,
                            pose_passes=args.pose_passes, fresh=args.fresh)
    result = run_demo(settings)
    # The chain ran: exit 0 either way, but a model that does not beat the trivial
    # baselines is a defect, so it is said loudly rather than buried in the report.
    prefix = "" if result.beats_baselines else "WARNING: the model does not clearly beat the " \
        "trivial baselines: "
    print(prefix + result.verdict)
    print(f"report: {result.report_md}  {result.report_html}")
    return 0
