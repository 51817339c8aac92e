"""Several trained descriptor networks as one: their descriptors side by side.

Independently trained networks (other seeds) err on different crops; matched with their
descriptors concatenated, a query's squared distance to a template is the sum of the members'
squared distances, so a template must be near under every member to win. On the real LM-O
frames two seeds of the colour preset gain 0.04-0.06 of acc_20 this way over either alone
(docs/real-photos.md), while two checkpoints of one run gain nothing.
"""
from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn


class DescriptorEnsemble(nn.Module):
    """Runs each member on the same input and concatenates their descriptors.

    Args:
        members: descriptor networks taking the same (B, C, S, S) input, each -> (B, D_i).

    Forward: (B, C, S, S) -> (B, sum_i D_i). The members' descriptors are not rescaled: they are
    trained with the same loss and margins, so their distances are on the same scale.
    """

    def __init__(self, members: Sequence[nn.Module]) -> None:
        super().__init__()
        if len(members) < 2:
            raise ValueError(f"an ensemble needs at least 2 member networks, got {len(members)}")
        self.members = nn.ModuleList(members)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.cat([m(x) for m in self.members], dim=1)
