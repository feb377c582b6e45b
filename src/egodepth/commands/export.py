"""Export DispNet and PoseNet to ONNX and check onnxruntime against PyTorch.

Writes DIR/disp_net.onnx (input "image" [N,3,H,W] RGB in [0,1]; output "disp", the finest
disparity, depth = 1 / disp up to scale, plus "alpha_0".."alpha_5" for attention models)
and DIR/pose_net.onnx (inputs "target" [N,3,H,W], "sources" [N,S,3,H,W] in time order;
outputs "pose_vec" [N,S,D] and "T_src_from_tgt" [N,S,4,4]). N is dynamic, H x W fixed.
Exits 1 if any output differs from PyTorch's by more than --atol.

pose_net.onnx is one PoseNet reading. A checkpoint with model.pose_passes > 1 reads twice or
more where it is scored (eval-pose, demo, infer --intrinsics): each later pass reads the
sources turned back by the rotation so far, which needs the intrinsics. For it export also
writes DIR/pose_net_passes.onnx (inputs "target", "sources" and "K" [N,3,3], the frames'
intrinsics in pixels; the same outputs), checked like the others, and warns that
pose_net.onnx alone is one reading; the metadata records pose_passes_in_checkpoint and
pose_passes_exported (1 in pose_net.onnx).

--int8 --calibration PREPARED_DIR also writes DIR/disp_net_int8.onnx, DispNet statically
quantised (int8 per-channel weights, uint8 activations calibrated on --calibration-frames
frames of the prepared train split); its check reports the max |diff| and the relative
disparity difference, and exits 1 only if the mean relative difference exceeds --int8-rtol.
"""

from __future__ import annotations

import argparse
import sys

from egodepth.export_int8 import DEFAULT_CALIBRATION_FRAMES, DEFAULT_RTOL


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--checkpoint", required=True,
                        help="checkpoint file, or a run folder (its last.pt)")
    parser.add_argument("--onnx", required=True, metavar="DIR", help="output folder")
    parser.add_argument("--height", type=int, default=None,
                        help="input height (default: the checkpoint's data.height)")
    parser.add_argument("--width", type=int, default=None,
                        help="input width (default: the checkpoint's data.width)")
    parser.add_argument("--opset", type=int, default=18, help="ONNX opset (default: 18)")
    parser.add_argument("--exporter", choices=("dynamo", "torchscript"), default="dynamo",
                        help="torch.export-based exporter (default) or the legacy one")
    parser.add_argument("--atol", type=float, default=1e-4,
                        help="parity tolerance against PyTorch (default: 1e-4)")
    parser.add_argument("--no-check", action="store_true", help="skip the onnxruntime check")
    parser.add_argument("--int8", action="store_true",
                        help="also write disp_net_int8.onnx (needs --calibration)")
    parser.add_argument("--calibration", metavar="PREPARED_DIR",
                        help="prepared data (egodepth prepare) whose train frames calibrate "
                        "--int8")
    parser.add_argument("--calibration-frames", type=int, default=DEFAULT_CALIBRATION_FRAMES,
                        help=f"frames to calibrate on (default: {DEFAULT_CALIBRATION_FRAMES})")
    parser.add_argument("--int8-rtol", type=float, default=DEFAULT_RTOL,
                        help="INT8 check: largest mean relative disparity difference "
                        f"(default: {DEFAULT_RTOL:g})")


def run(args: argparse.Namespace) -> int:
    from egodepth.commands import at_least
    from egodepth.errors import InputError
    from egodepth.export import export_onnx
    from egodepth.paths import output_dir

    at_least(args, height=1, width=1, calibration_frames=1, atol=0, int8_rtol=0)
    if args.int8 != (args.calibration is not None):
        raise InputError("--int8 and --calibration PREPARED_DIR go together (INT8 is "
                         "calibrated on prepared frames)")
    output_dir(args.onnx, "--onnx")
    try:
        result = export_onnx(
            args.checkpoint, args.onnx, height=args.height, width=args.width,
            opset=args.opset, exporter=args.exporter, check=not args.no_check, atol=args.atol,
            int8_calibration=args.calibration, num_calibration_frames=args.calibration_frames,
            int8_rtol=args.int8_rtol,
        )
    except RuntimeError as exc:
        if "parity" not in str(exc):
            raise
        print(f"egodepth export: {exc}")
        return 1
    passes_file = f", {result.pose_net_passes}" if result.pose_net_passes else ""
    print(f"egodepth export: {result.disp_net}, {result.pose_net}{passes_file} "
          f"({result.exporter}, opset {result.opset})")
    passes = result.pose_passes_in_checkpoint
    if passes > 1:
        print(pose_passes_warning(passes, result.pose_net_passes), file=sys.stderr)
    if result.max_abs_diff:
        worst = max(result.max_abs_diff.values())
        print(f"onnxruntime vs PyTorch: max |diff| = {worst:.2e} (tolerance {args.atol:g})")
    q = result.int8
    if q is not None:
        print(f"egodepth export: {q.path} (INT8, calibrated on {q.calibration_frames} frames)")
    if q is not None and q.disp_rel_mean is not None:
        print(f"INT8 vs PyTorch: disp max |diff| = {q.max_abs_diff[q.path.stem + '.disp']:.2e}, "
              f"relative mean {q.disp_rel_mean:.2e} / max {q.disp_rel_max:.2e} "
              f"(tolerance: mean {args.int8_rtol:g}); all outputs max |diff| = "
              f"{max(q.max_abs_diff.values()):.2e}")
    return 0


def pose_passes_warning(passes: int, passes_file) -> str:
    """What pose_net.onnx computes for a checkpoint that reads PoseNet in `passes` passes,
    and where the checkpoint's reading is."""
    return (
        f"egodepth export: warning: the checkpoint reads PoseNet in {passes} passes "
        f"(model.pose_passes={passes}), as eval-pose, demo and infer --intrinsics score and use "
        "it, but pose_net.onnx computes one reading (the first pass: the rotations of a single "
        "reading, which turn too little on unseen drives; metadata pose_passes_exported=1). "
        "The later passes need the camera intrinsics and rotate_views (each source turned back "
        "by the rotation so far, read again; translations stay the first pass's): "
        f"{passes_file} reads in all {passes}, with the intrinsics K [N,3,3] of the input "
        "frames as its third input"
    )
