"""A shuffling sampler whose order is a pure function of (seed, epoch).

Unlike ``RandomSampler``, its order does not depend on RNG state carried across epochs, so a run resumed
from a checkpoint sees the same batches as an uninterrupted one; under DDP, Accelerate shards its batches.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
from torch.utils.data import Sampler


class EpochShuffleSampler(Sampler[int]):
    """Permutation of range(n) drawn from ``default_rng((seed, epoch))``; call ``set_epoch`` each epoch."""

    def __init__(self, n: int, seed: int = 0):
        self.n, self.seed, self.epoch = n, seed, 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __iter__(self) -> Iterator[int]:
        return iter(np.random.default_rng((self.seed, self.epoch)).permutation(self.n).tolist())

    def __len__(self) -> int:
        return self.n
