"""Depth, attention maps and trajectory for images, a folder of frames or a video.

Writes under --out: depth as float32 .npy and 16-bit PNG, in depth_npy_scale_free/ and
depth_png16_scale_free/ (network units, uint16 = depth x the factor in frames.json) or, with
--camera-height or --scale, in depth_npy/ and depth_png16/ (metres; KITTI's uint16 = metres
x 256); depth_color/*.png (magma colormap of disparity); attention/*_aK.png (attention
models: gate K's alpha x 255, white = high, 0 = finest, gates of 8 px a side or more) and,
for a folder or a video, trajectory_kitti.txt (T_world_from_cam, 12 floats a row) and
trajectory_tum.txt (timestamp tx ty tz qx qy qz qw; a folder's times.txt / timestamps.txt,
a video's frame times, else frame indices). Every map is at the network's size (the
checkpoint's data.height x data.width), or each input's with --full-res. --camera-height H
makes depth and trajectory metric: the road plane fitted in the lower image band, through
the camera, is H below it. The camera (--intrinsics fx,fy,cx,cy or --calib FILE) also lets
a checkpoint whose PoseNet reads in passes (model.pose_passes, cpu_small: 2) turn the
sources back; without it PoseNet reads once, with a warning that says what it costs.
frames.json records the unit, the scale, the camera and what the timestamps are.
"""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--checkpoint", required=True,
                        help="checkpoint file, or a run folder (its last.pt)")
    # "*", not "+": `--intrinsics fx,fy,cx,cy FOLDER` hands FOLDER to --intrinsics, and
    # `camera_from_args` gives it back (the old form took four tokens)
    parser.add_argument("inputs", nargs="*", metavar="IMAGES_OR_FOLDER_OR_VIDEO",
                        help="image files, one folder of images (a sequence, sorted by name) "
                        "or one video (gif; mp4 etc. need egodepth[video])")
    parser.add_argument("--out", required=True, help="output folder")
    parser.add_argument("--batch-size", type=int, default=8,
                        help="frames per forward pass (default: 8)")
    parser.add_argument("--npy", action=argparse.BooleanOptionalAction, default=True,
                        help="write depth as float32 .npy (default: on)")
    parser.add_argument("--png16", action=argparse.BooleanOptionalAction, default=True,
                        help="write depth as 16-bit PNG: metres x 256 where metric, else "
                        "network units x the factor in frames.json (default: on)")
    parser.add_argument("--color", action=argparse.BooleanOptionalAction, default=True,
                        help="write a colormap PNG of disparity (default: on)")
    parser.add_argument("--attention", action=argparse.BooleanOptionalAction, default=True,
                        help="write attention maps for attention models (default: on)")
    parser.add_argument("--trajectory", action=argparse.BooleanOptionalAction, default=None,
                        help="chain PoseNet poses into a trajectory (default: for a folder or "
                        "a video; --trajectory forces it for a list of images, in order)")
    parser.add_argument("--full-res", action="store_true",
                        help="write every map at each input's size (default: network size)")
    scale = parser.add_mutually_exclusive_group()
    scale.add_argument("--camera-height", type=float, metavar="METRES",
                       help="the camera's height above the road (KITTI: 1.65): metric depth "
                       "and trajectory from the road plane; needs --intrinsics or --calib")
    scale.add_argument("--scale", type=float,
                       help="metres per network unit, known otherwise: metric depth and "
                       "trajectory (default: none, the output is scale-free)")
    camera = parser.add_mutually_exclusive_group()
    camera.add_argument("--intrinsics", nargs="+", metavar="FX,FY,CX,CY",
                        help="the camera, in pixels of the input frames, as fx,fy,cx,cy (as "
                        "`prepare images`; the old FX FY CX CY still works, with a warning): "
                        "lets PoseNet read in the checkpoint's model.pose_passes")
    camera.add_argument("--calib", metavar="FILE",
                        help="the camera from a file, for the input frames as they are: KITTI "
                        "raw calib_cam_to_cam.txt (P_rect_02), odometry calib.txt (P2), a "
                        "prepared cam.txt (3x3 K) or a 3x4 P")
    parser.add_argument("--device", default="auto",
                        help="auto | cpu | cuda | cuda:N (default: auto)")
    parser.add_argument("--engine", choices=("torch", "onnxruntime"), default="torch",
                        help="what runs DispNet: PyTorch (default) or onnxruntime on the CPU, "
                        "all graph optimisations on --threads threads; PoseNet stays in "
                        "PyTorch")
    parser.add_argument("--onnx", metavar="DIR", help="--engine onnxruntime: the folder "
                        "`egodepth export` wrote (default: export the checkpoint first)")
    parser.add_argument("--int8", action="store_true", help="--engine onnxruntime: run "
                        "DIR/disp_net_int8.onnx (export --int8 writes it)")
    parser.add_argument("--threads", type=int, default=None,
                        help="onnxruntime's intra-op threads (default: PyTorch's count)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def _number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def camera_from_args(intrinsics: list[str] | None, calib: str | None, warn=None):
    """(K [3,3] or None, the inputs --intrinsics took from the command line).

    K from --intrinsics fx,fy,cx,cy (or the old four numbers FX FY CX CY, with a
    deprecation warning) or --calib FILE; None without either. What --intrinsics took past
    its own numbers are inputs (`--intrinsics 1,2,3,4 FOLDER`). InputError otherwise.
    """
    from egodepth.data.prepare import read_intrinsics
    from egodepth.errors import InputError

    if calib is not None:
        return read_intrinsics(calib=calib), []
    if intrinsics is None:
        return None, []
    old = None
    if "," not in intrinsics[0] and len(intrinsics) >= 4 and all(map(_number, intrinsics[:4])):
        old = intrinsics[:4]
        intrinsics = [",".join(old), *intrinsics[4:]]
    spec, rest = intrinsics[0], intrinsics[1:]
    if "," not in spec:
        raise InputError(f"--intrinsics {' '.join(intrinsics)}: expected fx,fy,cx,cy "
                         "(4 numbers, commas between)")
    K = read_intrinsics(spec=spec)
    if old is not None and warn is not None:  # after the check: a refusal is one line
        warn(f"--intrinsics {' '.join(old)}: four numbers are deprecated; write "
             f"--intrinsics {spec} (as prepare images does)")
    return K, rest


def _check_principal_point(K, inputs: list[str], source: str) -> None:
    """The camera's principal point inside the first frame, as prepare checks it (a video
    other than a GIF is not opened here: its size is known only once it is decoded)."""
    from pathlib import Path

    from egodepth.data.kitti_raw import check_principal_point
    from egodepth.inference_inputs import IMAGE_EXTENSIONS, image_size

    first = Path(inputs[0])
    if first.is_dir():
        images = sorted(p for p in first.iterdir()
                        if p.is_file() and p.suffix.lower() in IMAGE_EXTENSIONS)
        first = images[0] if images else None
    elif first.suffix.lower() not in (*IMAGE_EXTENSIONS, ".gif") or not first.is_file():
        first = None
    if first is not None:
        size = image_size(first)
        check_principal_point(K, size, source, first if first.suffix == ".gif" else first.parent)


def run(args: argparse.Namespace) -> int:
    import math

    from egodepth.commands import at_least
    from egodepth.errors import InputError
    from egodepth.inference import _stderr_warning, infer
    from egodepth.paths import output_dir, refuse_output_inside

    at_least(args, batch_size=1, threads=1)
    for flag, value in (("--scale", args.scale), ("--camera-height", args.camera_height)):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise InputError(f"{flag} {value}: expected a finite number > 0")
    K, more = camera_from_args(args.intrinsics, args.calib, _stderr_warning)
    args.inputs = [*args.inputs, *more]
    if not args.inputs:
        raise InputError("no input given: expected images, a folder or a video")
    if args.camera_height is not None and K is None:
        raise InputError(f"--camera-height {args.camera_height:g}: needs the camera "
                         "(--intrinsics fx,fy,cx,cy or --calib FILE) to fit the road plane")
    if len(args.inputs) == 1:  # depth maps inside the frame folder they came from
        refuse_output_inside(args.out, {"folder": args.inputs[0]})
    if K is not None:
        _check_principal_point(K, args.inputs, args.calib or "--intrinsics")
    output_dir(args.out)  # before the checkpoint is loaded: fail fast on a bad --out
    inputs = args.inputs[0] if len(args.inputs) == 1 else args.inputs
    result = infer(
        args.checkpoint, inputs, args.out,
        batch_size=args.batch_size, save_npy=args.npy, save_png16=args.png16,
        save_color=args.color, save_attention=args.attention, trajectory=args.trajectory,
        full_resolution=args.full_res, depth_scale=args.scale, intrinsics=K,
        camera_height=args.camera_height, device=args.device,
        progress=not args.no_progress, engine=args.engine, onnx_dir=args.onnx, int8=args.int8,
        threads=args.threads,
    )
    unit = (f"metric, {result.depth_scale:.4g} m per network unit"
            if result.depth_unit == "metre" else "scale-free")
    line = f"egodepth infer: {len(result.names)} frame(s) -> {result.out_dir} (depth {unit}"
    if result.trajectory_kitti is not None:
        line += f"; trajectory: {result.trajectory_kitti.name}, {result.trajectory_tum.name}"
        if result.pose_passes < result.model_pose_passes:
            line += (f"; PoseNet read each snippet once, not in the checkpoint's "
                     f"{result.model_pose_passes} passes: give --intrinsics or --calib")
    print(line + ")")
    return 0
