"""augment.color: the photometric jitter of training anchors."""
from __future__ import annotations

import pytest
import torch

from tripose.augment.photometric import Photometric


def test_gain_range_replay_and_bounds():
    x = torch.full((64, 3, 16, 16), 0.5)
    aug = Photometric(gain=(0.4, 0.6), channel_gain=0.0, contrast=0.0, saturation=0.0, p_blur=0.0, noise=0.0, seed=1)
    p = aug.sample(64, (16, 16))
    y = aug.apply(x, p)
    # Pure gain on a grey patch: every pixel is 0.5 * gain, inside the configured range.
    torch.testing.assert_close(y, 0.5 * p.gain.view(-1, 1, 1, 1).expand_as(y))
    assert 0.2 <= float(y.min()) and float(y.max()) <= 0.3
    torch.testing.assert_close(aug.apply(x, p), y)  # replayable
    full = Photometric(seed=0)
    z = full(torch.rand(32, 3, 16, 16))
    assert z.shape == (32, 3, 16, 16) and 0 <= float(z.min()) and float(z.max()) <= 1
    # Same seed, same draws; the generator is the augmentation's own.
    a, b = Photometric(seed=3).sample(8, (4, 4)), Photometric(seed=3).sample(8, (4, 4))
    assert all(torch.equal(u, v) for u, v in zip(a, b))


def test_replay_with_pixel_noise_and_blur_on_gives_the_original_draw():
    x = torch.rand(16, 3, 24, 24, generator=torch.Generator().manual_seed(5))
    aug = Photometric(p_blur=0.5, noise=0.05, seed=2)
    y = aug(x)
    p = aug.last_params
    assert float(p.pixel_noise.abs().max()) > 0.01 and bool((p.sigma > 0).any())  # noise and blur did something
    torch.testing.assert_close(aug.apply(x, p), y, rtol=0, atol=0)  # the original draw, bit for bit
    assert not torch.equal(aug(x), y)  # a new call draws anew


def test_blur_and_noise_change_texture_not_mean():
    g = torch.Generator().manual_seed(0)
    x = (torch.rand(16, 3, 32, 32, generator=g) > 0.5).float() * 0.5 + 0.25  # a checkerboard-like texture
    blur = Photometric(gain=(1, 1), channel_gain=0, contrast=0, saturation=0, p_blur=1.0, blur_sigma=(1.0, 1.0), noise=0, seed=0)
    y = blur(x)
    assert float(y.std()) < 0.6 * float(x.std())  # blurred
    assert abs(float(y.mean()) - float(x.mean())) < 0.01


@pytest.mark.parametrize("kwargs, key", [
    ({"gain": (0.0, 1.0)}, "augment.color.gain"), ({"gain": (1.2, 0.4)}, "augment.color.gain"),
    ({"contrast": 1.5}, "augment.color.contrast"), ({"p_blur": 2.0}, "augment.color.p_blur"),
    ({"noise": -1.0}, "augment.color.noise"), ({"object_gain": (0.0, 1.0)}, "augment.color.object_gain"),
    ({"object_gain": (1.0, 0.5)}, "augment.color.object_gain"),
])
def test_bad_values_name_the_key(kwargs, key):
    with pytest.raises(ValueError, match=key):
        Photometric(**kwargs)


def test_object_gain_scales_the_eligible_objects_alone():
    """augment.color.object_gain: object pixels of eligible patches times one gain each, within
    the range; their backgrounds and the other patches untouched; off, nothing is drawn."""
    x = torch.full((40, 3, 8, 8), 0.5)
    mask = torch.zeros(40, 1, 8, 8, dtype=torch.bool)
    mask[:, :, 2:6, 2:6] = True
    eligible = torch.arange(40) % 2 == 0
    aug = Photometric(object_gain=(0.4, 0.8), seed=0)
    y = aug.scale_objects(x, mask, eligible)
    inside = y[:, :, 2:6, 2:6].flatten(1)
    gains = inside[:, 0] / 0.5
    assert torch.allclose(inside, inside[:, :1].expand_as(inside))  # one gain per patch
    assert bool(((gains >= 0.4 - 1e-6) & (gains <= 0.8 + 1e-6))[eligible].all()) and float(gains[eligible].std()) > 0.05
    assert torch.equal(y[~eligible], x[~eligible])
    assert torch.equal(y.masked_select(~mask.expand_as(y)), x.masked_select(~mask.expand_as(x)))
    off = Photometric(seed=0)
    state = off.generator.get_state()
    assert off.scale_objects(x, mask, eligible) is x and torch.equal(off.generator.get_state(), state)
