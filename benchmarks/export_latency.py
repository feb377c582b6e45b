"""Inference latency of DispNet and PoseNet: torch fp32, torch bf16 (CPU autocast), onnxruntime.

Prints JSON: the median wall time (ms) of one forward pass at 128x416, batch 1, of the
full-width networks (bf_attention variant: DispNet with gates, PoseNet without ExpNet; a
3-frame snippet, so PoseNet sees 1 target + 2 sources), for each runtime, measured in the
same run on the same threads. Weights are random: latency does not depend on them. The
ONNX files come from `egodepth.export.export_onnx`, parity-checked against PyTorch.

    .venv/bin/python benchmarks/export_latency.py [--runs 20] [--threads N]

On a machine busy with other work use --threads 1: with more threads than free cores,
PyTorch's OpenMP workers spin-wait for each other and a 25 ms PoseNet pass takes 400 ms.
"""

import argparse
import json
import os
import platform
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from egodepth.checkpoint import save_checkpoint
from egodepth.config import Config
from egodepth.export import DispNetForExport, PoseNetForExport, export_onnx
from egodepth.models import build_disp_net, build_pose_net


def median_ms(fn, runs, budget_s, warmup=2):
    """Median of `runs` timed calls, or of as many as fit in budget_s (at least 3): bf16 on a
    CPU without native bf16 (no AVX512-BF16/AMX) can be 10x slower than fp32."""
    for _ in range(warmup):
        fn()
    times = []
    start = time.perf_counter()
    while len(times) < runs and (len(times) < 3 or time.perf_counter() - start < budget_s):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1000.0 * statistics.median(times), len(times)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=20, help="timed runs per measurement")
    parser.add_argument("--budget", type=float, default=20.0,
                        help="seconds per measurement, after at least 3 runs")
    parser.add_argument("--threads", type=int, default=os.cpu_count())
    parser.add_argument("--height", type=int, default=128)
    parser.add_argument("--width", type=int, default=416)
    parser.add_argument("--variant", default="bf_attention")
    parser.add_argument("--exporter", default="dynamo", choices=("dynamo", "torchscript"))
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    cfg = Config(variant=args.variant)
    cfg.data.height, cfg.data.width = args.height, args.width
    torch.manual_seed(0)
    disp_net, pose_net = build_disp_net(cfg).eval(), build_pose_net(cfg).eval()
    disp = DispNetForExport(disp_net).eval()
    pose = PoseNetForExport(pose_net, cfg.model.rotation).eval()
    s = cfg.data.snippet_length - 1
    img = torch.rand(1, 3, args.height, args.width)
    srcs = torch.rand(1, s, 3, args.height, args.width)

    import onnxruntime as ort

    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        ckpt = Path(tmp) / "model.pt"
        save_checkpoint(ckpt, {"config": cfg.to_dict(), "disp_net": disp_net.state_dict(),
                               "pose_net": pose_net.state_dict()})
        exported = export_onnx(ckpt, Path(tmp) / "onnx", exporter=args.exporter)
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = args.threads
        opts.log_severity_level = 3
        disp_ort = ort.InferenceSession(str(exported.disp_net), opts,
                                        providers=["CPUExecutionProvider"])
        pose_ort = ort.InferenceSession(str(exported.pose_net), opts,
                                        providers=["CPUExecutionProvider"])
        img_np, srcs_np = img.numpy(), srcs.numpy()

        def bf16(fn):
            def run():
                with torch.autocast("cpu", dtype=torch.bfloat16):
                    fn()
            return run

        with torch.inference_mode():
            for name, fn in {
                "disp_net": lambda: disp(img),
                "pose_net": lambda: pose(img, srcs),
            }.items():
                results[name] = {
                    "torch_fp32": median_ms(fn, args.runs, args.budget),
                    "torch_bf16_autocast": median_ms(bf16(fn), args.runs, args.budget),
                }
            with torch.autocast("cpu", dtype=torch.bfloat16):
                bf16_disp = disp(img)[0].float()
            fp32_disp = disp(img)[0]
        results["disp_net"]["onnxruntime"] = median_ms(
            lambda: disp_ort.run(None, {"image": img_np}), args.runs, args.budget)
        results["pose_net"]["onnxruntime"] = median_ms(
            lambda: pose_ort.run(None, {"target": img_np, "sources": srcs_np}), args.runs,
            args.budget)

    table = {}
    for net, r in results.items():
        table[net] = {f"{k}_ms": round(ms, 2) for k, (ms, _) in r.items()}
        table[net]["runs"] = {k: n for k, (_, n) in r.items()}
        fp32 = r["torch_fp32"][0]
        table[net]["onnxruntime_speedup_vs_fp32"] = round(fp32 / r["onnxruntime"][0], 2)
        table[net]["bf16_speedup_vs_fp32"] = round(fp32 / r["torch_bf16_autocast"][0], 2)
    print(json.dumps({
        "benchmark": "export_latency",
        "input": {"height": args.height, "width": args.width, "batch": 1,
                  "variant": args.variant, "pose_sources": s},
        "params_millions": {
            "disp_net": sum(p.numel() for p in disp_net.parameters()) / 1e6,
            "pose_net": sum(p.numel() for p in pose_net.parameters()) / 1e6,
        },
        "results": table,
        "onnx_parity_max_abs_diff": max(exported.max_abs_diff.values()),
        "bf16_disp_max_rel_diff": float(np.max(np.abs(
            ((bf16_disp - fp32_disp) / fp32_disp).numpy()))),
        "load_average_1min": os.getloadavg()[0],
        "runs": args.runs,
        "threads": args.threads,
        "exporter": args.exporter,
        "torch": torch.__version__,
        "onnxruntime": ort.__version__,
        "cpu": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
    }, indent=1))


if __name__ == "__main__":
    main()
