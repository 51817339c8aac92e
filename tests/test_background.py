"""Background noises: kornia augmentations that fill outside the mask, seeded and replayable."""
from __future__ import annotations

import pytest
import torch
from kornia.augmentation import AugmentationBase2D

from tripose.augment.noises import (
    FractalNoise,
    SmoothColour,
    WhiteNoise,
    gradient_noise,
)
from tripose.augment.packed import NoBackground, pack, unpack
from tripose.augment.shapes import Shapes

NOISES = [WhiteNoise, FractalNoise, Shapes, SmoothColour]


def _batch(b: int = 6, s: int = 32) -> torch.Tensor:
    rgb = torch.full((b, 3, s, s), 0.25)
    depth = torch.ones(b, 1, s, s)
    mask = torch.zeros(b, 1, s, s, dtype=torch.bool)
    mask[..., 10:22, 10:22] = True
    depth[mask] = 0.5
    return pack(rgb, depth, mask)


@pytest.mark.parametrize("cls", NOISES)
def test_fills_only_outside_the_mask(cls):
    x = _batch()
    rgb, depth, mask = unpack(cls(seed=1)(x))
    assert isinstance(cls(), AugmentationBase2D)
    assert torch.all(rgb[mask.expand_as(rgb)] == 0.25) and torch.all(depth[mask] == 0.5)
    assert torch.equal(mask, unpack(x)[2])
    outside = rgb[~mask.expand_as(rgb)]
    assert outside.std() > 0.02  # something was painted
    assert 0 <= float(rgb.min()) and float(rgb.max()) <= 1 and 0 <= float(depth.min()) and float(depth.max()) <= 1


@pytest.mark.parametrize("cls", NOISES)
def test_seeded_and_replayable(cls):
    x = _batch()
    a, b = cls(seed=3), cls(seed=3)
    out_a, out_b = a(x), b(x)
    assert torch.equal(out_a, out_b)  # same seed, same batch
    assert not torch.equal(a(x), out_a)  # the next batch differs
    last = a(x)
    assert torch.equal(a(x, params=a._params), last)  # a replay gives the original draw back
    assert not torch.equal(a(x), last)  # and leaves the stream going on
    assert not torch.equal(cls(seed=4)(x), out_a)


@pytest.mark.parametrize("cls", [*NOISES, NoBackground])
def test_fill_batch_equals_the_kornia_call(cls):
    """fill_batch skips the packing for noises drawn from their parameters alone: the same
    draws (generator in step with a kornia call) and the same planes."""
    x = _batch()
    rgb, depth, mask = unpack(x)
    a, b = cls(seed=5), cls(seed=5)
    for _ in range(2):  # twice: the generators stay in step
        got_rgb, got_depth = a.fill_batch(rgb, depth, mask)
        want = b(x)
        assert torch.equal(got_rgb, want[:, :3]) and torch.equal(got_depth, want[:, 3:4])
    if a._params:  # replaying fill_batch's parameters through kornia gives its planes again
        assert torch.equal(a(x, params=a._params)[:, :3], got_rgb)


def test_none_leaves_black_and_far():
    x = _batch()
    assert torch.equal(NoBackground()(x), x)


def test_white_noise_statistics():
    rgb, depth, mask = unpack(WhiteNoise(seed=0)(_batch(64)))
    v = rgb[~mask.expand_as(rgb)]
    assert float(v.mean()) == pytest.approx(0.5, abs=0.01)
    assert float(v.var()) == pytest.approx(1 / 12, abs=0.005)


def test_gradient_noise_is_smooth_and_centred():
    g = torch.Generator().manual_seed(0)
    n = gradient_noise((8, 1, 64, 64), 4, g)
    assert abs(float(n.mean())) < 0.1 and float(n.abs().max()) <= 1.01
    # neighbouring pixels are close (a smooth field), unlike white noise
    assert float((n[..., 1:] - n[..., :-1]).abs().mean()) < 0.2 * float(n.std())  # white noise: ~1.1


