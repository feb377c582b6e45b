"""Export DispNet and PoseNet to ONNX and check onnxruntime against PyTorch.

Writes DIR/disp_net.onnx (input "image" [N,3,H,W] RGB in [0,1]; output "disp", the finest
disparity, depth = 1 / disp up to scale, plus "alpha_0".."alpha_5" for attention models)
and DIR/pose_net.onnx (inputs "target" [N,3,H,W], "sources" [N,S,3,H,W] in time order;
outputs "pose_vec" [N,S,D] and "T_src_from_tgt" [N,S,4,4]). N is dynamic, H x W fixed.
Exits 1 if any output differs from PyTorch's by more than --atol.
"""

from __future__ import annotations

import argparse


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


def run(args: argparse.Namespace) -> int:
    from egodepth.commands import at_least
    from egodepth.export import export_onnx
    from egodepth.paths import output_dir

    at_least(args, height=1, width=1)
    output_dir(args.onnx, "--onnx")
    try:
        result = export_onnx(
            args.checkpoint, args.onnx, height=args.height, width=args.width,
            opset=args.opset, exporter=args.exporter, check=not args.no_check, atol=args.atol,
        )
    except RuntimeError as exc:
        if "parity" not in str(exc):
            raise
        print(f"egodepth export: {exc}")
        return 1
    print(f"egodepth export: {result.disp_net}, {result.pose_net} ({result.exporter}, "
          f"opset {result.opset})")
    if result.max_abs_diff:
        worst = max(result.max_abs_diff.values())
        print(f"onnxruntime vs PyTorch: max |diff| = {worst:.2e} (tolerance {args.atol:g})")
    return 0
