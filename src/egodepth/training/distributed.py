"""Process-group setup for `torchrun --nproc_per_node=N -m egodepth train ...`.

torchrun sets RANK, WORLD_SIZE, LOCAL_RANK, MASTER_ADDR and MASTER_PORT; without them the
trainer runs as a single process and nothing here touches torch.distributed. The backend is
NCCL when every process drives its own GPU and gloo on CPU.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch
import torch.distributed as dist


@dataclass
class DistInfo:
    """Where this process sits in the job. world_size 1 means no process group."""

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def enabled(self) -> bool:
        return self.world_size > 1


def dist_info_from_env() -> DistInfo:
    """Read torchrun's environment; a plain `egodepth train` gets DistInfo() (one process)."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return DistInfo()
    return DistInfo(
        rank=int(os.environ["RANK"]),
        world_size=world,
        local_rank=int(os.environ.get("LOCAL_RANK", "0")),
    )


def init_process_group(info: DistInfo, device: torch.device) -> bool:
    """Join the group unless it is a single process or already initialised.

    Returns True if this call created the group (so the caller should destroy it).
    """
    if not info.enabled or dist.is_initialized():
        return False
    backend = "nccl" if device.type == "cuda" else "gloo"
    dist.init_process_group(backend=backend, rank=info.rank, world_size=info.world_size)
    return True


def all_gather_objects(obj, info: DistInfo) -> list:
    """Every rank's `obj`, in rank order (a list of one without a group)."""
    if not info.enabled:
        return [obj]
    out = [None] * info.world_size
    dist.all_gather_object(out, obj)
    return out


def any_flag(flags: torch.Tensor, info: DistInfo) -> torch.Tensor:
    """Element-wise max of a small float flag tensor over ranks, so all ranks stop together."""
    if info.enabled:
        dist.all_reduce(flags, op=dist.ReduceOp.MAX)
    return flags


def barrier(info: DistInfo) -> None:
    if info.enabled:
        dist.barrier()
