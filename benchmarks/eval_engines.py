"""The accuracy cost of each engine: eval-depth's metrics with DispNet in PyTorch, ONNX fp32
and ONNX INT8, on one world's test frames.

Prints JSON: per engine the KITTI Eigen protocol's mean metrics (eval-depth's defaults:
velodyne-x ground truth, Garg crop, 80 m cap, per-image median scaling) and each metric's
difference from PyTorch's. The images, the resizing and the protocol are eval-depth's
(evaluation._net.predict_depths, evaluation.depth.evaluate_eigen); only the network runs
elsewhere, as `infer --engine onnxruntime [--int8]` runs it (onnx_engine).

    egodepth export --checkpoint RUN --onnx ONNX --int8 --calibration PREPARED
    .venv/bin/python benchmarks/eval_engines.py --checkpoint RUN --kitti-raw WORLD/raw \
        --onnx ONNX
"""

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import torch

from egodepth.checkpoint import resolve_checkpoint
from egodepth.evaluation import depth as D
from egodepth.evaluation._net import predict_depths
from egodepth.inference import load_networks
from egodepth.onnx_engine import open_disp_net


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", required=True, help="checkpoint file or run folder")
    parser.add_argument("--kitti-raw", required=True,
                        help="KITTI raw root with its own test_files_eigen.txt (a world's raw/)")
    parser.add_argument("--onnx", required=True, help="the folder egodepth export wrote")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--batch-size", type=int, default=8)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    root = Path(args.kitti_raw)
    frames = D.load_file_list(root / "test_files_eigen.txt")
    paths = [f.image_path(root) for f in frames]
    ckpt = resolve_checkpoint(args.checkpoint)
    disp_net, _, cfg = load_networks(ckpt, "cpu")
    h, w = cfg.data.height, cfg.data.width
    engines = {"torch": disp_net}
    for name, int8 in (("onnx_fp32", False), ("onnx_int8", True)):
        if (Path(args.onnx) / ("disp_net_int8.onnx" if int8 else "disp_net.onnx")).is_file():
            engines[name] = open_disp_net(args.onnx, int8=int8, height=h, width=w,
                                          threads=args.threads)

    results, seconds = {}, {}
    with tempfile.TemporaryDirectory() as cache:  # GT maps: computed once, shared
        for name, net in engines.items():
            t0 = time.perf_counter()
            depths = [d for d, _ in predict_depths(net, paths, h, w, "cpu", args.batch_size)]
            seconds[name] = round(time.perf_counter() - t0, 2)
            ev = D.evaluate_eigen(root, frames, depths, cache_dir=cache, progress=False,
                                  source=name)
            results[name] = {k: float(v) for k, v in ev.mean.items()}
    ref = results["torch"]
    print(json.dumps({
        "benchmark": "eval_engines",
        "checkpoint": str(ckpt),
        "kitti_raw": str(root),
        "frames": len(frames),
        "network_size": [h, w],
        "metrics": results,
        "minus_torch": {n: {k: v - ref[k] for k, v in m.items()} for n, m in results.items()
                        if n != "torch"},
        "predict_s": seconds,
        "threads": args.threads,
        "load_average_1min": round(os.getloadavg()[0], 2),
    }, indent=1))


if __name__ == "__main__":
    main()
