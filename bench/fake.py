"""Random stand-ins for rendered sets: patches of the real sizes, so that benchmarks time tensor
work alone, without rendering (and without Hydra, for the GPU check)."""
from __future__ import annotations

import torch

from tripose.data.samples import SampleSet


def fake_set(n: int, objects: int, size: int, seed: int) -> SampleSet:
    """``n`` patches of ``objects`` objects: random colour, a centred square object, random unit poses."""
    g = torch.Generator().manual_seed(seed)
    mask = torch.zeros(n, 1, size, size, dtype=torch.bool)
    mask[..., size // 4 : 3 * size // 4, size // 4 : 3 * size // 4] = True
    q = torch.randn(n, 4, generator=g)
    return SampleSet(
        rgb=torch.randint(0, 256, (n, 3, size, size), generator=g, dtype=torch.uint8),
        depth=torch.where(mask, torch.rand(n, 1, size, size, generator=g) * 0.5 + 0.25, 1.0).half(),
        mask=mask, obj=torch.arange(n) % objects, q=q / q.norm(dim=1, keepdim=True),
    )
