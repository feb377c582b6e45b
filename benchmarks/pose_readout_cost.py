"""What a pose read-out costs a snippet at test time (docs/learning.md section 21): PoseNet's
single reading (the paper's protocol), `eval-pose --pose-passes 3 / 5` (PoseNet read again on
its sources turned back by the rotation read so far) and `--refine-steps 50` (Adam on each
snippet's photometric loss, with DispNet's depth). `cpu_small` with the mirror
(`model.pose_mirrored=true`), untrained weights, one batch of 8 five-frame snippets at
64x208, round-robin; median of the rounds after one warm-up round. Prints JSON: milliseconds
a snippet and the ratio to the single reading.

    .venv/bin/python benchmarks/pose_readout_cost.py [--rounds 5] [--threads 1]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import torch
from model_overhead import make_batch  # benchmarks/ is on sys.path when run as a script

from egodepth.config import load_config, preset_path
from egodepth.evaluation.derotate import derotated_poses
from egodepth.evaluation.refine import refine_poses
from egodepth.training.trainer import build_system


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--threads", type=int, default=1)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    system, _, _ = build_system(load_config(preset_path("cpu_small"),
                                            ["model.pose_mirrored=true"]))
    system.eval()
    net = system.pose_net
    batch = make_batch(8, 64, 208, 4, torch.device("cpu"))
    tgt, srcs, K = batch.tgt, batch.srcs, batch.K

    def single():
        with torch.no_grad():
            return net(tgt, srcs, with_masks=False)

    def passes(n):
        with torch.no_grad():
            return derotated_poses(net, tgt, srcs, K, single().pose_vec, passes=n)

    readouts = {
        "single reading": single,
        "3 passes": lambda: passes(3),
        "5 passes": lambda: passes(5),
        "refined, 50 steps": lambda: refine_poses(system, tgt, srcs, K, single(), steps=50),
    }
    times = {name: [] for name in readouts}
    for _ in range(a.rounds + 1):
        for name, fn in readouts.items():
            t0 = time.perf_counter()
            fn()
            times[name].append((time.perf_counter() - t0) / len(tgt) * 1e3)
    ms = {name: statistics.median(t[1:]) for name, t in times.items()}
    print(json.dumps({"threads": a.threads, "ms_per_snippet": ms,
                      "ratio": {n: v / ms["single reading"] for n, v in ms.items()}}))


if __name__ == "__main__":
    main()
