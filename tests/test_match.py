"""Approximate indexes, k-NN matching and the top-k rotation refinement."""
from __future__ import annotations

import math

import pytest
import torch

from tripose.geometry.quaternion import quaternion_angle
from tripose.retrieval.index import Index
from tripose.retrieval.match import average_quaternions, match


def _axis_angle(axis, deg):
    axis = torch.as_tensor(axis, dtype=torch.float64)
    axis = axis / axis.norm()
    h = math.radians(deg) / 2
    return torch.cat([torch.tensor([math.cos(h)], dtype=torch.float64), math.sin(h) * axis])


@pytest.mark.parametrize("kind", ["ivf", "hnsw"])
def test_approximate_indexes_recall_flat_on_clustered_data(kind):
    g = torch.Generator().manual_seed(0)
    centres = torch.randn(50, 32, generator=g) * 4
    db = centres.repeat_interleave(200, 0) + torch.randn(10_000, 32, generator=g)
    q = db[torch.randperm(10_000, generator=g)[:500]] + 0.05 * torch.randn(500, 32, generator=g)
    exact = Index(db, kind="flat").search(q, 1)[1][:, 0]
    approx = Index(db, kind=kind).search(q, 1)[1][:, 0]
    recall = (approx == exact).float().mean().item()
    assert recall >= 0.95, recall


def test_index_kind_errors_name_the_option():
    with pytest.raises(ValueError, match="kind"):
        Index(torch.zeros(3, 4), kind="lsh")
    with pytest.raises(ValueError, match="faiss"):
        Index(torch.zeros(3, 4), backend="torch", kind="ivf")
    with pytest.raises(ValueError, match="k must be"):
        Index(torch.zeros(3, 4)).search(torch.zeros(1, 4), k=0)


def test_average_quaternions_is_sign_free_and_weighted():
    a, b = _axis_angle([0, 0, 1], 0), _axis_angle([0, 0, 1], 20)
    q = torch.stack([a, -b])[None]  # -b is the same rotation as b
    mean = average_quaternions(q, torch.tensor([[1.0, 1.0]]))[0]
    assert math.degrees(float(quaternion_angle(mean, _axis_angle([0, 0, 1], 10)))) < 1e-6
    biased = average_quaternions(q, torch.tensor([[3.0, 1.0]]))[0]
    assert 0 < math.degrees(float(quaternion_angle(biased, a))) < 10


def test_refined_rotation_beats_the_template_grid():
    """Templates on a 5-degree grid of rotations about z; descriptors = the rotation itself.

    A query between grid poses gets the grid's error with 1-NN and a smaller one refined.
    """
    grid = torch.stack([_axis_angle([0, 0, 1], a) for a in range(0, 360, 5)]).float()
    db_obj = torch.zeros(len(grid), dtype=torch.long)
    feats = lambda q: torch.stack([q[:, 0] * q[:, 0] - q[:, 3] * q[:, 3], 2 * q[:, 0] * q[:, 3]], 1)  # (cos a, sin a)  # noqa: E731
    queries = torch.stack([_axis_angle([0, 0, 1], a) for a in (12.0, 101.5, 233.0)]).float()
    idx = Index(feats(grid), backend="torch")
    one = match(idx, db_obj, grid, feats(queries), k=1)
    ref = match(idx, db_obj, grid, feats(queries), k=4, refine=True)
    err1 = torch.rad2deg(quaternion_angle(one.q, queries))
    errr = torch.rad2deg(quaternion_angle(ref.q, queries))
    assert (err1 >= 1.0).all() and (errr < err1 / 2).all(), (err1, errr)
    assert ref.neighbours.shape == (3, 4) and torch.equal(ref.obj, one.obj)


def test_refinement_ignores_other_objects_and_far_poses():
    # Top-k: the top-1 (object 0, 0 deg), object 1 at 10 deg, object 0 at 170 deg (a symmetric twin).
    db_q = torch.stack([_axis_angle([0, 0, 1], 0), _axis_angle([0, 0, 1], 10), _axis_angle([0, 0, 1], 170)]).float()
    db_obj = torch.tensor([0, 1, 0])
    feats = torch.tensor([[0.0], [0.1], [0.2]])
    m = match(Index(feats, backend="torch"), db_obj, db_q, torch.tensor([[0.01]]), k=3, refine=True)
    assert m.obj.item() == 0
    assert math.degrees(float(quaternion_angle(m.q[0], db_q[0]))) < 1e-4


