"""Test-time pose refinement: PoseNet's answer as the start, the training loss as the judge.

Why: on a drive it never saw, PoseNet reads the turns at 0.6-0.8x the truth, while the
training photometric loss, with the same checkpoint's depth, masks and translations, is least
at 1.0-1.1x the true yaw (`studies/learning/yaw_landscape.py`, docs/learning.md section 17).
The network does not reach the optimum of its own loss on new frames; a few steps of gradient
descent on the rotations alone do.

Depth and masks stay the network's (DispNet and, for the explainability variants, ExpNet, run
once), and by default so do the translations: moved too, they take up sideways motion that
the depth's errors let through (held-out drive of the demo world: snippet ATE 0.028 -> 0.052,
tx correlation 0.45; rotations only: 0.025). Each snippet is refined on its own L_p
(`DepthPoseSystem.photometric(per_snippet=True)`), so the answer does not depend on the
batch. Adam, because its step has a fixed size whatever the gradient's scale; the pose
vectors stay in the checkpoint's parametrization.

The paper's Table 2 scores PoseNet's raw output; refinement changes that protocol, so
eval-pose does it only when asked (--refine-steps) and says so in metrics.json and table.md.
Akin to struct2depth's online refinement (Casser et al. 2019), which fine-tunes the networks
on the test sequence; here the networks stay fixed and only the poses move.
"""

from __future__ import annotations

import torch
from torch import Tensor

from egodepth.geometry import circular_sideways, pose_vec_to_mat

REFINED = ("rotation", "pose")


def refine_poses(system, tgt: Tensor, srcs: Tensor, K: Tensor, pose_out, *, steps: int,
                 lr: float = 1e-3, what: str = "rotation", sideways: str = "free") -> Tensor:
    """PoseNet's pose vectors [B,S,D] after `steps` Adam steps (rate lr) on each snippet's L_p.

    what: "rotation" moves the rotations and keeps PoseNet's translations; "pose" moves both.
    sideways: "circular" derives tx from the turn at every step (geometry.circular_sideways),
    so the rotations are judged with the sideways motion the motion prior will give them.

    system: a DepthPoseSystem (its DispNet gives the depth and the attention masks; pose_out,
    PoseNet's answer to (tgt, srcs), gives the start and ExpNet's masks where it has them).
    tgt [B,3,H,W], srcs [B,S,3,H,W] in [0,1]; K [B,3,3] of these images. steps=0 returns the
    start unchanged.
    """
    start = pose_out.pose_vec.detach().float()
    if steps < 0:
        raise ValueError(f"steps: expected >= 0, got {steps}")
    if what not in REFINED:
        raise ValueError(f"what: expected one of {REFINED}, got {what!r}")
    if steps == 0:
        return start
    with torch.no_grad():
        disp_out = system.disp_net(tgt)
    disps = [d.detach().float() for d in disp_out.disps]
    masks = system.scale_masks(disp_out, pose_out)
    masks = None if masks is None else [m.detach() for m in masks]
    rotation = system.cfg.model.rotation
    tgt, srcs, K = tgt.float(), srcs.float(), K.float()
    fixed = start[..., :3] if what == "rotation" else start[..., :0]
    free = start[..., fixed.shape[-1]:].clone().requires_grad_(True)
    opt = torch.optim.Adam([free], lr=lr)

    def assemble() -> Tensor:
        vec = torch.cat([fixed, free], -1)
        return circular_sideways(vec, rotation) if sideways == "circular" else vec

    with torch.enable_grad():
        for _ in range(steps):
            opt.zero_grad(set_to_none=True)
            T = pose_vec_to_mat(assemble(), rotation)
            loss, _, _ = system.photometric(tgt, srcs, K, disps, T, masks, per_snippet=True)
            loss.backward()
            opt.step()
    with torch.no_grad():
        return assemble()
