from __future__ import annotations

import math

import pytest
import torch

from tripose.losses.triplet import (
    DynamicMargin,
    StaticMargin,
    TripletPairLoss,
    triplet_loss,
)


def _naive(fa, fp, fk, qa, qk, oa, ok, kind, margin, scale, pair_weight):
    """Loop over the listed triplets, straight from the paper's formula."""
    total_t, total_p = 0.0, 0.0
    for i in range(len(fa)):
        d_ij = sum((fa[i, c] - fp[i, c]) ** 2 for c in range(fa.shape[1]))
        d_ik = sum((fa[i, c] - fk[i, c]) ** 2 for c in range(fa.shape[1]))
        if kind == "static":
            m = margin
        else:
            dot = abs(float((qa[i] * qk[i]).sum()))
            m = 2 * math.acos(min(dot, 1.0)) if oa[i] == ok[i] else margin
        m *= scale
        total_t += max(0.0, 1 - float(d_ik) / (float(d_ij) + m))
        total_p += float(d_ij)
    n = len(fa)
    return total_t / n + pair_weight * total_p / n


def _batch(n=16, d=8, seed=0):
    g = torch.Generator().manual_seed(seed)
    f = [torch.randn(n, d, generator=g, dtype=torch.float64) * 0.1 for _ in range(3)]
    q = [torch.nn.functional.normalize(torch.randn(n, 4, generator=g, dtype=torch.float64), dim=1) for _ in range(2)]
    oa = torch.randint(0, 3, (n,), generator=g)
    ok = torch.where(torch.rand(n, generator=g) < 0.5, oa, (oa + 1) % 3)
    return (*f, *q, oa, ok)


@pytest.mark.parametrize("kind,margin,scale,pw", [("static", 0.01, 1.0, 1.0), ("dynamic", 4.0, 0.01, 1.0), ("dynamic", 3.5, 0.1, 0.3)])
def test_loss_matches_naive_loop(kind, margin, scale, pw):
    b = _batch()
    loss = TripletPairLoss(kind, margin, scale, pw)
    got = loss(*b)["loss"].item()
    assert got == pytest.approx(_naive(*b, kind, margin, scale, pw), rel=1e-9)


def test_dynamic_margin_depends_on_pusher_not_puller():
    # Anchor and puller always share the object; the pusher's object decides the margin.
    qa = torch.tensor([[1.0, 0, 0, 0], [1.0, 0, 0, 0]])
    qk = torch.tensor([[math.cos(0.3), math.sin(0.3), 0, 0], [math.cos(0.3), math.sin(0.3), 0, 0]])
    oa = torch.tensor([2, 2])
    ok = torch.tensor([2, 5])  # same object, then another object
    m = DynamicMargin(4.0)(qa, qk, oa, ok)
    assert m[0].item() == pytest.approx(0.6, abs=1e-6)  # angle anchor-pusher
    assert m[1].item() == pytest.approx(4.0)  # constant n: a puller-based rule would give 0.6 here

    # And through the full loss: changing only the pusher's object changes the loss.
    f = torch.zeros(2, 4)
    fp = torch.full((2, 4), 0.01)
    fk = torch.full((2, 4), 0.05)
    loss = TripletPairLoss("dynamic", 4.0, 0.01, 0.0)
    same = loss(f, fp, fk, qa, qk, oa, torch.tensor([2, 2]))["triplet"]
    diff = loss(f, fp, fk, qa, qk, oa, torch.tensor([5, 5]))["triplet"]
    assert diff.item() > same.item()


def test_empty_batch_gives_zero_not_nan():
    z = torch.zeros(0, 8)
    q = torch.zeros(0, 4)
    o = torch.zeros(0, dtype=torch.long)
    out = TripletPairLoss("dynamic")(z, z, z, q, q, o, o)
    for v in out.values():
        assert not torch.isnan(v)
    assert out["loss"].item() == 0.0


def test_triplet_term_range_and_zero_when_satisfied():
    fa = torch.zeros(3, 2)
    fp = torch.tensor([[0.1, 0], [0.1, 0], [0.0, 0]])
    fk = torch.tensor([[1.0, 0], [0.0, 0], [0.0, 0]])
    t = triplet_loss(fa, fp, fk, torch.full((3,), 0.01))
    assert t[0].item() == 0.0  # pusher far: satisfied
    assert t[1].item() == pytest.approx(1.0)  # pusher on the anchor: maximal
    assert ((t >= 0) & (t <= 1)).all()


def test_margin_validation_names_key():
    with pytest.raises(ValueError, match="loss.margin"):
        DynamicMargin(3.0)
    with pytest.raises(ValueError, match="loss.margin"):
        StaticMargin(0.0)
    with pytest.raises(ValueError, match="loss.kind"):
        TripletPairLoss("cosine")


def test_dynamic_margin_uses_sign_free_angle():
    q = torch.nn.functional.normalize(torch.randn(5, 4), dim=1)
    m = DynamicMargin(4.0)(q, -q, torch.zeros(5, dtype=torch.long), torch.zeros(5, dtype=torch.long))
    assert m.abs().max().item() < 1e-3
    # Poses made by hand, about the z axis: the margin is the angle between them (90, 180 and 60
    # degrees here, whatever the quaternions' signs), and the constant for another object.
    def about_z(deg: float) -> list[float]:
        return [math.cos(math.radians(deg) / 2), 0.0, 0.0, math.sin(math.radians(deg) / 2)]

    qi = torch.tensor([about_z(0), about_z(0), about_z(30)])
    qk = torch.tensor([about_z(90), [-v for v in about_z(180)], about_z(-30)])
    same, other = torch.zeros(3, dtype=torch.long), torch.ones(3, dtype=torch.long)
    torch.testing.assert_close(DynamicMargin(4.0)(qi, qk, same, same), torch.tensor([math.pi / 2, math.pi, math.pi / 3]))
    torch.testing.assert_close(DynamicMargin(4.0)(qi, qk, same, other), torch.full((3,), 4.0))


def test_loss_backward_in_bfloat16_matches_float32():
    """Under the CPU trainer's bf16-mixed the descriptors come in bfloat16: the loss and its
    gradients stay finite and within bfloat16's rounding of the float32 ones."""
    g = torch.Generator().manual_seed(0)
    f = torch.randn(3, 16, 8, generator=g)
    q = torch.nn.functional.normalize(torch.randn(32, 4, generator=g), dim=1)
    obj = torch.randint(2, (32,), generator=g)
    grads, losses = {}, {}
    for dt in (torch.float32, torch.bfloat16):
        x = f.clone().to(dt).requires_grad_(True)
        out = TripletPairLoss("dynamic")(x[0], x[1], x[2], q[:16], q[16:], obj[:16], obj[16:])
        out["loss"].backward()
        grads[dt], losses[dt] = x.grad.float(), out["loss"].float()
    assert torch.isfinite(grads[torch.bfloat16]).all() and grads[torch.float32].abs().sum() > 0
    torch.testing.assert_close(losses[torch.bfloat16], losses[torch.float32], rtol=0.02, atol=0.02)
    torch.testing.assert_close(grads[torch.bfloat16], grads[torch.float32], rtol=0.05, atol=0.02)
