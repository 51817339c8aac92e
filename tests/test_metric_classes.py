"""torchmetrics classes against hand-computed values and the functional metrics."""
from __future__ import annotations

import math

import pytest
import torch

from tripose.metrics.pose import retrieval_metrics
from tripose.metrics.retrieval import (
    AngularAccuracy,
    ClassificationRate,
    MeanAngleError,
)


def _z(deg: float) -> torch.Tensor:
    h = math.radians(deg) / 2
    return torch.tensor([math.cos(h), 0.0, 0.0, math.sin(h)])


def _batch():
    # 5 queries: errors 7, 17, 33, 61 deg (off the bin edges) with the right object, and one wrong object.
    gt_q = torch.stack([_z(0)] * 5)
    pred_q = torch.stack([_z(7), _z(17), _z(33), _z(61), _z(1)])
    gt_obj = torch.tensor([0, 0, 1, 1, 1])
    pred_obj = torch.tensor([0, 0, 1, 1, 0])
    return pred_obj, pred_q, gt_obj, gt_q


def test_metric_classes_match_hand_computed_values():
    b = _batch()
    cls, acc, mean = ClassificationRate(), AngularAccuracy(), MeanAngleError()
    for m in (cls, acc, mean):
        m.update(*b)
    assert float(cls.compute()) == pytest.approx(4 / 5)
    a = {k: float(v) for k, v in acc.compute().items()}
    assert a == pytest.approx({"acc_10": 1 / 4, "acc_20": 2 / 4, "acc_40": 3 / 4,
                               "acc_10_all": 1 / 5, "acc_20_all": 2 / 5, "acc_40_all": 3 / 5})
    assert float(mean.compute()) == pytest.approx((7 + 17 + 33 + 61) / 4, abs=1e-4)
    edges, counts = acc.histogram()
    assert counts.sum() == 4 and counts[1] == counts[3] == counts[6] == counts[12] == 1
    assert edges[0] == 0 and edges[-1] == 180


def test_updates_accumulate_like_one_batch_and_agree_with_the_functional_form():
    b = _batch()
    split = [tuple(t[:2] for t in b), tuple(t[2:] for t in b)]
    acc, mean = AngularAccuracy(), MeanAngleError()
    for part in split:
        acc.update(*part)
        mean.update(*part)
    ref = retrieval_metrics(*b)
    for k, v in acc.compute().items():
        assert float(v) == pytest.approx(ref[f"test/{k}"])
    assert float(mean.compute()) == pytest.approx(ref["test/mean_angle_err"], abs=1e-6)


def test_no_correct_query_gives_zero_accuracy_and_nan_mean():
    pred_obj, pred_q, gt_obj, gt_q = _batch()
    acc, mean = AngularAccuracy(), MeanAngleError()
    acc.update(pred_obj + 5, pred_q, gt_obj, gt_q)
    mean.update(pred_obj + 5, pred_q, gt_obj, gt_q)
    assert all(float(v) == 0 for v in acc.compute().values())
    assert math.isnan(float(mean.compute()))
