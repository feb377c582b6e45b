"""PoseNet read again on its sources turned back by its own answer (model.pose_passes, the
reading a trained model is scored and used with; eval-pose --pose-passes; loss.pose_passes
trains through it).

Why: on a drive it never saw, PoseNet reads each turn too small. With the mirror
(`model.pose_mirrored`, which cancels any bias towards one side) what is left is mostly a
gain below 1, not an offset: on the demo world's held-out drive a mirrored PoseNet reads
about 40 % of a turn that is left over (docs/learning.md section 21). Turning each source's
camera back by the rotation read so far (a homography, exact for any depth) leaves a snippet
with only that remainder, and reading it again adds a part of it: N passes compound towards
the whole turn. No loss and no depth are involved, only N PoseNet passes, so this is far
cheaper than `evaluation.refine`; it is still not the paper's single reading, and eval-pose
says so in metrics.json and table.md.

The translations stay the first reading's: a PoseNet trained on single readings loses them on
a turned-back source (held-out drive, three mirrored checkpoints: tx correlation 0.88-0.91 ->
0.16-0.60 after 3-5 passes), since the forward motion then no longer points along the
source's optical axis (taking the last pass's instead was measured and not adopted,
docs/learning.md section 29).
"""

from __future__ import annotations

from torch import Tensor

from egodepth.geometry import mat_to_pose_vec, pose_vec_to_mat, rotate_views


def derotated_poses(pose_net, tgt: Tensor, srcs: Tensor, K: Tensor, first: Tensor, *,
                    passes: int) -> Tensor:
    """Pose vectors [B,S,D] after `passes` readings (1 returns `first` unchanged).

    first: PoseNet's pose vectors for (tgt, srcs) [B,S,D]; tgt [B,3,H,W], srcs [B,S,3,H,W] in
    [0,1], K [B,3,3] of these images. Pass k reads the sources turned by R^T, R the rotation
    so far; it then answers (R^T R_true, R^T t_true), so R <- R R_k.
    """
    if passes < 1:
        raise ValueError(f"passes: expected >= 1, got {passes}")
    if passes == 1:
        return first
    rotation = pose_net.rotation
    b, s = srcs.shape[:2]
    T = pose_vec_to_mat(first.float(), rotation)
    R, t = T[..., :3, :3], T[..., :3, 3]
    flat_srcs = srcs.reshape(b * s, *srcs.shape[2:]).float()
    flat_K = K.float().repeat_interleave(s, 0)
    for _ in range(passes - 1):
        # the view is turned by the reading so far as a given (detached); the composition
        # keeps every pass's gradient, so training (loss.pose_passes) can learn through it
        back = R.detach().transpose(-1, -2).reshape(b * s, 3, 3)
        turned = rotate_views(flat_srcs, back, flat_K)
        answer = pose_net(tgt, turned.reshape(srcs.shape), with_masks=False).pose_vec
        T_k = pose_vec_to_mat(answer.float(), rotation)
        R = R @ T_k[..., :3, :3]
    T = T.clone()
    T[..., :3, :3], T[..., :3, 3] = R, t
    return mat_to_pose_vec(T, rotation)
