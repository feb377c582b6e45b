"""What a trained PoseNet answers to the backward-forward loss's two backward inputs.

  .venv/bin/python benchmarks/bf_probe.py CHECKPOINT PREPARED [--snippets 48]

For evenly spaced training snippets of PREPARED, prints per source slot the mean forward tz
(T_src_from_tgt, units of the mean depth under loss.normalize_depth) and the backward tz
(T_tgt_from_src from `DepthPoseSystem.backward_poses`) with loss.bf_input=swap and =mirror;
an exact inverse has backward tz = -forward tz (to first order). Also L_bf's rotation and
translation parts for each input. docs/learning.md, section 9: a PoseNet that never saw L_bf
answers the swapped input with the forward motion itself, the mirrored one with its inverse.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from egodepth.checkpoint import load_models
from egodepth.data.dataset import SnippetDataset
from egodepth.training.system import DepthPoseSystem


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoint")
    ap.add_argument("prepared")
    ap.add_argument("--snippets", type=int, default=48)
    args = ap.parse_args()

    disp_net, pose_net, cfg = load_models(args.checkpoint)
    ds = SnippetDataset(args.prepared, "train", height=cfg.data.height, width=cfg.data.width,
                        snippet_length=cfg.data.snippet_length)
    picks = np.linspace(0, len(ds) - 1, args.snippets).astype(int)
    samples = [ds[int(i)] for i in picks]
    tgt = torch.stack([s["tgt"] for s in samples])
    srcs = torch.stack([s["srcs"] for s in samples])
    system = DepthPoseSystem(disp_net, pose_net, cfg).eval()
    with torch.no_grad():
        fwd = pose_net(tgt, srcs, with_masks=False).T_src_from_tgt(cfg.model.rotation)
        bwd = {}
        for mode in ("swap", "mirror"):
            cfg.loss.bf_input = mode
            bwd[mode] = system.backward_poses(tgt, srcs)
    fmt = " / ".join
    print(f"{args.checkpoint}: {len(samples)} training snippets")
    print("forward tz per slot:", fmt(f"{v:+.3f}" for v in fwd[..., 2, 3].mean(0).tolist()))
    eye = torch.eye(4)
    for mode, T in bwd.items():
        err = (T @ fwd - eye).abs()
        print(f"backward tz, {mode:6s}:", fmt(f"{v:+.3f}" for v in T[..., 2, 3].mean(0).tolist()),
              f"  L_bf rotation {err[..., :3].sum((1, 2, 3)).mean():.3f}"
              f" translation {err[..., 3].sum((1, 2)).mean():.3f}")


if __name__ == "__main__":
    main()
