"""The triplet term max(0, 1 - |f_i - f_k|^2 / (|f_i - f_j|^2 + m)) with margin strategies.

i = anchor, j = puller (same object, nearest pose), k = pusher. The margin m is either a
constant (Wohlhart & Lepetit) or dynamic (Zakharov et al.): the angle between anchor and
PUSHER poses when they show the same object, else a constant n > pi.
"""
from __future__ import annotations

import math

import torch
from torch import nn

from tripose.geometry.quaternion import quaternion_angle
from tripose.losses.pairs import pair_loss, squared_distance


class StaticMargin:
    """m = ``margin`` for every triplet."""

    def __init__(self, margin: float = 0.01) -> None:
        if margin <= 0:
            raise ValueError(f"loss.margin must be > 0 for a static margin, got {margin}")
        self.margin = margin

    def __call__(self, q_anchor: torch.Tensor, q_pusher: torch.Tensor, obj_anchor: torch.Tensor, obj_pusher: torch.Tensor) -> torch.Tensor:
        return torch.full((len(obj_anchor),), self.margin, dtype=q_anchor.dtype)


class DynamicMargin:
    """m = theta(q_anchor, q_pusher) if the pusher shows the anchor's object, else ``n`` (> pi)."""

    def __init__(self, n: float = 4.0) -> None:
        if n <= math.pi:
            raise ValueError(f"loss.margin must be > pi for a dynamic margin (the different-object constant n), got {n}")
        self.n = n

    def __call__(self, q_anchor: torch.Tensor, q_pusher: torch.Tensor, obj_anchor: torch.Tensor, obj_pusher: torch.Tensor) -> torch.Tensor:
        same = obj_anchor == obj_pusher
        return torch.where(same, quaternion_angle(q_anchor, q_pusher), torch.full_like(q_anchor[:, 0], self.n))


def triplet_loss(f_anchor: torch.Tensor, f_puller: torch.Tensor, f_pusher: torch.Tensor, margin: torch.Tensor) -> torch.Tensor:
    """Per-triplet max(0, 1 - d_ik / (d_ij + m)).

    Args:
        f_anchor, f_puller, f_pusher: (B, D) descriptors.
        margin: (B,) margins.

    Returns:
        (B,) losses in [0, 1].
    """
    d_ij = squared_distance(f_anchor, f_puller)
    d_ik = squared_distance(f_anchor, f_pusher)
    return torch.clamp(1 - d_ik / (d_ij + margin), min=0)


class TripletPairLoss(nn.Module):
    """L = mean triplet term + ``pair_weight`` * mean pair term.

    The margin in radians (dynamic) or distance units (static) is multiplied by
    ``margin_scale``: the ratio form has a degenerate minimum at one point when margins are
    >= 1 and the pair term is unweighted (docs/design-decisions.md), so radians are scaled down.

    Args:
        kind: ``static`` or ``dynamic``.
        margin: static m, or the dynamic different-object constant n (> pi).
        margin_scale: factor applied to every margin.
        pair_weight: weight of the pair term.
    """

    def __init__(self, kind: str = "dynamic", margin: float = 4.0, margin_scale: float = 0.1, pair_weight: float = 1.0) -> None:
        super().__init__()
        if kind == "static":
            self.margin_fn: StaticMargin | DynamicMargin = StaticMargin(margin)
        elif kind == "dynamic":
            self.margin_fn = DynamicMargin(margin)
        else:
            raise ValueError(f"loss.kind must be 'static' or 'dynamic', got {kind!r}")
        if margin_scale <= 0:
            raise ValueError(f"loss.margin_scale must be > 0, got {margin_scale}")
        if pair_weight < 0:
            raise ValueError(f"loss.pair_weight must be >= 0, got {pair_weight}")
        self.kind, self.margin_scale, self.pair_weight = kind, margin_scale, pair_weight

    def forward(
        self,
        f_anchor: torch.Tensor,
        f_puller: torch.Tensor,
        f_pusher: torch.Tensor,
        q_anchor: torch.Tensor,
        q_pusher: torch.Tensor,
        obj_anchor: torch.Tensor,
        obj_pusher: torch.Tensor,
    ) -> dict[str, torch.Tensor]:
        """Computes the loss and diagnostics.

        Args:
            f_*: (B, D) descriptors; q_*: (B, 4) quaternions; obj_*: (B,) object indices.

        Returns:
            ``loss`` (scalar) plus ``triplet``, ``pair``, ``d_ij``, ``d_ik`` (means) and
            ``active`` (fraction of triplets with a non-zero term). An empty batch gives 0s.
        """
        m = self.margin_fn(q_anchor, q_pusher, obj_anchor, obj_pusher).to(f_anchor.dtype) * self.margin_scale
        t = triplet_loss(f_anchor, f_puller, f_pusher, m)
        p = pair_loss(f_anchor, f_puller)
        n = max(len(t), 1)  # sums over max(n, 1): no triplet gives 0, not NaN
        triplet, pair = t.sum() / n, p.sum() / n
        with torch.no_grad():
            stats = {
                "d_ij": p.sum() / n,
                "d_ik": squared_distance(f_anchor, f_pusher).sum() / n,
                "active": (t > 0).float().sum() / n,
            }
        return {"loss": triplet + self.pair_weight * pair, "triplet": triplet, "pair": pair, **stats}
