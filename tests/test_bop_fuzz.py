"""Property-based damage to a BOP root: every broken file fails with the project's own error
naming the file, never a bare KeyError, IndexError or TypeError, and nothing is written.

Hypothesis mutates one of the fixture's JSON files (a key dropped or a value replaced anywhere
in it, an entry replaced, the text truncated) or an image (truncated, emptied), then the dataset
is read the way training reads it: the objects, their meshes' centres, the real crops.
"""
from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from tripose.data.bop import BopObjects  # noqa: E402

from .bop_fixture import write_bop  # noqa: E402

JSONS = ("models/models_info.json", "test/000001/scene_gt.json", "test/000001/scene_gt_info.json",
         "test/000001/scene_camera.json", "test_targets_bop19.json")
IMAGES = ("test/000001/rgb/000000.png", "test/000001/depth/000001.png")
BAD_VALUES = [None, "x", "", [], {}, -1, 0, 1e12, math.nan, math.inf, True, [1, 2], [1, 2, 3, 4, 5], [[1]], {"a": 1}]
#: The project's errors (messages name the file); anything else is a bug.
OURS = (ValueError, FileNotFoundError)


@pytest.fixture(scope="module")
def pristine(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("bop")
    write_bop(root, num_objects=2, frames=4)
    gt = json.loads((root / "test/000001/scene_gt.json").read_text())
    targets = [{"scene_id": 1, "im_id": int(f), "obj_id": g["obj_id"], "inst_count": 1} for f in gt for g in gt[f]]
    (root / "test_targets_bop19.json").write_text(json.dumps(targets))
    return root


def _damage(obj, path: list, op: str, value):
    """Applies ``op`` at the node that ``path`` (child choices, modulo each node's size) leads to."""
    parent, key, node = None, None, obj
    for choice in path:
        if isinstance(node, dict) and node:
            k = sorted(node)[choice % len(node)]
        elif isinstance(node, list) and node:
            k = choice % len(node)
        else:
            break
        parent, key, node = node, k, node[k]
    if parent is None:
        return value  # the whole document replaced
    if op == "drop" and isinstance(parent, dict):
        del parent[key]
    elif op == "drop" and isinstance(parent, list):
        parent.pop(key)
    else:
        parent[key] = value
    return obj


@settings(max_examples=250, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(which=st.sampled_from(JSONS + IMAGES), path=st.lists(st.integers(0, 50), min_size=0, max_size=6),
       op=st.sampled_from(["drop", "replace"]), value=st.sampled_from(BAD_VALUES), cut=st.floats(0.0, 1.0),
       truncate=st.booleans())
def test_damaged_bop_roots_fail_with_our_errors(pristine, tmp_path_factory, which, path, op, value, cut, truncate):
    root = tmp_path_factory.mktemp("damaged")
    shutil.rmtree(root)
    shutil.copytree(pristine, root)
    target = root / which
    if which in IMAGES:
        data = target.read_bytes()
        target.write_bytes(data[: int(len(data) * cut * 0.9)])
    else:
        text = json.dumps(_damage(json.loads(target.read_text()), path, op, value))
        target.write_text(text[: max(1, int(len(text) * cut))] if truncate else text)
    before = sorted(p.relative_to(root) for p in root.rglob("*"))
    try:
        src = BopObjects(root, min_visib=0.5, targets="test_targets_bop19.json")
        for o in src.obj_ids:
            src.centre(o)
        src.real_samples(0.25, 32, "box")
    except OURS as e:
        message = str(e)
        assert target.name in message, message  # the damaged file, by name
    assert sorted(p.relative_to(root) for p in root.rglob("*")) == before  # nothing written
    shutil.rmtree(root)
