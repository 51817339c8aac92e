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


def test_workers_leave_the_parent_main_module_alone(tmp_path):
    """Under ``python -m <entry point>`` the render workers do not import the entry point again
    (its imports are seconds of each pool's start-up); the parent's ``__main__`` keeps its spec."""
    import os
    import subprocess
    import sys

    marks = tmp_path / "imports.txt"
    (tmp_path / "entry.py").write_text(f'''
import os
with open({str(marks)!r}, "a") as f:  # one line per process that imports this module
    f.write(str(os.getpid()) + "\\n")
if __name__ == "__main__":
    from functools import partial
    import sys
    import numpy as np, trimesh
    from tripose.data.samples import PatchSpec
    from tripose.data.sets import render_views
    from tripose.render.pool import render_in_workers
    spec = sys.modules["__main__"].__spec__
    out = list(render_in_workers([trimesh.creation.box(extents=(0.1, 0.1, 0.1))], [np.eye(3)[None].repeat(4, 0)],
                                 [np.full(4, 0.6)], 64, partial(render_views, patch=PatchSpec(size=32)), 2))
    assert out[0]["rgb"].shape == (4, 3, 32, 32) and out[0]["mask"].any()
    assert sys.modules["__main__"].__spec__ is spec and spec.name == "entry"
''')
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), *sys.path])}
    done = subprocess.run([sys.executable, "-m", "entry"], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300,
                          check=False)
    assert done.returncode == 0, done.stderr[-2000:]
    assert len(marks.read_text().split()) == 1  # the parent alone; each worker would add its own line