def test_fractal_config_errors():
    with pytest.raises(ValueError, match="noise.octaves"):
        FractalNoise(octaves=0)


def test_shapes_depth_near_object_and_foreground_clutter():
    x = _batch(32)
    _, depth, mask = unpack(Shapes(seed=0, depth_spread=0.4)(x))
    bg = depth[~mask]
    assert float(bg.min()) >= 0.5 - 0.2 - 1e-6  # never more than spread/2 in front of the object
    assert float((bg - 0.5).abs().median()) < 0.4
    occluding = Shapes(seed=0, p_foreground=1.0, foreground=2, max_size=0.5)
    rgb, depth, mask = unpack(occluding(x))
    inside = mask.expand_as(depth)
    changed = depth[inside] < 0.5
    assert changed.any()  # clutter in front of the object
    assert float(depth[inside][changed].max()) < 0.5


def test_gradient_noise_matches_the_per_pixel_definition():
    g = torch.Generator().manual_seed(2)
    n = gradient_noise((1, 1, 12, 12), 3, g)
    theta = torch.rand((1, 1, 4, 4), generator=torch.Generator().manual_seed(2)) * (2 * torch.pi)
    fade = lambda t: t * t * t * (t * (t * 6 - 15) + 10)  # noqa: E731
    for y in range(12):
        for x in range(12):
            ty, tx = (y + 0.5) * 3 / 12, (x + 0.5) * 3 / 12
            y0, x0 = min(int(ty), 2), min(int(tx), 2)
            fy, fx = ty - y0, tx - x0
            val = 0.0
            for dy in (0, 1):
                for dx in (0, 1):
                    a = theta[0, 0, y0 + dy, x0 + dx]
                    dot = torch.cos(a) * (fx - dx) + torch.sin(a) * (fy - dy)
                    wy = fade(torch.tensor(fy)) if dy else 1 - fade(torch.tensor(fy))
                    wx = fade(torch.tensor(fx)) if dx else 1 - fade(torch.tensor(fx))
                    val = val + wy * wx * dot
            assert float(n[0, 0, y, x]) == pytest.approx(float(val) * 2**0.5, abs=1e-5)


def test_simplex_noise_matches_the_per_pixel_definition():
    """2-D simplex noise, written out per pixel as Gustavson describes it: skew to the lattice,
    pick the triangle, sum the three corners' (0.5 - r^2)^4 (g . d), times 70."""
    import math

    from tripose.augment.noises import simplex_noise

    cells, size = 2.5, 10
    n = simplex_noise((1, 1, size, size), cells, torch.Generator().manual_seed(4))
    side = int(cells + math.ceil(2 * cells * (math.sqrt(3) - 1) / 2)) + 2
    theta = torch.rand((side * side, 1), generator=torch.Generator().manual_seed(4)) * (2 * math.pi)
    F2, G2 = (math.sqrt(3) - 1) / 2, (3 - math.sqrt(3)) / 6
    for py in range(size):
        for px in range(size):
            x, y = (px + 0.5) * cells / size, (py + 0.5) * cells / size
            i, j = math.floor(x + (x + y) * F2), math.floor(y + (x + y) * F2)
            x0, y0 = x - (i - (i + j) * G2), y - (j - (i + j) * G2)
            i1, j1 = (1, 0) if x0 > y0 else (0, 1)
            val = 0.0
            for k, (di, dj) in enumerate(((0, 0), (i1, j1), (1, 1))):
                dx, dy = x0 - di + k * G2, y0 - dj + k * G2
                a = float(theta[(i + di) * side + (j + dj), 0])
                val += max(0.0, 0.5 - dx * dx - dy * dy) ** 4 * (math.cos(a) * dx + math.sin(a) * dy)
            assert float(n[0, 0, py, px]) == pytest.approx(70 * val, abs=1e-5)


