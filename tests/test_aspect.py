"""The box-shape gate of the retrieval: shapes of boxes and masks, and matching under the gate."""
from __future__ import annotations

import math

import pytest
import torch

from tripose.retrieval.aspect import (
    aspect_allowed,
    box_log_aspect,
    mask_log_aspect,
    rolled_mask_log_aspects,
    rolled_mask_shapes,
)
from tripose.retrieval.index import Index
from tripose.retrieval.match import RetrievalSettings, match


def test_box_and_mask_shapes():
    assert box_log_aspect([[5, 7, 40, 20], [0, 0, 10, 10]]).tolist() == pytest.approx([math.log(2), 0.0])
    with pytest.raises(ValueError, match="positive width"):
        box_log_aspect([[0, 0, 0, 5]])
    m = torch.zeros(3, 1, 16, 16, dtype=torch.bool)
    m[0, 0, 2:6, 1:13] = True  # 12 wide, 4 high
    m[1, 0, 1:3, 2:4] = True  # two blobs: the bounds span both, as mask_box's do
    m[1, 0, 9:11, 8:10] = True
    a = mask_log_aspect(m)
    assert a[0].item() == pytest.approx(math.log(12 / 4))
    assert a[1].item() == pytest.approx(math.log(8 / 10))  # columns 2..9, rows 1..10
    assert a[2].item() == 0.0  # empty: no evidence
    assert mask_log_aspect(m.transpose(-1, -2))[0].item() == pytest.approx(-math.log(3))


def test_allowed_neighbours_and_padding_slots():
    ok = aspect_allowed(torch.tensor([0.0]), torch.tensor([0.1, 0.5, -0.2]), torch.tensor([[0, 1, 2, -1]]), 0.25)
    assert ok.tolist() == [[True, False, True, False]]


def _line_db():
    """Six templates on a line in descriptor space, each its own pose, two objects."""
    f = torch.tensor([[float(i), 0.0] for i in range(6)])
    obj = torch.tensor([0, 0, 0, 1, 1, 1])
    q = torch.zeros(6, 4)
    q[:, 0] = 1
    return Index(f, backend="torch"), f, obj, q


def test_the_gate_keeps_the_nearest_templates_of_the_boxs_shape():
    index, f, obj, q = _line_db()
    shapes = torch.tensor([0.8, 0.0, 0.8, 0.0, 0.8, 0.0])
    query = torch.tensor([[0.1, 0.0], [3.1, 0.0]])  # nearest: templates 0 and 3
    plain = match(index, obj, q, query, k=3)
    assert plain.neighbours.tolist() == [[0, 1, 2], [3, 4, 2]]
    gated = match(index, obj, q, query, k=3, aspect=(torch.tensor([0.0, 0.8]), shapes), aspect_tol=0.3)
    # Query 0 is square: templates 1, 3, 5 only; query 1 is wide: 0, 2, 4 (no longer 3, of object 1).
    assert gated.neighbours.tolist() == [[1, 3, 5], [4, 2, 0]]
    assert gated.obj.tolist() == [0, 1] and gated.best.tolist() == [1, 4]
    assert torch.isfinite(gated.distances).all()
    # Fewer allowed than k: the rest are empty slots (-1, inf) that no vote or refinement counts.
    few = match(index, obj, q, query[:1], k=4, aspect=(torch.tensor([0.0]), torch.tensor([9.0, 0.0, 9, 9, 9, 0.1])),
                aspect_tol=0.3, refine=True, vote=True)
    assert few.neighbours.tolist() == [[1, 5, -1, -1]] and torch.isinf(few.distances[0, 2:]).all()
    assert few.obj.tolist() == [0]
    # No template of that shape at all: the descriptor is all the evidence, the plain neighbours answer.
    none = match(index, obj, q, query, k=3, aspect=(torch.tensor([5.0, 5.0]), shapes), aspect_tol=0.3)
    assert none.neighbours.tolist() == plain.neighbours.tolist()


def test_settings_gate_only_with_a_tolerance_and_shapes():
    index, f, obj, q = _line_db()
    shapes = (torch.tensor([0.0]), torch.tensor([0.8, 0.0, 0.8, 0.0, 0.8, 0.0]))
    query = torch.tensor([[0.1, 0.0]])
    assert RetrievalSettings().match(index, obj, q, query, shapes).neighbours.tolist() == [[0]]
    assert RetrievalSettings(aspect_tol=0.3).match(index, obj, q, query).neighbours.tolist() == [[0]]
    assert RetrievalSettings(aspect_tol=0.3).match(index, obj, q, query, shapes).neighbours.tolist() == [[1]]
    with pytest.raises(ValueError, match="box shapes for 1 queries"):
        RetrievalSettings(aspect_tol=0.3).match(index, obj, q, query, (torch.zeros(2), shapes[1]))


def test_rolled_template_shapes_follow_the_roll():
    """A wide bar rolled a quarter turn is as tall as it was wide; a small roll of a long bar
    widens its box (it leans), and the rolls in either direction agree with rotate_patches'."""
    from tripose.augment.inplane import roll_masks, rotate_patches

    m = torch.zeros(2, 1, 33, 33, dtype=torch.bool)
    m[0, 0, 14:19, 4:29] = True  # 25 x 5
    m[1, 0, 10:23, 10:23] = True  # square
    quarter, small = rolled_mask_log_aspects(m, [90.0, 15.0])
    assert quarter[0].item() == pytest.approx(-math.log(5), abs=0.05) and abs(quarter[1].item()) < 0.05
    assert math.log(5) - 0.9 < small[0].item() < math.log(5) - 0.2  # leaning: taller box, still wide
    (_, grow45), = rolled_mask_shapes(m, [45.0])
    assert grow45[1].item() == pytest.approx(math.sqrt(2), abs=0.1)  # a square's box, rolled 45 deg
    angle = torch.full((2,), 0.3)
    _, _, via_patches, _ = rotate_patches(torch.zeros(2, 3, 33, 33, dtype=torch.uint8), torch.ones(2, 1, 33, 33), m, angle)
    assert torch.equal(roll_masks(m, angle), via_patches)


def test_the_tolerance_is_a_quantile_of_the_shape_differences():
    from tripose.retrieval.aspect import aspect_tolerance

    box = torch.linspace(0, 1, 101)
    assert aspect_tolerance(box, torch.zeros(101), 0.99) == pytest.approx(0.99)
    assert aspect_tolerance(-box, torch.zeros(101), 0.5) == pytest.approx(0.5)
    with pytest.raises(ValueError, match="as many template shapes as crops"):
        aspect_tolerance(box, torch.zeros(3))
