"""The detection box's shape as evidence: templates whose silhouette box cannot be that shape are
not candidates (``retrieval.aspect_tol``).

A box crop is square (:mod:`tripose.data.crop`), so the network sees the box's aspect ratio only
through the object's outline, which clutter and occluders blur. The box itself is exact input:
a colour-only user has it, and a template at the right object and pose has a silhouette box of
nearly the same shape. The shape is compared as ``|log(w / h)|`` differences (symmetric in the two
sides, the same for a box and its transpose scaled). What separates them besides object and
pose, occlusion (the box is the visible part's) and the grid's spacing, sets the tolerance: on the
real LM-O training crops the difference to the GT-nearest template is 0.046 median, 0.26 at the
99th percentile (docs/real-photos.md).
"""
from __future__ import annotations

import math
from collections.abc import Sequence

import torch


def box_log_aspect(boxes: torch.Tensor | Sequence[Sequence[float]]) -> torch.Tensor:
    """``log(w / h)`` of boxes [x, y, w, h]: (Q, 4) -> (Q,) float32."""
    b = torch.as_tensor(boxes, dtype=torch.float64).reshape(-1, 4)
    if (b[:, 2:] <= 0).any():
        raise ValueError("box_log_aspect needs boxes with a positive width and height")
    return torch.log(b[:, 2] / b[:, 3]).float()


def mask_sides(mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Width and height of each mask's pixel bounds (first to last column and row it touches, as
    :func:`tripose.data.crop.mask_box`): (N, 1, S, S) or (N, S, S) bool -> two (N,) float32, 0
    for an empty mask."""
    m = mask.reshape(len(mask), *mask.shape[-2:]).bool()

    def extent(occupied: torch.Tensor) -> torch.Tensor:  # (N, L) -> (N,) last - first + 1, 0 if empty
        at = torch.arange(occupied.shape[1])
        first = torch.where(occupied, at, occupied.shape[1]).amin(1)
        last = torch.where(occupied, at, -1).amax(1)
        return (last - first + 1).clamp(min=0).float()

    return extent(m.any(-2)), extent(m.any(-1))


def mask_log_aspect(mask: torch.Tensor) -> torch.Tensor:
    """``log(w / h)`` of each mask's pixel bounds (:func:`mask_sides`): (N, 1, S, S) or (N, S, S)
    bool -> (N,) float32. An empty mask counts as square (0): it holds no evidence either way."""
    w, h = mask_sides(mask)
    empty = (w == 0) | (h == 0)
    return torch.where(empty, torch.zeros_like(w), torch.log(w.clamp(min=1) / h.clamp(min=1)))


def rolled_mask_shapes(mask: torch.Tensor, degrees: Sequence[float],
                       chunk: int = 2048) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """Per in-plane test variant (a query rolled by ``a`` degrees), the templates' silhouettes as
    the detection saw them: rolled back by ``-a``. A rolled query that matches a template shows the
    object at the template's pose rolled by ``-a`` in the frame the box was drawn in.

    Args:
        mask: (N, 1, S, S) bool template silhouettes; degrees: the variants' rolls.

    Returns:
        per roll, ((N,) ``log(w/h)`` of the rolled-back silhouette's box, (N,) its larger side over
        the template's own larger side: a box crop is scaled by the larger side, so a rolled
        query shows the template's object this many times smaller than the template does).
    """
    from tripose.augment.inplane import roll_masks

    if not degrees:  # no variants: nothing to measure (the Predictor asks at start-up)
        return []
    w0, h0 = mask_sides(mask)
    own = torch.maximum(w0, h0).clamp(min=1)
    out = []
    for deg in degrees:
        rolled = torch.cat([roll_masks(m, torch.full((len(m),), -math.radians(float(deg)))) for m in mask.split(chunk)]) \
            if len(mask) else mask
        w, h = mask_sides(rolled)
        out.append((mask_log_aspect(rolled), torch.where(own > 1, torch.maximum(w, h).clamp(min=1) / own, torch.ones_like(own))))
    return out


def rolled_mask_log_aspects(mask: torch.Tensor, degrees: Sequence[float]) -> list[torch.Tensor]:
    """Per in-plane variant, the templates' ``log(w/h)`` rolled back (:func:`rolled_mask_shapes`)."""
    return [a for a, _ in rolled_mask_shapes(mask, degrees)]


def aspect_allowed(q_aspect: torch.Tensor, db_aspect: torch.Tensor, neighbours: torch.Tensor, tol: float) -> torch.Tensor:
    """Which of each query's neighbours have a box shape within ``tol`` of the query's.

    Args:
        q_aspect: (Q,) the queries' ``log(w / h)``; db_aspect: (N,) the templates'.
        neighbours: (Q, k) template indices (-1: no hit).
        tol: the largest ``|log(w / h)|`` difference allowed.

    Returns:
        (Q, k) bool; False at -1 slots.
    """
    valid = neighbours >= 0
    d = (db_aspect[neighbours.clamp(min=0)] - q_aspect[:, None]).abs()
    return valid & (d <= tol)


def aspect_tolerance(box_aspect: torch.Tensor, template_aspect: torch.Tensor, quantile: float = 0.99) -> float:
    """The box-shape gate's tolerance from crops with known poses (e.g. the real training crops):
    the ``quantile`` of ``|log(w/h)|`` differences between each crop's box and the template
    nearest its GT pose (both (M,)), what occlusion and the grid's spacing leave between them."""
    if len(box_aspect) == 0 or len(box_aspect) != len(template_aspect):
        raise ValueError(f"aspect_tolerance needs as many template shapes as crops (>= 1), got "
                         f"{len(template_aspect)} for {len(box_aspect)}")
    return float(torch.quantile((box_aspect - template_aspect).abs().double(), quantile))