def test_fractal_on_either_basis_fills_the_unit_range_with_the_same_texture_scale():
    x = _batch(64, 64)
    for basis in ("perlin", "simplex"):
        f = FractalNoise(seed=0, basis=basis, gemm_dtype="float32")
        v = f.sample(64, 64)["values"].float()
        assert 0 <= float(v.min()) and float(v.max()) <= 1 + 1e-5
        grad = float((v[..., 1:] - v[..., :-1]).abs().mean())
        assert 0.010 < grad < 0.017, (basis, grad)  # measured 0.0133 (perlin), 0.0129 (simplex)
        out = f(x)
        assert torch.equal(f(x, params=f._params), out)  # replayable on either basis
    with pytest.raises(ValueError, match="noise.basis"):
        FractalNoise(basis="value")


def test_fractal_is_the_gain_weighted_sum_of_octaves():
    f = FractalNoise(base_cells=2, octaves=3, gain=0.5, min_span=1.0, seed=0, bank=0)  # every field fresh
    g = torch.Generator().manual_seed(0)
    want = sum(0.5**o * gradient_noise((2, 4, 32, 32), 2 * 2**o, g) for o in range(3))
    got = f.sample(2, 32)["values"]
    # min_span=1 stretches each plane to exactly [0, 1]: compare after the same min-max map.
    mn, mx = want.amin(dim=(2, 3), keepdim=True), want.amax(dim=(2, 3), keepdim=True)
    assert torch.allclose(got, (want - mn) / (mx - mn + 1e-6), atol=1e-4)


@pytest.mark.parametrize("bank", [0, 2])
def test_fractal_bfloat16_gemms_stay_within_two_8_bit_levels(bank):
    fp32 = FractalNoise(seed=2, bank=bank, gemm_dtype="float32").sample(16, 64)["values"]
    bf16 = FractalNoise(seed=2, bank=bank, gemm_dtype="bfloat16").sample(16, 64)["values"]
    assert bf16.dtype == torch.float32 and bf16.shape == fp32.shape
    err = (bf16 - fp32).abs()  # same draws, rounded products
    assert float(err.max()) < 2 / 255 and float(err.mean()) < 0.2 / 255
    assert float(bf16.min()) >= -1e-3 and float(bf16.max()) <= 1 + 1e-3
    with pytest.raises(ValueError, match="noise.gemm_dtype"):
        FractalNoise(gemm_dtype="float16")


def _unit(x: torch.Tensor) -> torch.Tensor:
    mn, mx = x.amin(dim=(-2, -1), keepdim=True), x.amax(dim=(-2, -1), keepdim=True)
    return (x - mn) / (mx - mn + 1e-6)


def test_fractal_bank_draws_flipped_reordered_restretched_fields_and_turns_over():
    f = FractalNoise(min_span=1.0, seed=0, bank=2, refresh=0.25)
    v = f.sample(8, 32)["values"]
    bank = _unit(f._fields.reshape(-1, 32, 32))  # 16 fields x 4 planes
    variants = torch.stack([t for b in bank for t in (b, b.flip(-1), b.flip(-2), b.flip(-1).flip(-2),
                                                        b.mT, b.flip(-1).mT, b.flip(-2).mT, b.flip(-1).flip(-2).mT)])
    for plane in _unit(v).reshape(-1, 32, 32):  # every background plane is a flip/transpose of a bank plane
        assert (variants - plane).abs().amax(dim=(1, 2)).min() < 1e-4
    before = f._fields.clone()
    f.sample(8, 32)
    changed = (f._fields != before).flatten(1).any(dim=1)
    assert int(changed.sum()) == 2  # refresh 0.25 of a batch of 8: two fields redrawn per call
    f.reset()
    assert f._fields is None
    # Reseeded and reset, a noise replays its draws (what an epoch's start does).
    f.generator.manual_seed(5)
    f.reset()
    a = f.sample(8, 32)["values"]
    f.generator.manual_seed(5)
    f.reset()
    assert torch.equal(a, f.sample(8, 32)["values"])
    with pytest.raises(ValueError, match="noise.bank"):
        FractalNoise(bank=-1)
