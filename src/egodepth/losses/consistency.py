"""Backward-forward SE(3) consistency (paper III-B, eq. BF): L_bf = sum_s |T_{s->t} T_{t->s} - I|.

In this package's notation T_{t->s} (target to source, what eq. 1 warps with) is
T_src_from_tgt, and T_{s->t} is T_tgt_from_src, so the product is T_tgt_from_tgt = I when the
two are exact inverses. |.| is the entrywise L1 norm of the 4x4 difference (its bottom row is
always 0), summed over sources as in the paper and averaged over the batch, so the term does not
grow with the batch size but does keep the paper's sum over pairs.

The paper's sum weighs a unit of translation like a unit of rotation matrix; under
loss.normalize_depth translations come in units of the mean scene depth (~0.1 a frame instead
of SfMLearner's ~0.01), so the same sum weighs them about ten times more than in the paper's
setting (weighting the translation column apart was measured and not adopted).
"""

from __future__ import annotations

import torch
from torch import Tensor


def backward_forward_loss(T_src_from_tgt: Tensor, T_tgt_from_src: Tensor) -> Tensor:
    """T_src_from_tgt: [B,S,4,4] (forward), T_tgt_from_src: [B,S,4,4] (backward) -> scalar."""
    if T_src_from_tgt.dim() != 4 or T_src_from_tgt.shape[-2:] != (4, 4):
        raise ValueError(f"T_src_from_tgt: expected [B,S,4,4], got {list(T_src_from_tgt.shape)}")
    if T_tgt_from_src.shape != T_src_from_tgt.shape:
        raise ValueError(
            f"T_tgt_from_src: expected {list(T_src_from_tgt.shape)}, "
            f"got {list(T_tgt_from_src.shape)}"
        )
    eye = torch.eye(4, dtype=T_src_from_tgt.dtype, device=T_src_from_tgt.device)
    diff = (T_tgt_from_src @ T_src_from_tgt - eye).abs()
    rotation_part = diff[..., :3].sum((1, 2, 3))
    translation_part = diff[..., 3].sum((1, 2))
    return (rotation_part + translation_part).mean()
