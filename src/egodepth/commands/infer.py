"""Depth, attention maps and trajectory for images, a folder of frames or a video.

Writes under --out: depth_png16/*.png (16-bit, KITTI's convention: uint16 = depth in
metres x 256, 0 = invalid), depth_npy/*.npy (float32), depth_color/*.png (magma colormap
of disparity), attention/*_aK.png (attention models: gate K's alpha x 255, 0 = finest) and,
for a folder or a video, trajectory_kitti.txt (T_world_from_cam, 12 floats a row) and
trajectory_tum.txt (timestamp tx ty tz qx qy qz qw). Depth and trajectory of a monocular
network are up to one scale factor: "metres" are network units x --scale. Maps are at the
network resolution (the checkpoint's data.height x data.width) unless --full-res. A
checkpoint whose PoseNet reads in passes (model.pose_passes, cpu_small: 2) needs the camera
for them (--intrinsics); without it PoseNet reads once, and frames.json and the printed line
say so.
"""

from __future__ import annotations

import argparse
import math


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--checkpoint", required=True,
                        help="checkpoint file, or a run folder (its best.pt, else last.pt)")
    parser.add_argument("inputs", nargs="+", metavar="IMAGES_OR_FOLDER_OR_VIDEO",
                        help="image files, one folder of images (a sequence, sorted by name) "
                        "or one video (gif; mp4 etc. need egodepth[video])")
    parser.add_argument("--out", required=True, help="output folder")
    parser.add_argument("--batch-size", type=int, default=8, help="frames per forward pass")
    parser.add_argument("--npy", action=argparse.BooleanOptionalAction, default=True,
                        help="write depth as float32 .npy (default: on)")
    parser.add_argument("--png16", action=argparse.BooleanOptionalAction, default=True,
                        help="write depth as 16-bit PNG, value = metres x 256 (default: on)")
    parser.add_argument("--color", action=argparse.BooleanOptionalAction, default=True,
                        help="write a colormap PNG of disparity (default: on)")
    parser.add_argument("--attention", action=argparse.BooleanOptionalAction, default=True,
                        help="write attention maps for attention models (default: on)")
    parser.add_argument("--trajectory", action=argparse.BooleanOptionalAction, default=None,
                        help="chain PoseNet poses into a trajectory (default: for a folder or "
                        "a video; --trajectory forces it for a list of images, in order)")
    parser.add_argument("--full-res", action="store_true",
                        help="resize depth back to each input's size (default: network size)")
    parser.add_argument("--scale", type=float, default=1.0,
                        help="multiply depth and translations by this (monocular scale)")
    parser.add_argument("--intrinsics", type=float, nargs=4, metavar=("FX", "FY", "CX", "CY"),
                        help="the camera, in pixels of the input frames: lets PoseNet read "
                        "in the checkpoint's model.pose_passes (cpu_small: 2), which turn the "
                        "sources back with it; without, it reads once")
    parser.add_argument("--device", default="auto", help="auto | cpu | cuda | cuda:N")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from egodepth.commands import at_least
    from egodepth.errors import InputError
    from egodepth.inference import infer
    from egodepth.paths import output_dir

    at_least(args, batch_size=1)
    if not args.scale > 0:
        raise InputError(f"--scale {args.scale}: expected > 0")
    if args.intrinsics is not None and not (
            all(math.isfinite(v) for v in args.intrinsics) and min(args.intrinsics[:2]) > 0):
        raise InputError(f"--intrinsics {' '.join(f'{v:g}' for v in args.intrinsics)}: "
                         "expected finite FX FY CX CY with FX, FY > 0")
    output_dir(args.out)  # before the checkpoint is loaded: fail fast on a bad --out
    inputs = args.inputs[0] if len(args.inputs) == 1 else args.inputs
    result = infer(
        args.checkpoint, inputs, args.out,
        batch_size=args.batch_size, save_npy=args.npy, save_png16=args.png16,
        save_color=args.color, save_attention=args.attention, trajectory=args.trajectory,
        full_resolution=args.full_res, depth_scale=args.scale, intrinsics=args.intrinsics,
        device=args.device,
        progress=not args.no_progress,
    )
    line = f"egodepth infer: {len(result.names)} frame(s) -> {result.out_dir}"
    if result.trajectory_kitti is not None:
        line += f" (trajectory: {result.trajectory_kitti.name}, {result.trajectory_tum.name})"
        if result.pose_passes < result.model_pose_passes:
            line += (f"; PoseNet read each snippet once, not in the checkpoint's "
                     f"{result.model_pose_passes} passes: give --intrinsics for those")
    print(line)
    return 0
