"""Training-step throughput per variant, fp32 vs bf16 autocast, and a 200-step loss curve.

  .venv/bin/python benchmarks/train_step.py [--device cpu] [--steps 5] [--curve-steps 200]

Part 1 times a full optimizer step (DepthPoseSystem forward, backward, Adam) at the paper's
128x416, batch 4, full-width networks, for each variant in fp32 and under bf16 autocast
(networks in bf16, warping and losses in fp32, as the trainer runs them).
Part 2 trains the same seeded system twice for --curve-steps steps on the same batches,
once per precision (smaller images by default so it takes minutes on a CPU), and prints both
loss curves as means over windows of 20 steps. The data are a synthetic textured scene seen
by a camera translating sideways, generated here so the benchmark needs no prepared folder.
Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time

import torch

from egodepth.config import load_config
from egodepth.data.batch import Batch
from egodepth.training.trainer import autocast, autocast_dtype, build_system

VARIANTS = ("baseline", "bf", "attention", "bf_attention")


def synthetic_batch(b: int, h: int, w: int, seed: int) -> Batch:
    """tgt [b,3,h,w], srcs [b,2,3,h,w]: the target texture shifted by -+2 px, K [b,3,3]."""
    g = torch.Generator().manual_seed(seed)
    shift = 2
    tex = torch.rand(b, 3, h // 8 + 1, (w + 2 * shift) // 8 + 1, generator=g)
    tex = torch.nn.functional.interpolate(tex, size=(h, w + 2 * shift), mode="bilinear")
    tgt = tex[..., shift : shift + w]
    srcs = torch.stack([tex[..., :w], tex[..., 2 * shift : 2 * shift + w]], dim=1)
    K = torch.tensor([[w * 0.58, 0, w / 2], [0, h * 1.92, h / 2], [0, 0, 1.0]]).repeat(b, 1, 1)
    return Batch(tgt=tgt.contiguous(), srcs=srcs.contiguous(), K=K)


def make(variant: str, h: int, w: int, width: float, batch: int, device: torch.device):
    cfg = load_config(
        None,
        [
            f"variant={variant}",
            f"model.width={width}",
            f"data.height={h}",
            f"data.width={w}",
            f"optim.batch_size={batch}",
        ],
    )
    torch.manual_seed(0)
    system, _, _ = build_system(cfg)
    system.to(device).train()
    opt = torch.optim.Adam(system.parameters(), lr=cfg.optim.lr, betas=(cfg.optim.beta1, 0.999))
    return cfg, system, opt


def step(system, opt, batch: Batch, device, dtype) -> float:
    with autocast(device, dtype):
        out = system(batch)
    opt.zero_grad(set_to_none=True)
    out.total.float().backward()
    opt.step()
    return float(out.total.detach())


def sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def throughput(args, device) -> dict:
    results = {}
    batch = synthetic_batch(args.batch, args.height, args.width, seed=0).to(device)
    for variant in VARIANTS:
        row = {}
        for precision in ("32", "bf16"):
            dtype = autocast_dtype(precision, device)
            _, system, opt = make(variant, args.height, args.width, 1.0, args.batch, device)
            for _ in range(args.warmup):
                step(system, opt, batch, device, dtype)
            sync(device)
            t0 = time.perf_counter()
            for _ in range(args.steps):
                step(system, opt, batch, device, dtype)
            sync(device)
            dt = time.perf_counter() - t0
            row["fp32" if precision == "32" else "bf16"] = args.steps * args.batch / dt
            # partial figures as they come: a full-size bf16 step is slow on CPUs without bf16
            print(
                f"{variant} {precision}: {args.steps * args.batch / dt:.3f} samples/s",
                file=sys.stderr,
                flush=True,
            )
        row["bf16_speedup"] = row["bf16"] / row["fp32"]
        results[variant] = {k: round(v, 3) for k, v in row.items()}
    return results


def loss_curves(args, device) -> dict:
    h, w, width = args.curve_height, args.curve_width, args.curve_net_width
    batches = [synthetic_batch(args.batch, h, w, seed=100 + i).to(device) for i in range(16)]
    curves = {}
    for precision in ("32", "bf16"):
        dtype = autocast_dtype(precision, device)
        _, system, opt = make("bf_attention", h, w, width, args.batch, device)
        g = torch.Generator().manual_seed(1)
        order = torch.cat([torch.randperm(16, generator=g) for _ in range(args.curve_steps)])
        losses = [
            step(system, opt, batches[int(order[i])], device, dtype)
            for i in range(args.curve_steps)
        ]
        curves["fp32" if precision == "32" else "bf16"] = losses
    win = 20
    means = {
        k: [round(sum(v[i : i + win]) / len(v[i : i + win]), 5) for i in range(0, len(v), win)]
        for k, v in curves.items()
    }
    diffs = [abs(a - b) for a, b in zip(means["fp32"], means["bf16"], strict=True)]
    # noise floor: the step-to-step spread of the fp32 curve inside its last window
    last = curves["fp32"][-win:]
    mu = sum(last) / len(last)
    spread = (sum((x - mu) ** 2 for x in last) / len(last)) ** 0.5
    return {
        "variant": "bf_attention",
        "image": [h, w],
        "net_width": width,
        "batch": args.batch,
        "steps": args.curve_steps,
        "window": win,
        "fp32_window_means": means["fp32"],
        "bf16_window_means": means["bf16"],
        "max_window_abs_diff": round(max(diffs), 5),
        "fp32_last_window_std": round(spread, 5),
        "first_loss": {k: round(v[0], 5) for k, v in curves.items()},
        "last_window_mean": {k: v[-1] for k, v in means.items()},
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    p.add_argument("--height", type=int, default=128)
    p.add_argument("--width", type=int, default=416)
    p.add_argument("--batch", type=int, default=4)
    p.add_argument("--warmup", type=int, default=2)
    p.add_argument("--steps", type=int, default=5)
    p.add_argument("--curve-steps", type=int, default=200)
    p.add_argument("--curve-height", type=int, default=64)
    p.add_argument("--curve-width", type=int, default=208)
    p.add_argument("--curve-net-width", type=float, default=0.5)
    p.add_argument("--skip-curve", action="store_true")
    args = p.parse_args()
    device = torch.device(args.device)
    out = {
        "benchmark": "train_step",
        "device": str(device),
        "cpu": platform.processor() or platform.machine(),
        "torch": torch.__version__,
        "threads": torch.get_num_threads(),
        "image": [args.height, args.width],
        "batch": args.batch,
        "timed_steps": args.steps,
        "samples_per_s": throughput(args, device),
    }
    if device.type == "cuda":
        out["gpu"] = torch.cuda.get_device_name(device)
    if not args.skip_curve:
        out["loss_curve"] = loss_curves(args, device)
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
