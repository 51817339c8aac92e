"""Sampled lights (tripose.render.lighting): seeded and replayable, within their ranges, really
rendered, and part of the rendered sets' cache keys."""
from __future__ import annotations

import numpy as np
import pytest

from tripose.data.samples import EvalSpec, PatchSpec, ViewSpec
from tripose.data.sets import build_sets, grid_rotations, render_patches
from tripose.data.toy import ToyObjects
from tripose.render.lighting import LightSpec, sample_lights

from .conftest import compose

ROTS = grid_rotations(1, False, 45.0, 15.0)


def test_lights_are_seeded_replayable_and_in_range():
    spec = LightSpec(sets=("train",))
    a = sample_lights(ROTS, spec, np.random.default_rng(5))
    b = sample_lights(ROTS, spec, np.random.default_rng(5))
    c = sample_lights(ROTS, spec, np.random.default_rng(6))
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)
    assert a.shape == (len(ROTS), 7)
    np.testing.assert_allclose(np.linalg.norm(a[:, :3], axis=1), 1.0, atol=1e-12)
    for col, (lo, hi) in zip(range(3, 7), (spec.intensity, spec.ambient, spec.metallic, spec.roughness)):
        assert lo <= a[:, col].min() and a[:, col].max() <= hi


def test_light_directions_stay_within_their_tilts():
    many = np.repeat(ROTS, 50, axis=0)
    head = sample_lights(many, LightSpec(p_headlight=1.0, headlight_tilt=20.0), np.random.default_rng(0))
    tilt = np.degrees(np.arccos(np.clip(-head[:, 2], -1, 1)))  # from the camera's direction (0, 0, -1)
    assert tilt.max() <= 20.0 + 1e-9 and tilt.mean() > 5.0
    over = sample_lights(many, LightSpec(p_headlight=0.0, max_tilt=30.0), np.random.default_rng(0))
    up = many[:, :, 2]  # the object's +z in the camera frame
    tilt = np.degrees(np.arccos(np.clip((over[:, :3] * up).sum(1), -1, 1)))
    assert tilt.max() <= 30.0 + 1e-9 and tilt.mean() > 8.0


@pytest.mark.parametrize("key, value, match", [
    ("sets", ("test",), "lighting.sets: unknown set 'test'"),
    ("p_headlight", 1.5, r"lighting.p_headlight must be in \[0, 1\]"),
    ("max_tilt", 120.0, r"lighting.max_tilt must be in \[0, 90\]"),
    ("ambient", (0.6, 0.2), r"lighting.ambient must be \[low, high\]"),
])
def test_bad_light_specs_name_the_key(key, value, match):
    with pytest.raises(ValueError, match=match):
        LightSpec(**{key: value})


def test_sampled_lights_change_the_render_and_the_fixed_light_comes_back(renderer):
    meshes = ToyObjects(1, seed=0).meshes()
    Rs, ds = [ROTS[:8]], [np.full(8, 0.6)]
    lights = [sample_lights(Rs[0], LightSpec(), np.random.default_rng(0))]
    for crop in ("centre", "box"):
        spec = PatchSpec(32, 0.3, 2, crop=crop)
        from tripose.render.renderer import Renderer

        with Renderer(64, 64) as r:
            fixed = render_patches(r, meshes, Rs, ds, spec, "")
            lit = render_patches(r, meshes, Rs, ds, spec, "", lights=lights)
            again = render_patches(r, meshes, Rs, ds, spec, "")
        np.testing.assert_array_equal(fixed["rgb"], again["rgb"])  # sampled lights leave no state behind
        np.testing.assert_array_equal(fixed["mask"], lit["mask"])  # light changes shading, not geometry
        diff = np.abs(fixed["rgb"].astype(int) - lit["rgb"].astype(int))[fixed["mask"].repeat(3, 1)]
        assert diff.mean() > 5, (crop, diff.mean())


def test_lit_sets_are_cached_under_their_own_key(tmp_path):
    meshes = ToyObjects(1, seed=0).meshes()
    key = {"source": "toy-test", "n": 1}
    views, patch = ViewSpec(db_level=0, train_level=0, inplane=False), PatchSpec(32, 0.3, 2)
    ev = EvalSpec(per_object=2)
    lighting = LightSpec(sets=("train",), seed=3)
    kw = dict(names=("db", "train"), cache_dir=str(tmp_path))
    plain, hits = build_sets(meshes, key, views, patch, ev, ev, **kw)
    lit, hits_lit = build_sets(meshes, key, views, patch, ev, ev, lighting=lighting, **kw)
    assert hits_lit == {"db": True, "train": False}  # the templates keep the fixed light
    assert not np.array_equal(plain["train"].rgb.numpy(), lit["train"].rgb.numpy())
    again, hits_again = build_sets(meshes, key, views, patch, ev, ev, lighting=lighting, **kw)
    assert hits_again == {"db": True, "train": True}
    np.testing.assert_array_equal(again["train"].rgb.numpy(), lit["train"].rgb.numpy())
    other, hits_other = build_sets(meshes, key, views, patch, ev, ev, lighting=LightSpec(sets=("train",), seed=4), **kw)
    assert hits_other["train"] is False


def test_lighting_config_groups_compose():
    from tripose.run.builders import light_spec

    assert light_spec(compose([])) is None
    spec = light_spec(compose(["lighting=sampled", "seed=7"]))
    assert spec.sets == ("train",) and spec.seed == 7 and spec.intensity == (1.5, 4.5)
