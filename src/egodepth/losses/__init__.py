"""Loss terms of the paper's eq. (full), each a pure function of tensors."""

from egodepth.losses.consistency import backward_forward_loss
from egodepth.losses.explainability import mask_regularizer
from egodepth.losses.photometric import (
    distance_pairs,
    min_reprojection,
    photometric_error,
    photometric_loss,
    reduce_photometric,
)
from egodepth.losses.smoothness import (
    edge_aware_smoothness,
    normalize_disparity,
    second_order_smoothness,
)

__all__ = [
    "backward_forward_loss",
    "distance_pairs",
    "edge_aware_smoothness",
    "mask_regularizer",
    "min_reprojection",
    "normalize_disparity",
    "photometric_error",
    "photometric_loss",
    "reduce_photometric",
    "second_order_smoothness",
]
