"""What PoseNet's options cost a training step (docs/learning.md sections 20, 23, 24):
`cpu_small` as it is, with `model.pose_mirrored=true loss.mirror_consistency=1`, with the
mirror about the principal point (`model.pose_mirror_cx=0.49`, a flip plus a bilinear shift),
and with the local-contrast input (`model.pose_input_norm=local_contrast`, its 9-pixel window
and a 25-pixel one, `model.pose_contrast_window=25`, section 24). One full
optimizer step each (forward, backward, Adam) on one random batch of 4 five-frame snippets at
64x208, round-robin so that load on a shared machine hits all alike; median of the rounds
after two warm-up rounds. Prints JSON: seconds a step and the ratio to `cpu_small`.

    .venv/bin/python benchmarks/mirror_cost.py [--rounds 8] [--threads 1]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import torch
from model_overhead import make_batch  # benchmarks/ is on sys.path when run as a script

from egodepth.config import load_config, preset_path
from egodepth.training.trainer import build_system

RUNS = {
    "cpu_small": [],
    "mirrored + consistency": ["model.pose_mirrored=true", "loss.mirror_consistency=1"],
    "mirrored about cx": ["model.pose_mirrored=true", "loss.mirror_consistency=1",
                          "model.pose_mirror_cx=0.49"],
    "local-contrast input": ["model.pose_input_norm=local_contrast"],
    "local-contrast input, window 25": ["model.pose_input_norm=local_contrast",
                                        "model.pose_contrast_window=25"],
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=8)
    ap.add_argument("--threads", type=int, default=1)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    batch = make_batch(4, 64, 208, 4, torch.device("cpu"))
    systems = {}
    for name, overrides in RUNS.items():
        torch.manual_seed(0)
        system, _, _ = build_system(load_config(preset_path("cpu_small"), overrides))
        systems[name] = (system, torch.optim.Adam(system.parameters(), 1e-4))
    times = {name: [] for name in RUNS}
    for _ in range(a.rounds):
        for name, (system, opt) in systems.items():
            t0 = time.perf_counter()
            opt.zero_grad()
            system(batch).total.backward()
            opt.step()
            times[name].append(time.perf_counter() - t0)
    step_s = {name: statistics.median(t[2:]) for name, t in times.items()}
    print(json.dumps({"threads": a.threads, "step_s": step_s,
                      "ratio": {n: s / step_s["cpu_small"] for n, s in step_s.items()}}))


if __name__ == "__main__":
    main()
