from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from tripose.metrics.pose import retrieval_metrics
from tripose.models.descriptor import DescriptorNet
from tripose.retrieval.index import HAVE_FAISS, Index


@pytest.mark.parametrize("c,d,s", [(4, 32, 64), (3, 3, 64), (1, 16, 32)])
def test_descriptor_shapes(c, d, s):
    net = DescriptorNet(c, d, s)
    assert net(torch.randn(5, c, s, s)).shape == (5, d)


def test_descriptor_architecture_is_wohlhart():
    net = DescriptorNet(4, 32, 64)
    convs = [m for m in net.modules() if isinstance(m, torch.nn.Conv2d)]
    fcs = [m for m in net.modules() if isinstance(m, torch.nn.Linear)]
    assert [(m.out_channels, m.kernel_size) for m in convs] == [(16, (8, 8)), (7, (5, 5))]
    assert [(m.in_features, m.out_features) for m in fcs] == [(7 * 12 * 12, 256), (256, 32)]


def test_descriptor_errors():
    with pytest.raises(ValueError, match="descriptor_dim"):
        DescriptorNet(4, 0, 64)
    with pytest.raises(ValueError, match="patch.size"):
        DescriptorNet(4, 32, 16)
    with pytest.raises(ValueError, match="expects"):
        DescriptorNet(4, 32, 64)(torch.randn(2, 3, 64, 64))


def test_descriptor_gradients_flow():
    net = DescriptorNet(4, 8, 32)
    net(torch.randn(3, 4, 32, 32)).pow(2).sum().backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in net.parameters())


@pytest.mark.parametrize("backend", ["torch", "faiss"])
def test_index_exact_neighbours(backend):
    g = torch.Generator().manual_seed(0)
    db = torch.randn(300, 16, generator=g)
    q = db[[5, 17, 200]] + 1e-3
    d, i = Index(db, backend).search(q, k=3)
    assert i[:, 0].tolist() == [5, 17, 200]
    brute = torch.cdist(q, db).pow(2)
    torch.testing.assert_close(d, brute.topk(3, largest=False).values, atol=1e-4, rtol=1e-4)


def test_faiss_is_installed():
    # faiss-cpu is a hard dependency (pyproject.toml): an install without it is broken, not skipped.
    assert HAVE_FAISS, "faiss is not importable: pip install faiss-cpu (a tripose dependency)"


def test_index_backends_agree():
    g = torch.Generator().manual_seed(1)
    db, q = torch.randn(1000, 32, generator=g), torch.randn(50, 32, generator=g)
    assert torch.equal(Index(db, "faiss").search(q, 5)[1], Index(db, "torch").search(q, 5)[1])


@pytest.mark.parametrize("k", [1, 4])
def test_blocked_brute_force_equals_the_full_distance_matrix(k):
    """The torch search runs by blocks of queries x templates and merges running top-k lists."""
    from tripose.retrieval.index import _brute_force

    g = torch.Generator().manual_seed(0)
    db, q = torch.randn(53, 8, generator=g), torch.randn(17, 8, generator=g)
    full = torch.cdist(q, db) ** 2
    want_d, want_j = torch.topk(full, k, dim=1, largest=False)
    d, j = _brute_force(q, db, k, rows=5, cols=7)  # uneven last blocks on both axes
    assert torch.equal(j, want_j) and torch.allclose(d, want_d, atol=1e-4)


def test_index_errors():
    with pytest.raises(ValueError):
        Index(torch.zeros(0, 4))
    with pytest.raises(ValueError):
        Index(torch.zeros(3, 4)).search(torch.zeros(2, 5))


def _q_about_z(deg):
    a = math.radians(deg) / 2
    return [math.cos(a), 0.0, 0.0, math.sin(a)]


def test_retrieval_metrics_hand_computed():
    gt_obj = torch.tensor([0, 0, 0, 1, 1])
    pred_obj = torch.tensor([0, 0, 1, 1, 1])  # one misclassified
    gt_q = torch.tensor([_q_about_z(0)] * 5)
    pred_q = torch.tensor([_q_about_z(5), _q_about_z(15), _q_about_z(0), _q_about_z(30), _q_about_z(50)])
    m = retrieval_metrics(pred_obj, pred_q, gt_obj, gt_q, names=["a", "b"], prefix="test")
    assert m["test/classification"] == pytest.approx(4 / 5)
    # errors of the 4 correct ones: 5, 15, 30, 50
    assert m["test/acc_10"] == pytest.approx(1 / 4)
    assert m["test/acc_20"] == pytest.approx(2 / 4)
    assert m["test/acc_40"] == pytest.approx(3 / 4)
    assert m["test/acc_20_all"] == pytest.approx(2 / 5)
    assert m["test/mean_angle_err"] == pytest.approx(25.0, abs=1e-4)
    assert m["test/n"] == 5
    assert m["test/obj_a/classification"] == pytest.approx(2 / 3)
    assert m["test/obj_b/acc_40"] == pytest.approx(1 / 2)


def test_retrieval_metrics_nothing_correct():
    m = retrieval_metrics(torch.tensor([1]), torch.tensor([_q_about_z(0)]), torch.tensor([0]), torch.tensor([_q_about_z(0)]))
    assert m["test/classification"] == 0 and m["test/acc_20"] == 0 and math.isnan(m["test/mean_angle_err"])


