"""DispNet latency at 128x416, batch 1: the peer's DispNetS, ours in PyTorch, ONNX fp32, INT8.

Prints JSON: the median wall time (ms) of one forward pass of each, measured in one process
in interleaved rounds (each round runs every engine once, in a rotating order), so load from
other jobs falls on all of them alike; and each one's speed-up over the peer (peer ms / ms).

- peer: SfmLearner-Pytorch's DispNetS in PyTorch, imported from --peer (its checkout,
  models/DispNetS.py; skipped when not given or absent);
- torch: egodepth's DispNet (--variant) in PyTorch, as `infer --engine torch` runs it;
- onnx_fp32 / onnx_int8: the same weights exported by `egodepth export` (--int8 with its
  calibration), run as `infer --engine onnxruntime [--int8]` runs them (onnx_engine).

Weights are random (latency does not depend on them) unless --checkpoint; INT8 is calibrated
on --calibration's prepared frames, else on 8 random images (the same graph, so the same
latency; its accuracy is eval_engines.py's business).

    .venv/bin/python benchmarks/depth_latency.py --peer /work/scratch/sfmlearner \
        [--rounds 30] [--threads 2] [--variant bf_attention]
"""

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from PIL import Image

from egodepth.checkpoint import save_checkpoint
from egodepth.config import Config
from egodepth.export import export_onnx
from egodepth.inference import load_networks
from egodepth.models import build_disp_net, build_pose_net
from egodepth.onnx_engine import open_disp_net
from egodepth.training.environment import cpu_model


def load_peer(path: str | None):
    """SfmLearner-Pytorch's DispNetS from its checkout, or (None, why not)."""
    if path is None:
        return None, "not given (--peer)"
    if not (Path(path) / "models" / "DispNetS.py").is_file():
        return None, f"{path}/models/DispNetS.py not found"
    sys.path.insert(0, str(path))
    try:
        from models.DispNetS import DispNetS
    finally:
        sys.path.remove(str(path))
    net = DispNetS()
    net.init_weights()
    return net.eval(), None


def random_prepared(root: Path, height: int, width: int, n: int = 8) -> Path:
    """A folder with n random frames and the train.txt that `export --calibration` reads."""
    seq = root / "random_seq"
    seq.mkdir(parents=True)
    gen = np.random.default_rng(0)
    for i in range(n):
        Image.fromarray(gen.integers(0, 256, (height, width, 3), dtype=np.uint8)).save(
            seq / f"{i:06d}.png")
    (root / "train.txt").write_text("".join(f"random_seq {i}\n" for i in range(n)))
    return root


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--peer", help="SfmLearner-Pytorch checkout (models/DispNetS.py)")
    parser.add_argument("--rounds", type=int, default=30, help="timed rounds")
    parser.add_argument("--warmup", type=int, default=3, help="untimed rounds first")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--height", type=int, default=128)
    parser.add_argument("--width", type=int, default=416)
    parser.add_argument("--variant", default="bf_attention")
    parser.add_argument("--checkpoint", help="time these weights (default: random)")
    parser.add_argument("--calibration", help="prepared folder to calibrate INT8 on")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    h, w = args.height, args.width

    peer, peer_missing = load_peer(args.peer)
    img = torch.rand(1, 3, h, w, generator=torch.Generator().manual_seed(0))
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        ckpt = args.checkpoint
        if ckpt is None:
            cfg = Config(variant=args.variant)
            cfg.data.height, cfg.data.width = h, w
            torch.manual_seed(0)
            ckpt = tmp / "model.pt"
            save_checkpoint(ckpt, {"config": cfg.to_dict(),
                                   "disp_net": build_disp_net(cfg).state_dict(),
                                   "pose_net": build_pose_net(cfg).state_dict()})
        disp_net, _, cfg = load_networks(ckpt, "cpu")
        calibration = args.calibration or random_prepared(tmp / "prepared", h, w)
        t0 = time.perf_counter()
        exported = export_onnx(ckpt, tmp / "onnx", height=h, width=w,
                               int8_calibration=calibration)
        export_s = time.perf_counter() - t0
        engines = {}
        if peer is not None:
            engines["peer_torch"] = lambda: peer(img)
        engines["torch"] = lambda: disp_net(img)
        for name, int8 in (("onnx_fp32", False), ("onnx_int8", True)):
            net = open_disp_net(tmp / "onnx", int8=int8, height=h, width=w,
                                threads=args.threads)
            engines[name] = lambda net=net: net(img)

        load_before = os.getloadavg()
        times = {name: [] for name in engines}
        names = list(engines)
        with torch.inference_mode():
            for r in range(args.warmup + args.rounds):
                for k in range(len(names)):
                    name = names[(r + k) % len(names)]
                    t = time.perf_counter()
                    engines[name]()
                    if r >= args.warmup:
                        times[name].append(time.perf_counter() - t)
        load_after = os.getloadavg()

    med = {n: 1000.0 * statistics.median(t) for n, t in times.items()}
    quart = {n: [round(1000.0 * q, 1) for q in np.percentile(t, [25, 75])]
             for n, t in times.items()}
    out = {
        "benchmark": "depth_latency",
        "input": {"height": h, "width": w, "batch": 1, "variant": cfg.variant,
                  "model_width": cfg.model.width,
                  "weights": "random" if args.checkpoint is None else str(args.checkpoint)},
        "median_ms": {n: round(v, 2) for n, v in med.items()},
        "quartiles_ms": quart,
        "speedup_vs_peer": ({n: round(med["peer_torch"] / v, 2) for n, v in med.items()}
                            if "peer_torch" in med else None),
        "speedup_vs_torch": {n: round(med["torch"] / v, 2) for n, v in med.items()},
        "peer": args.peer if peer is not None else f"skipped: {peer_missing}",
        "int8": {"calibration": str(args.calibration or "8 random frames"),
                 "disp_rel_diff_mean": exported.int8.disp_rel_mean,
                 "disp_max_abs_diff": exported.int8.max_abs_diff.get("disp_net_int8.disp")},
        "export_s": round(export_s, 1),
        "rounds": args.rounds,
        "threads": args.threads,
        "load_average_1min": {"before": round(load_before[0], 2),
                              "after": round(load_after[0], 2)},
        "cpu": cpu_model(),
        "cpu_count": os.cpu_count(),
        "torch": torch.__version__,
        "onnxruntime": __import__("onnxruntime").__version__,
    }
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
