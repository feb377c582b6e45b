"""One optimizer step over a preset's parameters: torch's Adam, its foreach and fused kernels.

  .venv/bin/python benchmarks/adam_step.py [--config cpu_small] [--threads 1] [--rounds 10]

Three copies of the preset's freshly built parameters, each with its optimizer, get the same
random gradients every round (a new draw each round) and step in turn (the order rotating
over the rounds); the first 2 rounds are left out of the timing. Prints one JSON object: the
median seconds a step of each, their speed against torch's default (the single-tensor loop
on a CPU), and how far each one's parameters are from the default's after all rounds (0: the
same bits).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

import torch

from egodepth.config import load_config, preset_path
from egodepth.training.trainer import build_system


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="cpu_small")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--rounds", type=int, default=10)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    cfg = load_config(preset_path(a.config), [])
    torch.manual_seed(0)
    system, _, _ = build_system(cfg)
    base = [p.detach().clone() for p in system.parameters()]
    o = cfg.optim
    kw = {"lr": o.lr, "betas": (o.beta1, o.beta2), "weight_decay": o.weight_decay}
    makers = {"torch_default": lambda ps: torch.optim.Adam(ps, **kw),
              "torch_foreach": lambda ps: torch.optim.Adam(ps, foreach=True, **kw),
              "torch_fused": lambda ps: torch.optim.Adam(ps, fused=True, **kw)}
    params = {k: [p.clone().requires_grad_() for p in base] for k in makers}
    opts = {k: m(params[k]) for k, m in makers.items()}
    times = {k: [] for k in makers}
    g = torch.Generator().manual_seed(1)
    load = os.getloadavg()
    names = list(makers)
    for r in range(a.rounds):
        grads = [torch.randn(p.shape, generator=g) * 1e-2 for p in base]
        for k in names[r % 3:] + names[:r % 3]:
            for p, gr in zip(params[k], grads, strict=True):
                p.grad = gr.clone()
            t0 = time.perf_counter()
            opts[k].step()
            times[k].append(time.perf_counter() - t0)
    med = {k: statistics.median(v[2:]) for k, v in times.items()}
    ref = params["torch_default"]
    print(json.dumps({
        "config": a.config, "threads": a.threads, "rounds": a.rounds,
        "tensors": len(base), "numbers": sum(p.numel() for p in base),
        "load_average_before": [round(x, 2) for x in load],
        "seconds_per_step_median": {k: round(v, 4) for k, v in med.items()},
        "speed_vs_torch_default": {k: round(med["torch_default"] / v, 2) for k, v in med.items()},
        "max_abs_param_diff_vs_default": {
            k: max(float((p - q).detach().abs().max()) for p, q in zip(params[k], ref, strict=True))
            for k in makers},
    }, indent=1))


if __name__ == "__main__":
    main()