def test_vote_takes_the_object_the_top_k_favour():
    """The nearest template shows object 0, the next three object 1: 1-NN answers 0, the vote 1,
    with the pose and distance of object 1's nearest template; a clear top-1 keeps its object."""
    db_q = torch.stack([_axis_angle([0, 0, 1], a) for a in (0, 30, 35, 40, 90)]).float()
    db_obj = torch.tensor([0, 1, 1, 1, 0])
    feats = torch.tensor([[0.0], [0.11], [0.12], [0.13], [5.0]])
    idx = Index(feats, backend="torch")
    query = torch.tensor([[0.05]])
    one = match(idx, db_obj, db_q, query, k=4)
    voted = match(idx, db_obj, db_q, query, k=4, vote=True)
    assert one.obj.item() == 0 and one.best.item() == 0
    assert voted.obj.item() == 1 and voted.best.item() == 1
    assert torch.equal(voted.q[0], db_q[1]) and math.isclose(float(voted.distance[0]), 0.06**2, rel_tol=1e-4)
    # Refined within the voted object: between its three templates' poses, 30..40 degrees.
    ref = match(idx, db_obj, db_q, query, k=4, refine=True, vote=True)
    angle = math.degrees(float(quaternion_angle(ref.q[0], db_q[0])))
    assert ref.obj.item() == 1 and 30 <= angle <= 40
    clear = match(idx, db_obj, db_q, torch.tensor([[0.0]]), k=4, vote=True)  # an exact hit outweighs the rest
    assert clear.obj.item() == 0


def test_vote_needs_neighbours():
    from tests.conftest import compose
    from tripose.run.config import ConfigError, validate

    with pytest.raises(ConfigError, match="retrieval.vote .* needs retrieval.k >= 2"):
        validate(compose(["retrieval.vote=true"]))


def test_merge_rolled_keeps_each_querys_most_confident_variant_and_rolls_it_back():
    import math

    from tripose.geometry.quaternion import quaternion_angle, rotate_pose
    from tripose.retrieval.match import Matches, merge_rolled

    def about_z(deg: float) -> list[float]:
        return [math.cos(math.radians(deg) / 2), 0.0, 0.0, math.sin(math.radians(deg) / 2)]

    q = torch.tensor([about_z(10), about_z(20), about_z(30)])
    plain = Matches(obj=torch.tensor([0, 1, 2]), q=q, distance=torch.tensor([1.0, 0.2, 0.5]),
                    neighbours=torch.tensor([[0], [1], [2]]), distances=torch.tensor([[1.0], [0.2], [0.5]]))
    a = math.radians(7.5)
    # The rolled queries match a template at their rolled pose (Rz(a) R), more confidently for 0 and 2.
    rq = rotate_pose(torch.tensor([about_z(12), about_z(25), about_z(28)]), torch.full((3,), a))
    rolled = Matches(obj=torch.tensor([5, 6, 2]), q=rq, distance=torch.tensor([0.4, 0.3, 0.1]),
                     neighbours=torch.tensor([[7], [8], [9]]), distances=torch.tensor([[0.4], [0.3], [0.1]]))
    m = merge_rolled(plain, [(a, rolled)])
    assert m.obj.tolist() == [5, 1, 2] and m.best.tolist() == [7, 1, 9]
    torch.testing.assert_close(m.distance, torch.tensor([0.4, 0.2, 0.1]))
    # Rolled back: the winners' rotations are the poses their templates showed before the roll.
    want = torch.tensor([about_z(12), about_z(20), about_z(28)])
    assert float(quaternion_angle(m.q, want).max()) < 1e-5
    assert torch.equal(merge_rolled(plain, []).q, plain.q)


def test_inplane_tta_config_is_checked():
    from tests.conftest import compose
    from tripose.run.builders import retrieval_settings
    from tripose.run.config import ConfigError, validate

    assert retrieval_settings(compose(["retrieval.inplane_tta=[-7.5,7.5]"])).inplane_tta == (-7.5, 7.5)
    for bad in ("[0]", "[200]", "[x]"):
        with pytest.raises(ConfigError, match="retrieval.inplane_tta"):
            validate(compose([f"retrieval.inplane_tta={bad}"]))
