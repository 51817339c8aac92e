"""1-NN recognition metrics: classification rate and angular-error accuracies."""
from __future__ import annotations

from collections.abc import Sequence

import torch

from tripose.geometry.quaternion import quaternion_angle

THRESHOLDS_DEG: tuple[int, ...] = (10, 20, 40)


def retrieval_metrics(
    pred_obj: torch.Tensor,
    pred_q: torch.Tensor,
    gt_obj: torch.Tensor,
    gt_q: torch.Tensor,
    names: Sequence[str] | None = None,
    prefix: str = "test",
    thresholds: Sequence[int] = THRESHOLDS_DEG,
) -> dict[str, float]:
    """Classification rate and angular accuracies of retrieved templates.

    Angular accuracies are fractions of the correctly classified samples (the paper's
    convention); ``acc_<t>_all`` are fractions of all samples. Angles in degrees.

    Args:
        pred_obj: (N,) predicted object indices; pred_q: (N, 4) predicted quaternions.
        gt_obj: (N,) true object indices; gt_q: (N, 4) true quaternions.
        names: object names for the per-object keys (default: the index).
        prefix: key prefix, e.g. ``val`` or ``test``.

    Returns:
        Flat dict: ``<prefix>/classification``, ``<prefix>/acc_<t>``, ``<prefix>/acc_<t>_all``,
        ``<prefix>/mean_angle_err``, ``<prefix>/n`` and the same per object under
        ``<prefix>/obj_<name>/``.
    """
    out = _metrics(pred_obj, pred_q, gt_obj, gt_q, prefix, thresholds)
    for o in gt_obj.unique().tolist():
        sel = gt_obj == o
        name = names[o] if names is not None else str(o)
        out.update(_metrics(pred_obj[sel], pred_q[sel], gt_obj[sel], gt_q[sel], f"{prefix}/obj_{name}", thresholds))
    return out


def _metrics(pred_obj, pred_q, gt_obj, gt_q, prefix, thresholds) -> dict[str, float]:
    n = len(gt_obj)
    out: dict[str, float] = {f"{prefix}/n": float(n)}
    if n == 0:
        return out
    correct = pred_obj == gt_obj
    err = torch.rad2deg(quaternion_angle(pred_q.double(), gt_q.double()))
    nc = int(correct.sum())
    out[f"{prefix}/classification"] = nc / n
    for t in thresholds:
        hit = correct & (err < t)
        # No correctly classified sample: the paper's fraction is undefined; report 0.
        out[f"{prefix}/acc_{t}"] = float(hit.sum()) / nc if nc else 0.0
        out[f"{prefix}/acc_{t}_all"] = float(hit.sum()) / n
    out[f"{prefix}/mean_angle_err"] = float(err[correct].mean()) if nc else float("nan")
    return out
