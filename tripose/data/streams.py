"""Random streams of online batch generation, derived from (seed, epoch, rank).

Each random source of a training batch (the triplet sampler, the background noise, the
photometric jitter) owns a ``torch.Generator``. At the start of every epoch each one is reseeded
from its own base seed, the epoch number and the process rank, instead of running on from where
the last epoch left it. That gives three properties at no cost:

* a run resumed from an epoch-end checkpoint draws exactly the batches the uninterrupted run drew
  (no generator state needs saving);
* under DDP, each rank draws different triplets and backgrounds from the same config seed;
* epoch ``e`` of a run is reproducible on its own (previews, debugging).
"""
from __future__ import annotations

from collections.abc import Iterable

import numpy as np
import torch


def stream_seed(base: int, epoch: int, rank: int = 0) -> int:
    """A 63-bit seed for ``(base, epoch, rank)``; distinct inputs give independent streams
    (numpy's ``SeedSequence`` hashes them, so nearby epochs are not correlated)."""
    if epoch < 0 or rank < 0:
        raise ValueError(f"epoch and rank must be >= 0, got {epoch}, {rank}")
    state = np.random.SeedSequence([int(base) & (2**63 - 1), int(epoch), int(rank)]).generate_state(1, np.uint64)
    return int(state[0]) & (2**63 - 1)


def reseed(streams: Iterable[tuple[torch.Generator, int]], epoch: int, rank: int = 0) -> None:
    """Reseeds every ``(generator, base_seed)`` pair for ``epoch`` on process ``rank``."""
    for generator, base in streams:
        generator.manual_seed(stream_seed(base, epoch, rank))
