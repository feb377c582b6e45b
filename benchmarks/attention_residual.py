"""Which pixels the attention takes out of the loss: the ones the warp cannot explain?

  .venv/bin/python benchmarks/attention_residual.py KITTI_ODOMETRY CHECKPOINT
      [--sequences 00 01 02 03] [--every 2]

KITTI_ODOMETRY is a synthetic world's odometry folder (its sequences carry egodepth_gt/ with
dense depth, moving-object masks and camera 2's poses); CHECKPOINT an attention variant's.
For every --every-th 5-frame snippet the target is warped from its four sources with the TRUE
depth and the TRUE motion; what is left, the per-pixel L1 averaged over the sources that see
the pixel, is what no depth and no pose can explain (occlusions, lighting, resampling). Beside
it the alpha that masks the finest scale's photometric loss in training
(`DispOutput.alpha_at_disp_scales()[0]`). Printed per sequence, over the static pixels some
source sees:

- weight_kept: the mean alpha, the share of the loss's weight the attention leaves;
- residual_kept: sum(alpha r) / sum(r), the share of the unexplainable residual it leaves;
  residual_kept < weight_kept means alpha is low where the warp fails;
- auc_top_residual: ROC AUC of 1 - alpha for the pixels in the top tenth of r;
- auc_top_gradient: the same for the top tenth of the image gradient (a control: the residual
  at the truth sits at edges, so alpha could single it out by reading edges alone);
- auc_top_residual_same_gradient: auc_top_residual within each tenth of the gradient,
  averaged: alpha finding the unexplained pixels among pixels of equal contrast;
- auc_out_of_view: the same for pixels some source does not have in view;
- hidden_share, residual_hidden_share, auc_hidden: the share of the pixels a nearer surface
  hides in some source (occlusion, from the true depth and motion: geometry.hidden_in_source,
  what loss.true_occlusion masks), their share of r, and the AUC of 1 - alpha for them;
- auc_moving: the same for the true moving-object pixels (all pixels; the paper's claim);
- spearman: rank correlation of 1 - alpha with r;
- residual_top_gradient_share: the share of r on the top tenth of the gradient.

Why: docs/learning.md section 41 read PoseNet's steadier yaw with the learnt depth and the
attention (against the true depth and no mask) as the attention removing the pixels the warp
cannot explain; section 42's per-pixel minimum, which removes occlusions, did not steady it.
This measures what alpha removes (section 43).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch
from pose_oracle import OFFSETS, load_sequence, true_motion
from scipy.stats import spearmanr

from egodepth.checkpoint import load_models
from egodepth.data.kitti_odometry import image_paths
from egodepth.evaluation.attention import roc_auc
from egodepth.geometry import hidden_in_source, inverse_warp


def residual_at_truth(data: dict, t: int, T: torch.Tensor) -> tuple[torch.Tensor, ...]:
    """[H,W] L1 of the target against its sources warped with the true depth and motion,
    averaged over the sources that see each pixel; [H,W] how many sources have the pixel in
    view; [H,W] whether a nearer surface hides it in one of them (geometry.hidden_in_source,
    the mask loss.true_occlusion trains with)."""
    srcs = data["images"][[t + o for o in OFFSETS]]
    depth = data["depth"][t:t + 1].expand(len(OFFSETS), -1, -1, -1)
    K = data["K"].expand(len(OFFSETS), 3, 3)
    warped, valid = inverse_warp(srcs, depth, T, K)
    hidden = (hidden_in_source(depth, T, K) * valid).amax(0)[0] > 0
    err = (warped - data["images"][t:t + 1]).abs().mean(1, keepdim=True)
    seen = valid.sum(0)[0]
    return (err * valid).sum(0)[0] / seen.clamp_min(1), seen, hidden


def gradient_magnitude(image: torch.Tensor) -> torch.Tensor:
    """[H,W] |d/dx| + |d/dy| of the grey image [3,H,W] (forward differences, zero at the end)."""
    grey = image.mean(0)
    gx = torch.zeros_like(grey)
    gy = torch.zeros_like(grey)
    gx[:, :-1] = (grey[:, 1:] - grey[:, :-1]).abs()
    gy[:-1] = (grey[1:] - grey[:-1]).abs()
    return gx + gy


def top_tenth(x: np.ndarray) -> np.ndarray:
    return x >= np.quantile(x, 0.9)


def auc_within_gradient_tenths(alpha: np.ndarray, r: np.ndarray, grad: np.ndarray) -> float:
    """auc_top_residual within each tenth of the gradient, averaged: whether alpha finds the
    unexplained pixels among pixels of equal contrast, not only by finding the edges."""
    edges = np.quantile(grad, np.linspace(0, 1, 11))
    tenth = np.clip(np.searchsorted(edges, grad, side="right") - 1, 0, 9)
    aucs = [roc_auc(1 - alpha[tenth == k], top_tenth(r[tenth == k])) for k in range(10)
            if (tenth == k).sum() > 10]
    return float(np.nanmean(aucs))


def sequence_figures(disp_net, root: Path, seq: str, height: int, width: int,
                     every: int) -> dict:
    data = load_sequence(root, seq, height, width)
    middles = list(range(2, len(image_paths(root, seq, 2)) - 2, every))
    T_true = true_motion(data["cam2"], middles)
    alpha, r, seen, hidden, grad, moving = [], [], [], [], [], []
    with torch.no_grad():
        for i, t in enumerate(middles):
            out = disp_net(data["images"][t:t + 1])
            alpha.append(out.alpha_at_disp_scales()[0][0, 0].float().numpy())
            res, n, occ = residual_at_truth(data, t, T_true[i])
            r.append(res.numpy())
            seen.append(n.numpy())
            hidden.append(occ.numpy())
            grad.append(gradient_magnitude(data["images"][t]).numpy())
            moving.append(data["static"][t, 0].numpy() < 0.5)
    alpha, r, seen, hidden = np.stack(alpha), np.stack(r), np.stack(seen), np.stack(hidden)
    grad, moving = np.stack(grad), np.stack(moving)
    static = (~moving) & (seen > 0)
    a, rs, g, occ = alpha[static], r[static], grad[static], hidden[static]
    return {
        "sequence": seq,
        "snippets": len(middles),
        "weight_kept": float(a.mean()),
        "residual_kept": float((a * rs).sum() / rs.sum()),
        "auc_top_residual": roc_auc(1 - a, top_tenth(rs)),
        "auc_top_gradient": roc_auc(1 - a, top_tenth(g)),
        "auc_top_residual_same_gradient": auc_within_gradient_tenths(a, rs, g),
        "auc_out_of_view": roc_auc(1 - alpha[~moving], (seen < len(OFFSETS))[~moving]),
        "hidden_share": float(occ.mean()),
        "residual_hidden_share": float(rs[occ].sum() / rs.sum()),
        "auc_hidden": roc_auc(1 - a, occ),
        "auc_moving": roc_auc(1 - alpha.ravel(), moving.ravel()),
        "spearman": float(spearmanr(1 - a, rs).statistic),
        "residual_top_gradient_share": float(rs[top_tenth(g)].sum() / rs.sum()),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("odometry")
    ap.add_argument("checkpoint")
    ap.add_argument("--sequences", nargs="+", default=None,
                    help="default: every sequence of the world")
    ap.add_argument("--every", type=int, default=2, help="every n-th snippet")
    a = ap.parse_args()
    root = Path(a.odometry)
    disp_net, _, cfg = load_models(a.checkpoint)
    if not disp_net.attention:
        raise SystemExit(f"{a.checkpoint}: expected an attention variant's checkpoint")
    seqs = a.sequences or sorted(p.name for p in (root / "sequences").iterdir() if p.is_dir())
    for seq in seqs:
        print(json.dumps(sequence_figures(disp_net, root, seq, cfg.data.height, cfg.data.width,
                                          a.every)), flush=True)


if __name__ == "__main__":
    main()
