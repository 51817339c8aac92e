"""The pair term: squared distance between an anchor and its puller."""
from __future__ import annotations

import torch


def squared_distance(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """|a - b|^2 row-wise; (B, D), (B, D) -> (B,)."""
    return (a - b).pow(2).sum(-1)


def pair_loss(f_anchor: torch.Tensor, f_puller: torch.Tensor) -> torch.Tensor:
    """Per-pair |f_i - f_j|^2; (B, D), (B, D) -> (B,)."""
    return squared_distance(f_anchor, f_puller)
