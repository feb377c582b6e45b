"""Replay a stretch of a training run step by step: where does it break (docs/learning.md 38)

  .venv/bin/python studies/learning/replay_steps.py RUN_DIR CHECKPOINT --until STEP [key=value ...]

Training resumes exactly (same batches, same RNG streams), so a run's saved checkpoint
(`best.pt`, `last.pt`) replays the steps after it as they went. This copies CHECKPOINT and
RUN_DIR/config.yaml into a scratch run folder (--out, default RUN_DIR/replay; RUN_DIR is
not touched), resumes there to step --until and prints one JSON line a step: the loss terms,
each network's gradient norm before optim.grad_clip_*, the largest activation of every DispNet
module (before the step's update; `encoder.5`, `iconvs.2`, `predict_disp.3` name the
modules) and the fractions of the batch's finest disparities at DispNet's floor and cap.
Overrides ask what the same steps would have done otherwise, e.g. optim.grad_clip_disp=1.

--scale MODULE=FACTOR (repeatable) multiplies that DispNet module's weights and bias in the
copy first, e.g. `--scale iconvs.2=30`: a constructed blow-up of the decoder's gain like the
one section 38 measured, to ask whether a run comes back from a saturated sigmoid (section 39).
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

import torch

from egodepth.checkpoint import load_checkpoint, save_checkpoint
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


def _scaled_copy(src: Path, dst: Path, scales: list[str]) -> None:
    """CHECKPOINT into dst with each MODULE=FACTOR's parameters multiplied by FACTOR (the
    trained weights, which a resume loads)."""
    if not scales:
        shutil.copyfile(src, dst)
        return
    p = load_checkpoint(src)
    weights = p.get("trained_nets", p)["disp_net"]
    for spec in scales:
        module, _, factor = spec.partition("=")
        keys = [k for k in weights if k.startswith(module + ".")]
        if not keys or not factor:
            raise SystemExit(f"--scale {spec}: expected MODULE=FACTOR, MODULE one of DispNet's "
                             f"(e.g. iconvs.2), got no parameters named {module}.*")
        for k in keys:
            weights[k] = weights[k] * float(factor)
    save_checkpoint(dst, p)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path, help="the run folder (its config.yaml)")
    ap.add_argument("checkpoint", type=Path, help="a checkpoint of that run to start from")
    ap.add_argument("--until", type=int, required=True, help="the last step to replay")
    ap.add_argument("--out", type=Path, help="scratch run folder (default RUN/replay)")
    ap.add_argument("--scale", action="append", default=[], metavar="MODULE=FACTOR",
                    help="multiply a DispNet module's parameters first (repeatable)")
    ap.add_argument("overrides", nargs="*", metavar="key=value")
    a = ap.parse_intermixed_args()
    out = a.out or a.run / "replay"
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    _scaled_copy(a.checkpoint, out / "last.pt", a.scale)
    cfg = load_config(a.run / "config.yaml", [
        f"train.max_steps={a.until}", "train.log_every=1", "train.val_every=0",
        "train.checkpoint_every=0", "train.image_every=0", *a.overrides])
    info = dist_info_from_env()
    device = T.resolve_device(cfg.train.device, info)
    _Replay(cfg, out, info, device, progress=False).run(resume=True)


if __name__ == "__main__":
    main()
