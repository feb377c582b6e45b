"""Replay a stretch of a training run step by step: where does it break (docs/learning.md 38)

  .venv/bin/python benchmarks/replay_steps.py RUN_DIR CHECKPOINT --until STEP [key=value ...]

Training resumes exactly (same batches, same RNG streams), so a run's saved checkpoint
(`best.pt`, `last.pt`) replays the steps after it as they went. This copies CHECKPOINT and
RUN_DIR/config.yaml into a scratch run folder (--out, default RUN_DIR/replay; RUN_DIR is
not touched), resumes there to step --until and prints one JSON line a step: the loss terms,
each network's gradient norm before optim.grad_clip_*, the largest activation of every DispNet
module (before the step's update; `encoder.5`, `iconvs.2`, `predict_disp.3` name the
modules) and the fractions of the batch's finest disparities at DispNet's floor and cap.
Overrides ask what the same steps would have done otherwise, e.g. optim.grad_clip_disp=1.
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

import torch

from egodepth.config import load_config
from egodepth.evaluation.motion import cap_fraction, floor_fraction
from egodepth.training import trainer as T
from egodepth.training.distributed import dist_info_from_env


class _Replay(T._Trainer):
    """The trainer, reporting every step."""

    def run(self, resume: bool):
        self.largest: dict[str, float] = {}
        for name, module in self.disp_net.named_children():
            for i, child in enumerate(module.children() if isinstance(
                    module, torch.nn.ModuleList) else [module]):
                child.register_forward_hook(self._record(f"{name}.{i}"))
        return super().run(resume)

    def _record(self, name: str):
        def hook(_module, _inputs, output):
            x = output[0] if isinstance(output, tuple) else output
            self.largest[name] = float(x.detach().abs().max())
        return hook

    def _train_step(self, batch, stop, t0):
        out, loss, reason = super()._train_step(batch, stop, t0)
        disp = out.disps[0].detach().float().cpu().numpy()
        row = {
            "step": self.step + 1, "total": round(loss, 5),
            **{k: round(float(v.detach()), 5) for k, v in out.terms.items()},
            **{f"grad_norm_{k}": round(float(v), 4) for k, v in self.grad_norms.items()},
            "at_floor": round(floor_fraction(disp, self.disp_net.floor_level()), 4),
            "at_cap": round(cap_fraction(disp, self.disp_net.alpha + self.disp_net.beta), 4),
            "largest": {k: float(f"{v:.3g}") for k, v in self.largest.items()},
        }
        print(json.dumps(row), flush=True)
        return out, loss, reason


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path, help="the run folder (its config.yaml)")
    ap.add_argument("checkpoint", type=Path, help="a checkpoint of that run to start from")
    ap.add_argument("--until", type=int, required=True, help="the last step to replay")
    ap.add_argument("--out", type=Path, help="scratch run folder (default RUN/replay)")
    ap.add_argument("overrides", nargs="*", metavar="key=value")
    a = ap.parse_intermixed_args()
    out = a.out or a.run / "replay"
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    shutil.copyfile(a.checkpoint, out / "last.pt")
    cfg = load_config(a.run / "config.yaml", [
        f"train.max_steps={a.until}", "train.log_every=1", "train.val_every=0",
        "train.checkpoint_every=0", "train.image_every=0", *a.overrides])
    info = dist_info_from_env()
    device = T.resolve_device(cfg.train.device, info)
    _Replay(cfg, out, info, device, progress=False).run(resume=True)


if __name__ == "__main__":
    main()
