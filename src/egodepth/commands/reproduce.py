"""Train all four variants (baseline, bf, attention, bf_attention) with the same seed and
budget on one synthetic benchmark, then write the paper's Table 1 and Table 2 layouts with
our numbers, model size and training time per variant, and the attention-vs-motion numbers
(report.md, report.html, runs.json). Rerunning with the same --out resumes."""

from __future__ import annotations

import argparse
from pathlib import Path

from egodepth.demo import DEFAULT_STEPS, DemoSettings
from egodepth.pipeline import POSE_PASSES, REFINE_STEPS


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from egodepth.commands import ListOption
    from egodepth.commands.synth import drive_indices

    parser.add_argument("--out", default="runs/reproduce", help="output folder")
    parser.add_argument("--steps", type=int, default=DEFAULT_STEPS,
                        help=f"training steps per variant and seed (default {DEFAULT_STEPS}, "
                        "the demo's budget)")
    parser.add_argument("--minutes", type=float, default=0.0,
                        help="optional wall-time cap per run (default none)")
    parser.add_argument("--seeds", action=ListOption, item_type=int, default=[0],
                        metavar="SEED",
                        help="training seeds, comma- or space-separated: 0,1,2 or 0 1 2 "
                        "(before key=value overrides, end a spaced list with --; default 0)")
    parser.add_argument("--variants", action=ListOption, default=None,
                        metavar="VARIANT",
                        help="a subset of baseline, bf, attention, bf_attention, comma- or "
                        "space-separated (default: all four)")
    parser.add_argument("--drives", type=int, default=DemoSettings.drives,
                        help=f"drives to render (default {DemoSettings.drives}, the demo's world)")
    parser.add_argument("--frames", type=int, default=DemoSettings.frames,
                        help=f"frames per drive (default {DemoSettings.frames})")
    parser.add_argument("--world-seed", type=int, default=0, help="seed of the rendered world")
    parser.add_argument("--test-drives", type=drive_indices, default=None, metavar="I[,J...]",
                        help="held-out drives, 0-based, comma-separated (default 3, the "
                        "demo's, or the last of fewer drives)")
    parser.add_argument("--config", default="cpu_small", help="preset name or YAML file")
    parser.add_argument("--refine-steps", type=int, default=REFINE_STEPS,
                        help="also score pose with its rotations refined at test time by this "
                        f"many steps (eval-pose --refine-steps; default {REFINE_STEPS}, 0 = "
                        "the raw output only)")
    parser.add_argument("--motion-prior", choices=("none", "circular"), default="none",
                        help="the refined rows also with sideways steps from the turns "
                        "(eval-pose --motion-prior; default none)")
    parser.add_argument("--pose-passes", type=int, default=None,
                        help="also score PoseNet read this many times on its sources turned "
                        "back by the rotation read so far (eval-pose --pose-passes; default "
                        f"{POSE_PASSES} for a mirrored PoseNet, model.pose_mirrored, else 1: no "
                        "such rows)")
    parser.add_argument("overrides", nargs="*", metavar="key=value",
                        help="config overrides, space-separated key=value words")


def run(args) -> int:
    from egodepth.commands import at_least
    from egodepth.config import VARIANTS
    from egodepth.errors import InputError
    from egodepth.reproduce import ReproduceSettings, run_reproduce

    variants = args.variants or list(VARIANTS)
    bad = [v for v in variants if v not in VARIANTS]
    if bad:
        raise InputError(f"--variants {bad[0]}: expected one of {', '.join(VARIANTS)}")
    # frames: as the demo, enough targets for a batch once prepared (checked before rendering)
    at_least(args, steps=1, minutes=0, drives=2, frames=10, refine_steps=0, pose_passes=1)
    md, html = run_reproduce(ReproduceSettings(
        out=Path(args.out), steps=args.steps, minutes=args.minutes, seeds=args.seeds,
        variants=variants, drives=args.drives, frames=args.frames,
        world_seed=args.world_seed, test_drives=args.test_drives, config=args.config,
        overrides=list(args.overrides), refine_steps=args.refine_steps,
        pose_passes=args.pose_passes,
        motion_prior=args.motion_prior))
    print(f"report: {md}  {html}")
    return 0
