"""Which yaw does the training loss itself prefer? The photometric loss against a yaw scale.

  .venv/bin/python studies/learning/yaw_landscape.py CHECKPOINT PREPARED [--split val]
      [--first 0 --last 99] [--json OUT]

For every snippet of PREPARED (targets from --first to --last) the photometric term of the
training loss (`DepthPoseSystem`, the checkpoint's depth, masks and translations) is
evaluated with the yaw of every source (the euler angle about the camera's y axis) set to
k x the true yaw, for k from 0.3 to 1.7; the k of least loss (parabola through the grid's
best three) is the yaw the loss, with this depth and these translations, asks for. The same
with the true depth and the true translations (4 scales, unmasked L1, as
studies/learning/pose_probe.py) says what the frames themselves ask for (1 up to resampling and
moving objects). Beside them PoseNet's own yaw on the truth (least squares over the slots).
If PoseNet under-turns where the loss's best k is near 1, the network does not reach the
loss's optimum; if the best k itself is low, something in the loss (depth, translation,
masks) makes turning expensive (docs/learning.md, section 17).
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace

import numpy as np
import torch
from pose_probe import DEPTH_SCALE, photometric_with_depth
from torch import nn

from egodepth.checkpoint import load_models
from egodepth.data.batch import collate
from egodepth.data.dataset import SnippetDataset
from egodepth.geometry import mat_to_pose_vec
from egodepth.models.pose_net import PoseOutput
from egodepth.training.system import DepthPoseSystem

SCALES = np.round(np.arange(0.3, 1.71, 0.1), 2)
YAW = 4  # index of ry in an euler pose vector [tx, ty, tz, rx, ry, rz]


class WithYaw(nn.Module):
    """PoseNet with the yaw of its answer replaced by a fixed one (radians, [B,S])."""

    def __init__(self, pose_net: nn.Module, yaw: torch.Tensor):
        super().__init__()
        self.pose_net, self.yaw = pose_net, yaw
        self.num_sources, self.explainability = pose_net.num_sources, pose_net.explainability

    def forward(self, tgt, srcs, *, with_masks: bool = True):
        out = self.pose_net(tgt, srcs, with_masks=with_masks)
        vec = out.pose_vec.float().clone()
        vec[..., YAW] = self.yaw
        return replace(out, pose_vec=vec, rotation="euler")


class TruePose(nn.Module):
    """The true motion in the units of DEPTH_SCALE, its yaw scaled by k."""

    def __init__(self, T: torch.Tensor, k: float):
        super().__init__()
        self.vec = mat_to_pose_vec(T, "euler")
        self.vec[..., :3] /= DEPTH_SCALE
        self.vec[..., YAW] *= k

    def forward(self, tgt, srcs, *, with_masks: bool = True):
        return PoseOutput(pose_vec=self.vec, exp_masks=None, rotation="euler")


def best_scale(losses: np.ndarray) -> float:
    """The k of least loss: the vertex of the parabola through the grid's best three."""
    i = int(np.clip(np.argmin(losses), 1, len(SCALES) - 2))
    y0, y1, y2 = losses[i - 1:i + 2]
    curv = y0 - 2 * y1 + y2
    step = SCALES[1] - SCALES[0]
    shift = 0.5 * (y0 - y2) / curv if curv > 0 else 0.0
    return float(SCALES[i] + np.clip(shift, -1, 1) * step)


@torch.no_grad()
def landscape(system: DepthPoseSystem, batch, true_T: torch.Tensor) -> dict:
    pose_net = system.pose_net
    out = pose_net(batch.tgt, batch.srcs, with_masks=False)
    pred = mat_to_pose_vec(out.T_src_from_tgt(system.cfg.model.rotation), "euler")[0, :, YAW]
    true = mat_to_pose_vec(true_T, "euler")[0, :, YAW]
    model_losses, true_losses = [], []
    for k in SCALES:
        system.pose_net = WithYaw(pose_net, (k * true)[None])
        model_losses.append(float(system(batch).terms["photometric"]))
        true_losses.append(float(photometric_with_depth(TruePose(true_T, k), batch, "euler")))
    system.pose_net = pose_net
    return {
        "true_yaw_deg": float(np.degrees(true.abs().max())),
        "posenet_gain": float((pred * true).sum() / (true * true).sum()),
        "loss_best_k": best_scale(np.array(model_losses)),
        "frames_best_k": best_scale(np.array(true_losses)),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoint")
    ap.add_argument("prepared")
    ap.add_argument("--split", default="val")
    ap.add_argument("--first", type=int, default=0, help="first target frame")
    ap.add_argument("--last", type=int, default=10**9, help="last target frame")
    ap.add_argument("--min-yaw", type=float, default=0.5,
                    help="skip snippets whose largest true yaw is below this (degrees)")
    ap.add_argument("--json", help="write the per-snippet rows here")
    args = ap.parse_args()

    torch.manual_seed(0)
    disp_net, pose_net, cfg = load_models(args.checkpoint)
    system = DepthPoseSystem(disp_net, pose_net, cfg).eval()
    ds = SnippetDataset(args.prepared, args.split, height=cfg.data.height,
                        width=cfg.data.width, snippet_length=cfg.data.snippet_length)
    rows = []
    for i in range(len(ds)):
        seq, frame = ds.samples[i]
        if not args.first <= frame <= args.last:
            continue
        sample = ds[i]
        true_T = sample["gt_T_src_from_tgt"][None]
        if np.degrees(mat_to_pose_vec(true_T, "euler")[..., YAW].abs().max()) < args.min_yaw:
            continue
        row = {"sequence": seq, "frame": frame, **landscape(system, collate([sample]), true_T)}
        rows.append(row)
        print(json.dumps(row), flush=True)
    keys = ("posenet_gain", "loss_best_k", "frames_best_k")
    summary = {k: float(np.median([r[k] for r in rows])) for k in keys}
    print(json.dumps({"snippets": len(rows), "median": summary}))
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"rows": rows, "median": summary}, f, indent=1)


if __name__ == "__main__":
    main()
