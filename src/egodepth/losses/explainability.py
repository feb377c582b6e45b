"""Mask regularizer L_reg (paper III-A): cross-entropy of the mask against the constant 1.

Without it the masked photometric loss (eq. exp) is minimised by a mask of zeros. It applies
to whichever mask weights the loss: ExpNet's E or the attention alpha (paper III-C).
"""

from __future__ import annotations

from torch import Tensor


def mask_regularizer(mask: Tensor, *, eps: float = 1e-6) -> Tensor:
    """mask: any shape (e.g. [B,S,h,w] or [B,1,h,w]) with values in [0,1] -> scalar
    mean -log(mask), the binary cross-entropy against 1.

    Written out instead of F.binary_cross_entropy, which autocast refuses on CUDA; the clamp
    keeps a saturated mask finite (BCE clamps its log at -100 for the same reason).
    """
    return -mask.float().clamp(min=eps).log().mean()
