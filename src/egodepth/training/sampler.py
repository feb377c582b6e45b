"""A seeded per-epoch permutation sampler whose position is (epoch, batch), so resume is exact.

Each epoch draws `randperm(n)` from a generator seeded with (seed, epoch): the order of an
epoch never depends on how many epochs ran in this process, so a run resumed at
(epoch, batch) sees exactly the batches an uninterrupted run would have seen. Under DDP the
permutation is padded to a multiple of the world size and dealt round-robin, as
torch.utils.data.DistributedSampler does, so every rank gets the same number of batches.
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import torch
from torch.utils.data import Sampler


class EpochBatchSampler(Sampler[list[int]]):
    """Yields lists of `batch_size` dataset indices; the last incomplete batch is dropped.

    num_samples: dataset length. rank, world_size: this process's shard.
    """

    def __init__(
        self,
        num_samples: int,
        batch_size: int,
        *,
        seed: int = 0,
        rank: int = 0,
        world_size: int = 1,
        shuffle: bool = True,
    ) -> None:
        if num_samples < 1:
            raise ValueError(f"num_samples={num_samples}: expected at least 1")
        if batch_size < 1:
            raise ValueError(f"batch_size={batch_size}: expected at least 1")
        if not 0 <= rank < world_size:
            raise ValueError(f"rank={rank}: expected 0 <= rank < world_size={world_size}")
        self.num_samples = num_samples
        self.batch_size = batch_size
        self.seed = seed
        self.rank = rank
        self.world_size = world_size
        self.shuffle = shuffle
        self.epoch = 0
        self.start_batch = 0

    @property
    def samples_per_rank(self) -> int:
        return math.ceil(self.num_samples / self.world_size)

    @property
    def batches_per_epoch(self) -> int:
        return self.samples_per_rank // self.batch_size

    def set_epoch(self, epoch: int, start_batch: int = 0) -> None:
        """Iterate epoch `epoch`, skipping its first `start_batch` batches (a resume)."""
        if not 0 <= start_batch <= self.batches_per_epoch:
            raise ValueError(
                f"start_batch={start_batch}: expected 0..{self.batches_per_epoch} batches"
            )
        self.epoch = epoch
        self.start_batch = start_batch

    def epoch_indices(self, epoch: int) -> list[int]:
        """This rank's sample order for `epoch` (before batching)."""
        if self.shuffle:
            g = torch.Generator().manual_seed(self.seed * 1_000_003 + epoch)
            order = torch.randperm(self.num_samples, generator=g).tolist()
        else:
            order = list(range(self.num_samples))
        total = self.samples_per_rank * self.world_size
        order = (order * math.ceil(total / len(order)))[:total]
        return order[self.rank :: self.world_size]

    def __iter__(self) -> Iterator[list[int]]:
        order = self.epoch_indices(self.epoch)
        bs = self.batch_size
        for b in range(self.start_batch, self.batches_per_epoch):
            yield order[b * bs : (b + 1) * bs]

    def __len__(self) -> int:
        return self.batches_per_epoch - self.start_batch
