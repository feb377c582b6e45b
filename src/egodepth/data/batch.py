"""What the dataset hands the training system: one dataclass with named, shaped fields."""

from __future__ import annotations

from dataclasses import dataclass, fields

import torch
from torch import Tensor


@dataclass
class Batch:
    """A batch of snippets. Images are float32 RGB in [0, 1] (tested at the dataset).

    tgt: [B,3,H,W] the target frame t.
    srcs: [B,S,3,H,W] the source frames in time order without t: (t-1, t+1) for 3-frame
        snippets, (t-2, t-1, t+1, t+2) for 5-frame ones.
    K: [B,3,3] intrinsics of these (resized, cropped, flipped) images.
    gt_depth: [B,1,H,W] dense target depth in metres, where the data have it (synthetic).
    gt_T_src_from_tgt: [B,S,4,4] true relative poses, where the data have poses.
    moving_mask: [B,1,H,W] 1 on moving-object pixels of the target (synthetic).
    """

    tgt: Tensor
    srcs: Tensor
    K: Tensor
    gt_depth: Tensor | None = None
    gt_T_src_from_tgt: Tensor | None = None
    moving_mask: Tensor | None = None

    def to(self, device, non_blocking: bool = False) -> Batch:
        moved = {
            f.name: (v.to(device, non_blocking=non_blocking) if v is not None else None)
            for f in fields(self)
            for v in [getattr(self, f.name)]
        }
        return Batch(**moved)

    @property
    def num_sources(self) -> int:
        return self.srcs.shape[1]


def collate(samples: list[dict[str, Tensor]]) -> Batch:
    """Stack dataset samples (dicts keyed by Batch field names) into a Batch.

    An optional field is kept only if every sample has it.
    """
    out = {}
    for f in fields(Batch):
        values = [s.get(f.name) for s in samples]
        out[f.name] = torch.stack(values) if all(v is not None for v in values) else None
    return Batch(**out)
