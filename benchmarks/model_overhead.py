"""Parameters and training-step time of the four variants (paper: gates add 5-10 % parameters
and 10-25 % training time; BF adds a negligible time).

For each variant: parameters of DispNet, PoseNet (+ExpNet) and their sum, and the median time
of one training step (forward of DepthPoseSystem, backward, Adam step) on a random batch.
The attention variants drop ExpNet, so their whole step can be cheaper than the baseline's;
the gates' own cost is isolated by also timing DispNet alone (forward + backward of the sum of
its disparities) with and without gates. Everything is timed round-robin (one step of each
per round) so that load on a shared machine hits all alike. Prints JSON.

    .venv/bin/python benchmarks/model_overhead.py [--steps 5] [--device cpu]
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time

import torch

from egodepth.config import VARIANTS, Config
from egodepth.data.batch import Batch
from egodepth.models import DispNet, build_disp_net, build_pose_net
from egodepth.training.system import DepthPoseSystem


def n_params(module: torch.nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def make_batch(b: int, h: int, w: int, s: int, device: torch.device) -> Batch:
    g = torch.Generator().manual_seed(0)
    K = torch.tensor([[0.58 * w, 0, w / 2 - 0.5], [0, 1.92 * h, h / 2 - 0.5], [0, 0, 1]])
    return Batch(
        tgt=torch.rand(b, 3, h, w, generator=g),
        srcs=torch.rand(b, s, 3, h, w, generator=g),
        K=K.expand(b, 3, 3).clone(),
    ).to(device)


def sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--height", type=int, default=128)
    ap.add_argument("--width", type=int, default=416)
    ap.add_argument("--batch", type=int, default=4)
    ap.add_argument("--net-width", type=float, default=1.0)
    ap.add_argument("--warmup", type=int, default=1)
    ap.add_argument("--steps", type=int, default=5)
    ap.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    args = ap.parse_args()
    device = torch.device(args.device)

    systems, opts, result = {}, {}, {}
    for variant in VARIANTS:
        cfg = Config(variant=variant)
        cfg.model.width = args.net_width
        torch.manual_seed(0)
        system = DepthPoseSystem(build_disp_net(cfg), build_pose_net(cfg), cfg).to(device)
        systems[variant] = system
        opts[variant] = torch.optim.Adam(system.parameters(), lr=2e-4)
        result[variant] = {
            "params_disp_net": n_params(system.disp_net),
            "params_pose_net": n_params(system.pose_net),
            "params_total": n_params(system),
        }
    batch = make_batch(args.batch, args.height, args.width, 2, device)
    torch.manual_seed(0)
    disp_only = {
        "disp_net_plain": DispNet(width=args.net_width).to(device),
        "disp_net_gated": DispNet(width=args.net_width, attention=True).to(device),
    }

    times: dict[str, list[float]] = {v: [] for v in [*VARIANTS, *disp_only]}
    for i in range(args.warmup + args.steps):
        for name, net in disp_only.items():
            sync(device)
            t0 = time.perf_counter()
            net.zero_grad(set_to_none=True)
            sum(d.sum() for d in net(batch.tgt).disps).backward()
            sync(device)
            if i >= args.warmup:
                times[name].append(time.perf_counter() - t0)
        for variant in VARIANTS:
            sync(device)
            t0 = time.perf_counter()
            out = systems[variant](batch)
            opts[variant].zero_grad(set_to_none=True)
            out.total.backward()
            opts[variant].step()
            sync(device)
            if i >= args.warmup:
                times[variant].append(time.perf_counter() - t0)
    for variant in VARIANTS:
        result[variant]["step_s_median"] = round(statistics.median(times[variant]), 4)
        result[variant]["step_s_min"] = round(min(times[variant]), 4)
        result[variant]["step_s_all"] = [round(t, 4) for t in times[variant]]

    for name in disp_only:
        result[name] = {
            "step_s_median": round(statistics.median(times[name]), 4),
            "step_s_min": round(min(times[name]), 4),
            "step_s_all": [round(t, 4) for t in times[name]],
        }

    def ratio(a: str, b: str, key: str) -> float:
        return round(result[a][key] / result[b][key], 4)

    gate_params = result["attention"]["params_disp_net"] - result["baseline"]["params_disp_net"]
    overhead = {
        "gate_params": gate_params,
        "gate_params_over_disp_net": round(gate_params / result["baseline"]["params_disp_net"], 4),
        "params_attention_over_baseline": ratio("attention", "baseline", "params_total"),
        "disp_net_step_time_gated_over_plain": ratio(
            "disp_net_gated", "disp_net_plain", "step_s_median"
        ),
        "disp_net_step_time_gated_over_plain_min": ratio(
            "disp_net_gated", "disp_net_plain", "step_s_min"
        ),
        "step_time_attention_over_baseline": ratio("attention", "baseline", "step_s_median"),
        "step_time_bf_over_baseline": ratio("bf", "baseline", "step_s_median"),
        "step_time_bf_attention_over_bf": ratio("bf_attention", "bf", "step_s_median"),
    }
    print(json.dumps({
        "setup": {
            "input": [args.batch, 3, args.height, args.width], "net_width": args.net_width,
            "device": str(device),
            "device_name": (torch.cuda.get_device_name(device) if device.type == "cuda"
                            else platform.processor() or platform.machine()),
            "torch_threads": torch.get_num_threads(), "torch": torch.__version__,
            "warmup": args.warmup, "steps": args.steps,
            "step": "DepthPoseSystem forward + backward + Adam step, float32",
        },
        "results": result,
        "overhead": overhead,
    }, indent=2))


if __name__ == "__main__":
    main()
