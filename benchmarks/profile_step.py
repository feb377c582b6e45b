"""Where a training step's time goes: torch.profiler over a preset's steps on random data.

  .venv/bin/python benchmarks/profile_step.py [--config cpu_small] [--steps 10] [--threads 1]

Builds the preset's system (its image size, batch and snippet length), makes one synthetic
batch (a smooth random texture shifted by a pixel a frame), runs --warmup steps, then
profiles --steps full optimizer steps (the trainer's optimizer, `build_optimizer`; gradient
clipping, off in cpu_small, is left out). The forward is split into its parts by wrapping
DispNet, PoseNet, the extra PoseNet passes, the photometric loss over the scales and the
DispNet terms in record_function labels (in this script only: the library has no profiling
hooks); backward and Adam are timed as a whole. Prints one JSON object: the seconds a step
of each part, their shares, and the 15 operators with the most self CPU time.
"""

from __future__ import annotations

import argparse
import functools
import json
import time

import torch
from step_speed import synthetic_tensors  # this folder's sibling script
from torch.profiler import ProfilerActivity, profile, record_function

from egodepth.config import load_config, preset_path
from egodepth.data.batch import Batch
from egodepth.training import system as system_module
from egodepth.training import trainer as trainer_module
from egodepth.training.environment import cpu_model
from egodepth.training.trainer import build_system

PARTS = ("dispnet", "posenet", "pose_passes", "photometric", "disp_terms", "backward", "adam")


def synthetic_batch(b: int, s: int, h: int, w: int, seed: int = 0) -> Batch:
    """step_speed's batch (one texture shifted by a pixel a frame) as a Batch."""
    tgt, srcs, K = synthetic_tensors(b, s, h, w, seed)
    return Batch(tgt=tgt, srcs=srcs, K=K)


def labelled(name: str, fn):
    @functools.wraps(fn)
    def run(*args, **kwargs):
        with record_function(name):
            return fn(*args, **kwargs)
    return run


def instrument(system) -> None:
    """record_function labels around the forward's parts, on this instance only."""
    system.disp_net.forward = labelled("dispnet", system.disp_net.forward)
    system.pose_net.forward = labelled("posenet", system.pose_net.forward)
    system.photometric = labelled("photometric", system.photometric)
    system._disp_terms = labelled("disp_terms", system._disp_terms)
    system_module.derotated_poses = labelled("pose_passes", system_module.derotated_poses)


def one_step(system, opt, batch) -> None:
    out = system(batch)
    opt.zero_grad(set_to_none=True)
    with record_function("backward"):
        out.total.backward()
    with record_function("adam"):
        opt.step()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="cpu_small")
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--warmup", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("overrides", nargs="*", help="key=value config overrides")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    cfg = load_config(preset_path(a.config), a.overrides)
    torch.manual_seed(0)
    system, _, _ = build_system(cfg)
    system.train()
    params = [p for p in system.parameters() if p.requires_grad]
    if hasattr(trainer_module, "build_optimizer"):  # the trainer's optimizer
        opt = trainer_module.build_optimizer(cfg, params, torch.device("cpu"))
    else:  # a checkout from before build_optimizer: the Adam its trainer built
        opt = torch.optim.Adam(params, lr=cfg.optim.lr, betas=(cfg.optim.beta1, cfg.optim.beta2),
                               weight_decay=cfg.optim.weight_decay)
    batch = synthetic_batch(cfg.optim.batch_size, cfg.data.snippet_length - 1,
                            cfg.data.height, cfg.data.width)
    instrument(system)
    for _ in range(a.warmup):
        one_step(system, opt, batch)
    t0 = time.perf_counter()
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for _ in range(a.steps):
            one_step(system, opt, batch)
    wall = (time.perf_counter() - t0) / a.steps
    events = {e.key: e for e in prof.key_averages()}
    # a label's CPU total holds its children; the extra passes call PoseNet again, so
    # posenet's total counts them too and pose_passes' own figure is the rotation warps and
    # the passes' PoseNet readings together
    part = {p: events[p].cpu_time_total / 1e6 / a.steps for p in PARTS if p in events}
    ops = sorted((e for e in prof.key_averages() if e.key not in PARTS),
                 key=lambda e: e.self_cpu_time_total, reverse=True)[:15]
    print(json.dumps({
        "config": a.config, "overrides": a.overrides, "threads": a.threads,
        "batch": cfg.optim.batch_size, "image": [cfg.data.height, cfg.data.width],
        "snippet": cfg.data.snippet_length, "cpu": cpu_model(),
        "seconds_per_step": round(wall, 4),
        "parts_seconds_per_step": {k: round(v, 4) for k, v in part.items()},
        "parts_share_of_step": {k: round(v / wall, 3) for k, v in part.items()},
        "top_ops_self_seconds_per_step": {
            e.key: round(e.self_cpu_time_total / 1e6 / a.steps, 4) for e in ops},
    }, indent=1))


if __name__ == "__main__":
    main()
