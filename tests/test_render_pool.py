"""Parallel rendering: spawned workers, each with its own OpenGL context, give the single-process sets."""
from __future__ import annotations

import numpy as np
import pytest

from tripose.data.samples import EvalSpec, PatchSpec, ViewSpec
from tripose.data.sets import build_sets
from tripose.data.toy import ToyObjects
from tripose.render import pool
from tripose.render.lighting import LightSpec
from tripose.render.pool import render_in_workers


@pytest.mark.parametrize("crop, lit", [("centre", False), ("box", True)])
def test_two_workers_render_the_same_sets_as_one_process(tmp_path, monkeypatch, crop, lit):
    monkeypatch.setattr(pool, "POOL_MIN_VIEWS", 0)  # these sets are far smaller than a pool repays
    objects = ToyObjects(2, seed=0)
    args = dict(meshes=objects.meshes(), objects_key=objects.key(), views=ViewSpec(db_level=1, train_level=1),
                patch=PatchSpec(size=32, crop=crop), val=EvalSpec(per_object=30, seed=5),
                test=EvalSpec(per_object=4, seed=6), names=("db", "val"),
                lighting=LightSpec(sets=("db",)) if lit else None)
    one, _ = build_sets(**args, cache_dir=str(tmp_path / "one"), workers=1)
    two, hits = build_sets(**args, cache_dir=str(tmp_path / "two"), workers=2)
    assert not any(hits.values())
    assert len(one["db"]) == 2 * 25 * 7 > 2 * 48  # several chunks per object, so order matters
    for name in ("db", "val"):
        for field in ("rgb", "depth", "mask", "obj", "q", "centre", "focal"):
            a, b = getattr(one[name], field).numpy(), getattr(two[name], field).numpy()
            assert np.array_equal(a, b), (name, field)  # byte for byte
    # Same sets, same cache key: a run with another worker count reuses the cache.
    _, hits = build_sets(**args, cache_dir=str(tmp_path / "one"), workers=2)
    assert all(hits.values())


def test_pool_needs_two_workers():
    with pytest.raises(ValueError, match="needs >= 2 workers"):
        render_in_workers([], [], [], 64, print, workers=1)


def test_sets_too_small_for_a_pool_render_in_this_process(tmp_path, monkeypatch):
    def no_pool(*a, **k):
        raise AssertionError("a pool was started for a small set")

    monkeypatch.setattr(pool, "render_in_workers", no_pool)
    objects = ToyObjects(1, seed=0)
    sets, hits = build_sets(objects.meshes(), objects.key(), ViewSpec(db_level=1, train_level=1), PatchSpec(size=32),
                            EvalSpec(per_object=8, seed=5), EvalSpec(per_object=4, seed=6), str(tmp_path),
                            names=("db", "val"), workers=2)
    assert len(sets["db"]) == 25 * 7 < pool.POOL_MIN_VIEWS and not any(hits.values())
    assert pool.pool_pays(pool.POOL_MIN_VIEWS, 2) and not pool.pool_pays(pool.POOL_MIN_VIEWS, 1)
