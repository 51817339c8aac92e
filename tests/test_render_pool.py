"""Parallel rendering: spawned workers, each with its own OpenGL context, give the single-process sets."""
from __future__ import annotations

import numpy as np
import pytest

from tripose.data.samples import EvalSpec, PatchSpec, ViewSpec
from tripose.data.sets import build_sets
from tripose.data.toy import ToyObjects
from tripose.render.lighting import LightSpec
from tripose.render.pool import render_in_workers


@pytest.mark.parametrize("crop, lit", [("centre", False), ("box", True)])
def test_two_workers_render_the_same_sets_as_one_process(tmp_path, crop, lit):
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
