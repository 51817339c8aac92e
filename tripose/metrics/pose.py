"""1-NN recognition figures of a test set: classification rate and angular-error accuracies,
overall and per object, plain and up to the objects' symmetries (the metric classes of
:mod:`tripose.metrics.retrieval` compute each figure)."""
from __future__ import annotations

from collections.abc import Sequence

import torch

from tripose.geometry.quaternion import quaternion_angle, quaternion_multiply
from tripose.metrics.retrieval import (
    THRESHOLDS_DEG,
    AngularAccuracy,
    ClassificationRate,
    MeanAngleError,
)

__all__ = ["THRESHOLDS_DEG", "retrieval_metrics", "symmetric_angle_error"]


def retrieval_metrics(
    pred_obj: torch.Tensor,
    pred_q: torch.Tensor,
    gt_obj: torch.Tensor,
    gt_q: torch.Tensor,
    names: Sequence[str] | None = None,
    prefix: str = "test",
    thresholds: Sequence[int] = THRESHOLDS_DEG,
    symmetries: Sequence[torch.Tensor] | None = None,
) -> dict[str, float]:
    """Classification rate and angular accuracies of retrieved templates.

    Angular accuracies are fractions of the correctly classified samples (the paper's
    convention); ``acc_<t>_all`` are fractions of all samples. Angles in degrees.

    Args:
        pred_obj: (N,) predicted object indices; pred_q: (N, 4) predicted quaternions.
        gt_obj: (N,) true object indices; gt_q: (N, 4) true quaternions.
        names: object names for the per-object keys (default: the index).
        prefix: key prefix, e.g. ``val`` or ``test``.
        symmetries: optional, per object, (n_o, 4) quaternions of its symmetry rotations in the
            model frame (identity included). Then ``acc_<t>_sym``, ``acc_<t>_all_sym`` and
            ``mean_angle_err_sym`` are added, with the error of a sample the smallest over the
            ground truth's symmetric equivalents ``q_gt * s``.

    Returns:
        Flat dict: ``<prefix>/classification``, ``<prefix>/acc_<t>``, ``<prefix>/acc_<t>_all``,
        ``<prefix>/mean_angle_err``, ``<prefix>/n`` and the same per object under
        ``<prefix>/obj_<name>/``.
    """
    err = torch.rad2deg(quaternion_angle(pred_q.double(), gt_q.double()))
    err_sym = None if symmetries is None else symmetric_angle_error(pred_q, gt_obj, gt_q, symmetries)
    out = _all(pred_obj, err, err_sym, gt_obj, prefix, thresholds)
    for o in gt_obj.unique().tolist():
        sel = gt_obj == o
        name = names[o] if names is not None else str(o)
        out.update(_all(pred_obj[sel], err[sel], None if err_sym is None else err_sym[sel], gt_obj[sel], f"{prefix}/obj_{name}", thresholds))
    return out


def symmetric_angle_error(
    pred_q: torch.Tensor, gt_obj: torch.Tensor, gt_q: torch.Tensor, symmetries: Sequence[torch.Tensor]
) -> torch.Tensor:
    """Per sample, the smallest angle (degrees) from ``pred_q`` to ``gt_q * s`` over the
    object's symmetries ``s``; (N,)."""
    err = torch.empty(len(gt_q), dtype=torch.float64)
    for o in gt_obj.unique().tolist():
        sel = (gt_obj == o).nonzero().squeeze(1)
        sym = symmetries[o].double()  # (n_o, 4)
        equiv = quaternion_multiply(gt_q[sel].double()[:, None, :], sym[None, :, :])  # (k, n_o, 4)
        err[sel] = quaternion_angle(pred_q[sel].double()[:, None, :], equiv).min(dim=1).values
    return torch.rad2deg(err)


def _all(pred_obj, err, err_sym, gt_obj, prefix, thresholds) -> dict[str, float]:
    out = _metrics(pred_obj, err, gt_obj, prefix, thresholds, "")
    if err_sym is not None:
        out.update(_metrics(pred_obj, err_sym, gt_obj, prefix, thresholds, "_sym"))
    return out


def _metrics(pred_obj, err, gt_obj, prefix, thresholds, suffix) -> dict[str, float]:
    """Figures of one error measure; ``n`` and classification only for the plain one (no suffix)."""
    n = len(gt_obj)
    out: dict[str, float] = {} if suffix else {f"{prefix}/n": float(n)}
    if n == 0:
        return out
    args = (pred_obj, None, gt_obj, None, err)  # rotations unused: the errors are given
    if not suffix:
        cls = ClassificationRate()
        cls.update(*args)
        out[f"{prefix}/classification"] = float(cls.compute())
    acc, mean = AngularAccuracy(thresholds), MeanAngleError()
    acc.update(*args)
    mean.update(*args)
    # No correctly classified sample: the paper's fraction is undefined; AngularAccuracy gives 0.
    out.update({f"{prefix}/{k}{suffix}": float(v) for k, v in acc.compute().items()})
    out[f"{prefix}/mean_angle_err{suffix}"] = float(mean.compute())
    return out
