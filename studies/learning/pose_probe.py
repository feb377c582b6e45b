"""PoseNet alone, trained through the TRUE depth: how fast can it learn each motion axis?

  .venv/bin/python studies/learning/pose_probe.py PREPARED [--steps 1500] [--every 100]
      [--depth true|constant|CKPT] [key=value ...]

PREPARED is a prepared synthetic world (it carries dense depth and poses). The photometric
loss of the paper (4 scales, L1 over valid pixels, summed over sources) is computed with the
true depth divided by 20 (sky at 1000 m), so depth cannot be what limits the pose; only
PoseNet and its optimizer train. --depth constant (every depth 1) or --depth CHECKPOINT (a
trained DispNet, frozen) ask how much worse depth slows the pose down. Every --every steps
prints the least-squares gain and correlation of predicted on true motion (tx, tz, yaw) over
80 validation snippets and 80 training snippets (unaugmented), as JSON.
Both sets come from the training drives (docs/learning.md, sections 2 and 6): the probe
measures how fast PoseNet fits them, not how well it measures a turn on a new drive.
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import torch
import torch.nn.functional as F
from torch.utils.data import DataLoader

from egodepth.checkpoint import load_models
from egodepth.config import load_config, preset_path
from egodepth.data.batch import collate
from egodepth.data.dataset import SnippetDataset, build_dataset
from egodepth.evaluation.motion import axis_gains, motion_vectors
from egodepth.geometry import inverse_warp, scale_intrinsics
from egodepth.losses import photometric_error, reduce_photometric
from egodepth.models import build_pose_net

DEPTH_SCALE = 20.0  # true metres / DEPTH_SCALE: translations of ~0.05 a frame
SKY_DEPTH = 1000.0  # metres, where the ground truth has none


def probe_depth(batch, source) -> torch.Tensor:
    """[B,1,H,W]: the true depth / DEPTH_SCALE, 1 everywhere ("constant"), or the depth of a
    frozen DispNet (source is then the network), divided by its per-image mean."""
    if source == "true":
        depth = torch.where(batch.gt_depth > 0, batch.gt_depth,
                            torch.full_like(batch.gt_depth, SKY_DEPTH))
        return depth / DEPTH_SCALE
    if source == "constant":
        return torch.ones_like(batch.tgt[:, :1])
    with torch.no_grad():
        depth = 1.0 / source(batch.tgt).disps[0]
    return depth / depth.mean((2, 3), keepdim=True)


def photometric_with_depth(net, batch, rotation: str, source="true") -> torch.Tensor:
    b, s = batch.srcs.shape[:2]
    H, W = batch.tgt.shape[-2:]
    T = net(batch.tgt, batch.srcs, with_masks=False).T_src_from_tgt(rotation).reshape(b * s, 4, 4)
    depth = probe_depth(batch, source)
    loss = batch.tgt.new_zeros(())
    for k in range(4):
        h, w = H >> k, W >> k
        tgt = F.interpolate(batch.tgt, (h, w), mode="area")
        srcs = F.interpolate(batch.srcs.reshape(b * s, 3, H, W), (h, w), mode="area")
        d = F.interpolate(depth, (h, w), mode="nearest").repeat_interleave(s, 0)
        K = scale_intrinsics(batch.K, w / W, h / H).repeat_interleave(s, 0)
        warped, valid = inverse_warp(srcs, d, T, K)
        err = photometric_error(tgt, warped.reshape(b, s, 3, h, w))
        loss = loss + reduce_photometric(err, valid.reshape(b, s, 1, h, w))
    return loss


@torch.no_grad()
def gains(net, data, rotation: str, batches: int = 10) -> dict:
    net.eval()
    pred, true = [], []
    # shuffle with a fixed generator: the first batches of a split span its drives
    order = DataLoader(data, batch_size=8, collate_fn=collate, shuffle=True,
                       generator=torch.Generator().manual_seed(0))
    for i, batch in enumerate(order):
        if i >= batches:
            break
        T = net(batch.tgt, batch.srcs, with_masks=False).T_src_from_tgt(rotation)
        pred.append(motion_vectors(T.double().flatten(0, 1).numpy()))
        true.append(motion_vectors(batch.gt_T_src_from_tgt.double().flatten(0, 1).numpy()))
    net.train()
    g, _ = axis_gains(np.concatenate(pred), np.concatenate(true))
    return {a: [round(v["gain"], 3), round(v["correlation"], 3)]
            for a, v in g["axes"].items() if a in ("tx", "tz", "yaw")}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("prepared")
    ap.add_argument("--preset", default="cpu_small")
    ap.add_argument("--steps", type=int, default=1500)
    ap.add_argument("--every", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--depth", default="true",
                    help="true (default), constant, or a checkpoint whose DispNet gives the "
                         "depth (frozen)")
    ap.add_argument("overrides", nargs="*", metavar="key=value")
    a = ap.parse_intermixed_args()
    defaults = ["data.num_workers=0", "model.pose_translation_scale=0.05"]
    cfg = load_config(preset_path(a.preset), [*defaults, *a.overrides])
    cfg.data.root = a.prepared
    torch.manual_seed(a.seed)
    train, val = build_dataset(cfg, "train"), build_dataset(cfg, "val")
    # The training snippets without augmentation: is yaw unlearned, or learned and not carried
    # over to the held-out drive?
    seen = SnippetDataset(cfg.data.root, "train", height=cfg.data.height, width=cfg.data.width,
                          snippet_length=cfg.data.snippet_length)
    net = build_pose_net(cfg)
    source = a.depth
    if source not in ("true", "constant"):
        source = load_models(source)[0]
    opt = torch.optim.Adam(net.parameters(), cfg.optim.lr, betas=(cfg.optim.beta1,
                                                                   cfg.optim.beta2))
    loader = DataLoader(train, batch_size=cfg.optim.batch_size, shuffle=True, collate_fn=collate,
                        generator=torch.Generator().manual_seed(a.seed))
    step = 0
    while step < a.steps:
        for batch in loader:
            loss = photometric_with_depth(net, batch, cfg.model.rotation, source)
            opt.zero_grad()
            loss.backward()
            opt.step()
            step += 1
            if step % a.every == 0:
                print(json.dumps({"step": step, "loss": round(loss.item(), 4),
                                  "val": gains(net, val, cfg.model.rotation),
                                  "train": gains(net, seen, cfg.model.rotation)}), flush=True)
            if step >= a.steps:
                break


if __name__ == "__main__":
    main()