def test_symmetric_angle_error_takes_the_nearest_equivalent():
    import math

    import torch

    from tripose.geometry.quaternion import matrix_to_quaternion
    from tripose.metrics.pose import retrieval_metrics

    # Object 0 is symmetric under a half turn about its z axis; object 1 is not.
    half_turn = torch.from_numpy(matrix_to_quaternion(np.diag([-1.0, -1.0, 1.0]))).float()
    sym = [torch.stack([torch.tensor([1.0, 0, 0, 0]), half_turn]), torch.tensor([[1.0, 0, 0, 0]])]
    gt_q = torch.tensor([[1.0, 0, 0, 0]] * 3)
    c, s = math.cos(math.radians(175) / 2), math.sin(math.radians(175) / 2)
    pred_q = torch.tensor([[c, 0, 0, s], [c, 0, 0, s], [1.0, 0, 0, 0]])  # 175 deg about z, twice; exact once
    gt_obj = torch.tensor([0, 1, 0])
    m = retrieval_metrics(gt_obj, pred_q, gt_obj, gt_q, ["a", "b"], "t", symmetries=sym)
    assert m["t/acc_10"] == pytest.approx(1 / 3) and m["t/acc_10_sym"] == pytest.approx(2 / 3)
    assert m["t/obj_a/mean_angle_err_sym"] == pytest.approx(2.5, abs=1e-4)  # 5 deg and 0 deg
    assert m["t/obj_b/mean_angle_err_sym"] == pytest.approx(175, abs=1e-4)  # not symmetric: unchanged
    assert "t/acc_10_sym" not in retrieval_metrics(gt_obj, pred_q, gt_obj, gt_q, ["a", "b"], "t")


def test_wide_model_shapes_and_bad_sizes():
    from tripose.models.convnet import ConvNet

    net = ConvNet(in_channels=4, descriptor_dim=16, patch_size=64).eval()
    assert net(torch.randn(5, 4, 64, 64)).shape == (5, 16)
    with pytest.raises(ValueError, match="patch.size=60 must be a positive multiple of 16"):
        ConvNet(patch_size=60)
    with pytest.raises(ValueError, match=r"ConvNet expects \(B, 4, 64, 64\)"):
        net(torch.randn(2, 3, 64, 64))


def test_wide_model_pools_before_its_relu_with_the_same_training():
    """ConvNet pools before each ReLU (the cheaper order); a copy in the textbook order (ReLU,
    then pool) trains to bit-identical weights, ties in constant regions included."""
    import copy

    from tripose.models.convnet import ConvNet

    torch.manual_seed(0)
    net = ConvNet(in_channels=3, descriptor_dim=8, patch_size=32, widths=(8, 16))
    assert [type(m).__name__ for m in net.features][:4] == ["Conv2d", "BatchNorm2d", "MaxPool2d", "ReLU"]
    ref = copy.deepcopy(net)
    layers = list(ref.features)
    ref.features = torch.nn.Sequential(*[layers[i + j] for i in range(0, len(layers), 4) for j in (0, 1, 3, 2)])
    x = torch.rand(24, 3, 32, 32)
    x[:8, :, :12] = 0.5  # flat patches: equal values in the pooling windows
    for model in (net, ref):
        opt = torch.optim.Adam(model.parameters(), 1e-2)
        for _ in range(3):
            opt.zero_grad()
            model(x).pow(2).sum().backward()
            opt.step()
    for (k, a), b in zip(net.state_dict().items(), ref.state_dict().values()):
        assert torch.equal(a, b), k


@pytest.mark.parametrize("pool", ["flatten", "global"])
def test_residual_model_shapes_identity_start_and_learning(pool):
    """model=resnet: (B, C, S, S) -> (B, D) at 64 and 96 pixels; each block starts as the
    identity of its skip path (its last BN at zero); a few Adam steps separate two patch classes."""
    from tripose.models.resnet import ResidualBlock, ResNet

    for size in (64, 96):
        net = ResNet(in_channels=3, descriptor_dim=8, patch_size=size, pool=pool).eval()
        assert net(torch.randn(4, 3, size, size)).shape == (4, 8)
    block = ResidualBlock(8, 8).eval()
    x = torch.randn(2, 8, 6, 6)
    assert torch.equal(block(x), torch.relu(x))
    with pytest.raises(ValueError, match="patch.size=72 must be a positive multiple of 16"):
        ResNet(patch_size=72)
    with pytest.raises(ValueError, match="model.pool: unknown 'max'"):
        ResNet(pool="max")
    with pytest.raises(ValueError, match=r"ResNet expects \(B, 3, 64, 64\)"):
        ResNet()(torch.randn(2, 4, 64, 64))
    torch.manual_seed(0)
    net = ResNet(in_channels=1, descriptor_dim=2, patch_size=32, widths=(8, 16), pool=pool)
    x = torch.randn(32, 1, 32, 32)
    x[16:, :, :16] += 2.0  # class 1: a bright upper half
    target = torch.tensor([[1.0, 0.0]] * 16 + [[0.0, 1.0]] * 16)
    opt = torch.optim.Adam(net.parameters(), lr=1e-2)
    losses = []
    for _ in range(30):
        loss = torch.nn.functional.mse_loss(net(x), target)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss))
    assert losses[-1] < 0.2 * losses[0]
