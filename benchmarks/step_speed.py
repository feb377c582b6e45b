"""A preset's training step, this checkout's code against another checkout's, in one process.

  .venv/bin/python benchmarks/step_speed.py --baseline-src /tmp/before/src \
      [--config cpu_small] [--threads 1] [--steps 50] [--warmup 2]

The other checkout is the code to compare with, e.g. the commit before a speed change
(`git worktree add /tmp/before <commit>`). Both versions of the package are imported into
this one process, each under its own `sys.modules` entries, swapped in before each of its
calls (so even a function's own imports find its version). Each side builds the preset's
system from train.seed, makes the optimizer and clips the gradients with its trainer's own
code (`trainer.build_optimizer` and `_Trainer._clip_gradients`; a checkout from before
build_optimizer existed gets the Adam its trainer built), and trains on the same synthetic
batches (a smooth random texture shifted a pixel a frame, as benchmarks/profile_step.py's, a
new one every step from the step's number). The sides take turns step by step, first one then
the other, so a machine whose load drifts weighs on both alike: the timing is the median of
the per-step ratios, and the same run is the loss-match check (the total loss of every step,
and the first 4 steps' terms, of one side against the other's).

Prints one JSON object.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import torch

CURRENT_SRC = Path(__file__).resolve().parent.parent / "src"


def _purge() -> None:
    for name in [m for m in sys.modules if m == "egodepth" or m.startswith("egodepth.")]:
        del sys.modules[name]


class Side:
    """One checkout's package, its system, optimizer and step."""

    def __init__(self, src: str, a) -> None:
        _purge()
        sys.path.insert(0, src)
        try:
            config = importlib.import_module("egodepth.config")
            trainer = importlib.import_module("egodepth.training.trainer")
            self.Batch = importlib.import_module("egodepth.data.batch").Batch
            cfg = config.load_config(config.preset_path(a.config), a.overrides)
            trainer.seed_everything(cfg.train.seed)
            self.system, disp_net, pose_net = trainer.build_system(cfg)
            self.system.train()
            params = [p for p in self.system.parameters() if p.requires_grad]
            if hasattr(trainer, "build_optimizer"):
                self.opt = trainer.build_optimizer(cfg, params, torch.device("cpu"))
            else:  # the trainer's Adam before build_optimizer
                self.opt = torch.optim.Adam(params, lr=cfg.optim.lr,
                                            betas=(cfg.optim.beta1, cfg.optim.beta2),
                                            weight_decay=cfg.optim.weight_decay)
            from types import SimpleNamespace
            self.clipper = SimpleNamespace(cfg=cfg, disp_net=disp_net, pose_net=pose_net,
                                           clipped_steps={})
            self.clip = trainer._Trainer._clip_gradients
            self.file = trainer.__file__
        finally:
            sys.path.remove(src)
        self.cfg = cfg
        self.modules = {m: v for m, v in sys.modules.items()
                        if m == "egodepth" or m.startswith("egodepth.")}
        self.times: list[float] = []
        self.losses: list[float] = []
        self.terms: list[dict[str, float]] = []

    def step(self, tensors) -> None:
        sys.modules.update(self.modules)
        batch = self.Batch(*tensors)
        t0 = time.perf_counter()
        out = self.system(batch)
        total = out.total.float()
        loss = float(total.detach())
        self.opt.zero_grad(set_to_none=True)
        total.backward()
        self.clip(self.clipper)
        self.opt.step()
        self.times.append(time.perf_counter() - t0)
        self.losses.append(loss)
        if len(self.terms) < 4:
            self.terms.append({k: float(v.detach()) for k, v in out.terms.items()})


def synthetic_tensors(b: int, s: int, h: int, w: int, seed: int):
    """tgt [b,3,h,w], srcs [b,s,3,h,w], K [b,3,3]: one texture shifted by a pixel a frame."""
    g = torch.Generator().manual_seed(seed)
    half = s // 2
    tex = torch.rand(b, 3, h // 8 + 1, (w + 2 * half) // 8 + 1, generator=g)
    tex = torch.nn.functional.interpolate(tex, size=(h, w + 2 * half), mode="bilinear")
    frames = [tex[..., half + o: half + o + w] for o in range(-half, half + 1) if o]
    K = torch.tensor([[w * 0.58, 0, w / 2], [0, h * 1.92, h / 2], [0, 0, 1.0]]).repeat(b, 1, 1)
    return tex[..., half: half + w].contiguous(), torch.stack(frames, 1).contiguous(), K


def rel_diffs(a: list[float], b: list[float]) -> list[float]:
    return [abs(x - y) / max(abs(y), 1e-12) for x, y in zip(a, b, strict=True)]


def g3(x: float) -> float:
    return float(f"{x:.3g}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline-src", required=True,
                    help="the src/ of the checkout to compare with")
    ap.add_argument("--config", default="cpu_small")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--steps", type=int, default=50, help="steps each side (timed and matched)")
    ap.add_argument("--warmup", type=int, default=2, help="first steps left out of the timing")
    ap.add_argument("overrides", nargs="*", help="key=value config overrides")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    load_before = os.getloadavg()
    sides = {"baseline": Side(str(Path(a.baseline_src).resolve()), a),
             "current": Side(str(CURRENT_SRC), a)}
    cfg = sides["current"].cfg
    for i in range(a.steps):
        tensors = synthetic_tensors(cfg.optim.batch_size, cfg.data.snippet_length - 1,
                                    cfg.data.height, cfg.data.width, seed=i)
        order = list(sides) if i % 2 == 0 else list(sides)[::-1]
        for name in order:
            sides[name].step(tensors)
    base, cur = sides["baseline"], sides["current"]
    tb, tc = base.times[a.warmup:], cur.times[a.warmup:]
    ratios = [x / y for x, y in zip(tb, tc, strict=True)]
    med = {"baseline": statistics.median(tb), "current": statistics.median(tc)}
    d = rel_diffs(cur.losses, base.losses)
    terms = {k: g3(max(rel_diffs([t[k] for t in cur.terms], [t[k] for t in base.terms])))
             for k in base.terms[0] if k in cur.terms[0]}
    print(json.dumps({
        "config": a.config, "overrides": a.overrides, "threads": a.threads,
        "batch": cfg.optim.batch_size, "image": [cfg.data.height, cfg.data.width],
        "cpu": platform.processor() or platform.machine(), "torch": torch.__version__,
        "baseline_code": base.file, "current_code": cur.file,
        "load_average_before": [round(x, 2) for x in load_before],
        "load_average_after": [round(x, 2) for x in os.getloadavg()],
        "steps": a.steps, "timed_steps": len(tb),
        "seconds_per_step_median": {k: round(v, 4) for k, v in med.items()},
        "samples_per_s": {k: round(cfg.optim.batch_size / v, 3) for k, v in med.items()},
        "speedup_median_of_step_ratios": round(statistics.median(ratios), 3),
        "speedup_ratio_quartiles": [round(q, 3) for q in statistics.quantiles(ratios, n=4)],
        "loss_match": {
            "max_rel_diff_total_loss": g3(max(d)),
            "step_of_max": d.index(max(d)) + 1,
            "max_rel_diff_first_10_steps": g3(max(d[:10])),
            "rel_diff_every_10th_step": [g3(x) for x in d[9::10]],
            "max_rel_diff_terms_first_4_steps": terms,
            "loss_first_last": {"baseline": [base.losses[0], base.losses[-1]],
                                "current": [cur.losses[0], cur.losses[-1]]},
        },
    }, indent=1))


if __name__ == "__main__":
    main()
