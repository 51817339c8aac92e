"""Retrieval metrics as torchmetrics ``Metric`` classes: sums as states, so that they add up
over batches and reduce across processes (DDP) before ``compute``. They are the one
implementation of each figure: :func:`tripose.metrics.pose.retrieval_metrics` composes them per
object and per error measure.

Each ``update`` takes the predicted and true objects and rotations of a batch of queries:
``pred_obj`` (B,), ``pred_q`` (B, 4), ``gt_obj`` (B,), ``gt_q`` (B, 4) (w, x, y, z); and
optionally ``err`` (B,), the errors in degrees to count instead of the plain angle between
``pred_q`` and ``gt_q`` (e.g. the error up to the object's symmetries).
"""
from __future__ import annotations

from collections.abc import Sequence

import torch
from torchmetrics import Metric

from tripose.geometry.quaternion import quaternion_angle

#: The paper's angular-error thresholds, degrees.
THRESHOLDS_DEG: tuple[int, ...] = (10, 20, 40)


def angle_error_deg(pred_q: torch.Tensor, gt_q: torch.Tensor) -> torch.Tensor:
    """(B,) rotation error in degrees between (B, 4) quaternions."""
    return torch.rad2deg(quaternion_angle(pred_q.double(), gt_q.double()))


def _errors(pred_q: torch.Tensor, gt_q: torch.Tensor, err: torch.Tensor | None) -> torch.Tensor:
    return angle_error_deg(pred_q, gt_q) if err is None else err.double()


class ClassificationRate(Metric):
    """Fraction of queries whose nearest template shows the right object."""

    full_state_update = False

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        self.add_state("correct", torch.tensor(0, dtype=torch.long), dist_reduce_fx="sum")
        self.add_state("total", torch.tensor(0, dtype=torch.long), dist_reduce_fx="sum")

    def update(self, pred_obj: torch.Tensor, pred_q: torch.Tensor, gt_obj: torch.Tensor, gt_q: torch.Tensor,
               err: torch.Tensor | None = None) -> None:
        self.correct += (pred_obj == gt_obj).sum()
        self.total += len(gt_obj)

    def compute(self) -> torch.Tensor:
        return self.correct.double() / self.total.clamp(min=1)


class AngularAccuracy(Metric):
    """The paper's angular-error histogram: per threshold t, the fraction of queries with the
    right object and an error below t, over the correctly classified queries (``acc_<t>``) and
    over all queries (``acc_<t>_all``); plus counts in ``bin_deg``-wide bins of [0, 180] for plots.

    Args:
        thresholds: degrees.
        bin_deg: histogram bin width in degrees.
    """

    full_state_update = False

    def __init__(self, thresholds: Sequence[int] = THRESHOLDS_DEG, bin_deg: float = 5.0, **kwargs) -> None:
        super().__init__(**kwargs)
        self.thresholds, self.bin_deg = tuple(thresholds), bin_deg
        self.add_state("hits", torch.zeros(len(self.thresholds), dtype=torch.long), dist_reduce_fx="sum")
        self.add_state("correct", torch.tensor(0, dtype=torch.long), dist_reduce_fx="sum")
        self.add_state("total", torch.tensor(0, dtype=torch.long), dist_reduce_fx="sum")
        self.add_state("bins", torch.zeros(int(round(180 / bin_deg)), dtype=torch.long), dist_reduce_fx="sum")

    def update(self, pred_obj: torch.Tensor, pred_q: torch.Tensor, gt_obj: torch.Tensor, gt_q: torch.Tensor,
               err: torch.Tensor | None = None) -> None:
        ok = pred_obj == gt_obj
        err = _errors(pred_q, gt_q, err)[ok]
        t = torch.tensor(self.thresholds, dtype=err.dtype, device=err.device)
        self.hits += (err[:, None] < t[None, :]).sum(0)
        self.correct += ok.sum()
        self.total += len(gt_obj)
        b = (err / self.bin_deg).long().clamp(max=len(self.bins) - 1)
        self.bins += torch.bincount(b, minlength=len(self.bins))

    def compute(self) -> dict[str, torch.Tensor]:
        out = {}
        for j, t in enumerate(self.thresholds):
            out[f"acc_{t}"] = self.hits[j].double() / self.correct.clamp(min=1)
            out[f"acc_{t}_all"] = self.hits[j].double() / self.total.clamp(min=1)
        return out

    def histogram(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(bin edges (n+1,) degrees, counts (n,)) of the correctly classified queries' errors."""
        edges = torch.arange(len(self.bins) + 1, dtype=torch.float64) * self.bin_deg
        return edges, self.bins.clone()


class MeanAngleError(Metric):
    """Mean rotation error in degrees over the correctly classified queries (NaN when none)."""

    full_state_update = False

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        self.add_state("err_sum", torch.tensor(0.0, dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("correct", torch.tensor(0, dtype=torch.long), dist_reduce_fx="sum")

    def update(self, pred_obj: torch.Tensor, pred_q: torch.Tensor, gt_obj: torch.Tensor, gt_q: torch.Tensor,
               err: torch.Tensor | None = None) -> None:
        ok = pred_obj == gt_obj
        self.err_sum += _errors(pred_q, gt_q, err)[ok].sum()
        self.correct += ok.sum()

    def compute(self) -> torch.Tensor:
        if int(self.correct) == 0:
            return torch.tensor(float("nan"), dtype=torch.float64)
        return self.err_sum / self.correct
