"""Render a synthetic driving world with exact depth, poses and moving-object masks,
written in the real KITTI raw and/or odometry layouts (see egodepth.synth).

Both colour cameras (image_02 and image_03, odometry image_2 and image_3) are written by
default, as in KITTI raw: tools such as SfmLearner-Pytorch's prepare_train_data.py skip a
drive that lacks image_03. --mono writes camera 2 only: two thirds of the CPU time with
velodyne scans (measured at 416x128), half without.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from egodepth import sizes
from egodepth.errors import InputError

# the names of synth.world.TRAFFIC_PRESETS (kept here: importing egodepth.synth imports torch)
TRAFFIC_NAMES = ("default", "kitti-city", "light")


def _size(text: str) -> tuple[int, int]:
    from egodepth.synth.calib import KITTI_SIZE  # lazily: egodepth.synth imports torch

    w, h = sizes.parse_size(text, minimum=8)
    # The rig is KITTI's 1242x375 camera scaled to the size: a portrait size would squeeze
    # it 10x horizontally, so it can only be a WIDTHxHEIGHT typed the other way round.
    sizes.check_orientation(w, h, *KITTI_SIZE, "the KITTI camera synth renders")
    return w, h


def drive_indices(text: str) -> list[int]:
    """'3' or '3,5' -> [3] / [3, 5] (argparse type: a bad value is a one-line error)."""
    try:
        return [int(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated drive indices like 3 or 3,5, got {text!r}") from None


def add_arguments(parser) -> None:
    parser.add_argument("--out", type=Path, required=True, help="output folder (empty or new)")
    parser.add_argument("--layout", choices=["raw", "odometry", "both"], default="raw",
                        help="KITTI raw, odometry, or both (then OUT/raw and OUT/odometry)")
    parser.add_argument("--drives", type=int, default=4, help="number of drives / sequences")
    parser.add_argument("--frames", type=int, default=200, help="frames per drive (10 Hz)")
    parser.add_argument("--size", default="416x128",
                        help=f"render size, {sizes.HELP} (416x128, as prepare --size)")
    parser.add_argument("--seed", type=int, default=0, help="world seed: same seed, same bytes")
    parser.add_argument("--trajectory", type=Path, default=None,
                        help="KITTI odometry poses file to drive along (default procedural)")
    cams = parser.add_mutually_exclusive_group()
    cams.add_argument("--mono", dest="stereo", action="store_false",
                      help="render camera 2 only (image_02 / image_2); not KITTI raw to tools "
                           "that expect both cameras")
    cams.add_argument("--stereo", dest="stereo", action="store_true",
                      help="both cameras (the default; kept so older command lines still run)")
    parser.set_defaults(stereo=True)
    parser.add_argument("--no-velodyne", action="store_true", help="skip the velodyne scans")
    parser.add_argument("--velo-azimuth-step", type=float, default=0.08,
                        help="degrees between velodyne firings (KITTI: 0.08)")
    parser.add_argument("--depth-png", action="store_true",
                        help="also write 16-bit depth PNGs in millimetres")
    parser.add_argument("--supersample", type=int, default=1,
                        help="rays per pixel side for anti-aliasing (default 1)")
    parser.add_argument("--threads", type=int, default=1,
                        help="torch threads while rendering (default 1; 2 is faster only on "
                             "an otherwise idle 2-core machine)")
    parser.add_argument("--test-drives", type=drive_indices, default=None, metavar="I[,J...]",
                        help="0-based drives (= sequence numbers), comma-separated, held out "
                        "as the test split "
                        "(default: the last quarter); drive I is the same in any world of "
                        "the same --seed, whatever --drives")
    traffic = parser.add_argument_group(
        "traffic", "what moves and stands on the street (synth.world.Traffic); a preset, then "
        "the options given on top of it")
    traffic.add_argument("--traffic", choices=TRAFFIC_NAMES, default="default",
                         help="default: the traffic every world has always had; kitti-city: "
                         "a lead car in half the drives, twice the parked cars; light: a lead "
                         "car in a quarter, half the parked and oncoming cars (both write "
                         "pace masks)")
    traffic.add_argument("--lead-car", type=float, default=None, metavar="P",
                         help="probability that a drive has a car keeping pace ahead in the "
                         "ego lane for the whole drive (stopping and starting with the ego car)")
    traffic.add_argument("--parked", type=float, default=None, metavar="X",
                         help="multiplier of the parked-car density (1 = default)")
    traffic.add_argument("--oncoming", type=float, default=None, metavar="X",
                         help="multiplier of the number of oncoming cars (1 = default)")
    traffic.add_argument("--pace-mask", action="store_true", default=None,
                         help="write egodepth_gt/pace_0C masks: pixels of vehicles moving "
                         "with the camera (eval-depth's pace split)")
    parser.add_argument("--force", action="store_true", help="write into a non-empty folder")
    parser.add_argument("--preview", action="store_true",
                        help="write OUT/synth_preview.png: frames, depth, motion masks")


def traffic_from_args(args):
    """The --traffic preset with --lead-car / --parked / --oncoming / --pace-mask on top."""
    from dataclasses import replace

    from egodepth.synth.world import TRAFFIC_PRESETS

    given = {k: getattr(args, k) for k in ("lead_car", "parked", "oncoming", "pace_mask")
             if getattr(args, k, None) is not None}
    try:
        return replace(TRAFFIC_PRESETS[args.traffic], **given)
    except ValueError as exc:
        flag = str(exc).split(":")[0].replace("_", "-")
        raise InputError(f"--{flag}: {str(exc).split(': ', 1)[1]}") from None


def run(args) -> int:
    from egodepth.synth import synthesize

    size = _size(args.size)
    traffic = traffic_from_args(args)
    for name in ("drives", "frames", "supersample", "threads"):
        if getattr(args, name) < 1:
            raise InputError(f"--{name}: expected >= 1, got {getattr(args, name)}")
    if not 0 < args.velo_azimuth_step <= 10:
        raise InputError(f"--velo-azimuth-step: expected in (0, 10], got {args.velo_azimuth_step}")
    s = synthesize(
        args.out, layout=args.layout, drives=args.drives, frames=args.frames, size=size,
        seed=args.seed, trajectory=args.trajectory, stereo=args.stereo, force=args.force,
        progress=True, velodyne=not args.no_velodyne, velo_azimuth_step=args.velo_azimuth_step,
        depth_png=args.depth_png, supersample=args.supersample, preview=args.preview,
        threads=args.threads, test_drives=args.test_drives, traffic=traffic,
    )
    for label, root in (("raw", s.raw_root), ("odometry", s.odometry_root)):
        if root is not None:
            print(f"{label}: {root}")
    if s.test_scenes is not None:
        print(f"test scenes: {s.test_scenes} ({', '.join(s.test_drives) or 'none'})")
        print(f"static frames: {s.static_frames} ({s.static_count} frames where the car is "
              "still; prepare reads both lists from the root)")
    if s.test_sequence_list is not None:
        print(f"test sequences: {s.test_sequence_list} ({', '.join(s.test_sequences) or 'none'})")
    if s.preview is not None:
        print(f"preview: {s.preview}")
    return 0
