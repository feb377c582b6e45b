"""How well PoseNet reads each source of a snippet, and what the loss says there.

  .venv/bin/python studies/learning/source_poses.py KITTI_ODOMETRY CHECKPOINT [CHECKPOINT ...]
      [--sequence 05] [--height 64] [--width 208]

KITTI_ODOMETRY is a synthetic world's odometry folder (its sequences carry egodepth_gt/ with
dense depth and camera 2's poses). For every 5-frame snippet of the sequence each checkpoint's
PoseNet (one reading) gives T_src_from_tgt for the sources t-2, t-1, t+1, t+2; per source
offset the script prints the mean length of the predicted translation over the true one's,
the mean cosine of their directions and the correlation of the yaw. Beside it, the finest
scale's photometric L1 with the TRUE depth (mean over the four sources, and monodepth2's
per-pixel minimum over them) at the predicted motion, the true motion and zero motion.

Why: a loss that never scores a source leaves its pose untrained, whatever the headline says.
One minimum over the four sources of a 5-frame snippet did that to t-2 and t+2, since t-1 or
t+1 wins nearly every pixel (docs/learning.md section 42).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch
from pose_oracle import OFFSETS, load_sequence, true_motion

from egodepth.checkpoint import load_models
from egodepth.data.kitti_odometry import image_paths
from egodepth.evaluation._net import predict_middle_poses
from egodepth.geometry import inverse_warp
from egodepth.losses import min_reprojection, reduce_photometric


def per_source(T_pred: np.ndarray, T_true: np.ndarray) -> dict:
    """Per offset: length ratio, direction cosine and yaw correlation of [M,S,4,4] motions."""
    out = {}
    for s, o in enumerate(OFFSETS):
        tp, tt = T_pred[:, s, :3, 3], T_true[:, s, :3, 3]
        norm_p, norm_t = np.linalg.norm(tp, axis=1), np.linalg.norm(tt, axis=1)
        yaw_p = np.arctan2(T_pred[:, s, 0, 2], T_pred[:, s, 2, 2])
        yaw_t = np.arctan2(T_true[:, s, 0, 2], T_true[:, s, 2, 2])
        out[f"{o:+d}"] = {
            "length_ratio": float(norm_p.mean() / norm_t.mean()),
            "cosine": float(np.mean(np.sum(tp * tt, 1) / (norm_p * norm_t + 1e-12))),
            "yaw_correlation": float(np.corrcoef(yaw_p, yaw_t)[0, 1]),
        }
    return out


def photometric_l1(data: dict, middles: list[int], T: torch.Tensor) -> dict:
    """Finest-scale L1 with the true depth: the mean over sources and the per-pixel minimum."""
    mean, minimum = [], []
    for i, t in enumerate(middles):
        srcs = data["images"][[t + o for o in OFFSETS]]
        depth = data["depth"][t:t + 1].expand(len(OFFSETS), -1, -1, -1)
        warped, valid = inverse_warp(srcs, depth, T[i], data["K"].expand(len(OFFSETS), 3, 3))
        err = (warped - data["images"][t:t + 1]).abs().mean(1, keepdim=True)
        mean.append(((err * valid).sum() / valid.sum().clamp_min(1)).item())
        best, keep, _ = min_reprojection(err[None], valid[None])
        minimum.append(reduce_photometric(best, keep).item())
    return {"mean_over_sources": float(np.mean(mean)), "per_pixel_minimum": float(np.mean(minimum))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("odometry")
    ap.add_argument("checkpoints", nargs="+")
    ap.add_argument("--sequence", default="05")
    ap.add_argument("--height", type=int, default=64)
    ap.add_argument("--width", type=int, default=208)
    a = ap.parse_args()
    root = Path(a.odometry)
    data = load_sequence(root, a.sequence, a.height, a.width)
    paths = image_paths(root, a.sequence, 2)
    middles = list(range(2, len(paths) - 2))
    T_true = true_motion(data["cam2"], middles)
    print(json.dumps({"sequence": a.sequence,
                      "true_motion_l1": photometric_l1(data, middles, T_true),
                      "zero_motion_l1": photometric_l1(
                          data, middles, torch.eye(4).expand_as(T_true).contiguous())}))
    for ck in a.checkpoints:
        _, pose_net, cfg = load_models(ck)
        pred = predict_middle_poses(pose_net, paths, a.height, a.width, 5, cfg.model.rotation,
                                    "cpu", progress=False)
        T_pred = np.stack([[pred[t][o] for o in OFFSETS] for t in middles])
        print(json.dumps({"checkpoint": ck, "sources": per_source(T_pred, T_true.numpy()),
                          "predicted_motion_l1": photometric_l1(
                              data, middles, torch.from_numpy(T_pred).float())}))


if __name__ == "__main__":
    main()
