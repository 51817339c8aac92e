"""BOP default-detection files: read, checked, and every broken one named."""
from __future__ import annotations

import copy
import json
import math
import random

import pytest

from tripose.data.detections import Detection, read_detections

GOOD = [
    {"scene_id": 2, "image_id": 3, "category_id": 5, "bbox": [10, 20, 30.5, 40], "score": 0.9, "time": 0.1},
    {"scene_id": 2, "image_id": 3, "category_id": 1, "bbox": [100, 120, 30, 40], "score": 0.4},
    {"scene_id": 2, "image_id": 7, "category_id": 1, "bbox": [1, 2, 3, 4], "score": 1},
]


def write(tmp_path, entries, name="dets.json"):
    path = tmp_path / name
    path.write_text(entries if isinstance(entries, str) else json.dumps(entries))
    return path


def test_detections_grouped_by_frame(tmp_path):
    dets = read_detections(write(tmp_path, GOOD), obj_ids=[1, 5], frames={(2, 3), (2, 7)})
    assert sorted(dets) == [(2, 3), (2, 7)]
    assert dets[(2, 3)][0] == Detection(2, 3, 5, (10.0, 20.0, 30.5, 40.0), 0.9, 0)
    assert [d.entry for ds in dets.values() for d in ds] == list(range(len(GOOD)))
    assert [d.obj_id for d in dets[(2, 3)]] == [5, 1] and dets[(2, 7)][0].score == 1.0


@pytest.mark.parametrize("mutate, message", [
    (lambda d: d[0].pop("bbox"), r"entry 0: lacks bbox"),
    (lambda d: d[1].update(score="high"), r"entry 1: score must be a finite number"),
    (lambda d: d[1].update(score=math.nan), r"entry 1: score must be a finite number"),
    (lambda d: d[0].update(bbox=[1, 2, 3]), r"entry 0: bbox must be \[x, y, w, h\]"),
    (lambda d: d[0].update(bbox=[1, 2, -3, 4]), r"entry 0: bbox .* has no area"),
    (lambda d: d[2].update(image_id="7"), r"entry 2: image_id must be an integer"),
    (lambda d: d[2].update(category_id=17), r"entry 2: category_id 17 is not an object of this dataset .*another dataset"),
    (lambda d: d[2].update(image_id=9999), r"entry 2: scene 2 image 9999 is not a frame of the data"),
])
def test_bad_detections_name_the_file_and_entry(tmp_path, mutate, message):
    entries = copy.deepcopy(GOOD)
    mutate(entries)
    path = write(tmp_path, entries)
    with pytest.raises(ValueError, match=message) as e:
        read_detections(path, obj_ids=[1, 5], frames={(2, 3), (2, 7)})
    assert str(path) in str(e.value)


def test_bad_detection_files(tmp_path):
    with pytest.raises(FileNotFoundError, match="detections file not found"):
        read_detections(tmp_path / "none.json")
    with pytest.raises(ValueError, match="not a JSON file of detections"):
        read_detections(write(tmp_path, json.dumps(GOOD)[:-20]))  # truncated
    with pytest.raises(ValueError, match="must hold a JSON list of detections"):
        read_detections(write(tmp_path, {"detections": GOOD}))


def _mutations(rng: random.Random):
    """Random damage to one entry: a key dropped, a value of the wrong type, length or sign."""
    bad_values = [None, "x", [], {}, -1, 0, math.nan, math.inf, True, [1, 2], [1, 2, 3, 4, 5], [0, 0, -1, 5], 1e308, 3.5]
    entries = copy.deepcopy(GOOD)
    e = rng.choice(entries)
    key = rng.choice(sorted(e))
    if rng.random() < 0.3:
        e.pop(key)
    else:
        e[key] = rng.choice(bad_values)
    if rng.random() < 0.2:
        entries[rng.randrange(len(entries))] = rng.choice(bad_values)
    text = json.dumps(entries)
    if rng.random() < 0.1:
        text = text[: rng.randrange(len(text))]
    return text


def test_randomly_damaged_files_fail_with_our_error_or_read(tmp_path):
    """300 seeded random damages: each either reads (a harmless change, e.g. of ``time``) or
    fails with a ValueError naming the file, never a bare KeyError, TypeError or IndexError."""
    rng = random.Random(0)
    failed = 0
    for i in range(300):
        path = write(tmp_path, _mutations(rng), f"d{i}.json")
        try:
            read_detections(path, obj_ids=[1, 5], frames={(2, 3), (2, 7)})
        except ValueError as e:
            assert str(path) in str(e)
            failed += 1
    assert failed > 200  # most damages are caught (the rest change only ``time`` or keep a valid value)


def test_detections_need_export_bop(tmp_path):
    from tripose.evaluate import evaluate

    with pytest.raises(ValueError, match="detections=<file> gives the boxes of export=bop: add export=bop"):
        evaluate(None, tmp_path / "x.ckpt", tmp_path, export=None, detections=str(write(tmp_path, GOOD)))


def test_bigbird_without_h5py_says_which_extra(tmp_path, monkeypatch):
    import sys

    from tripose.data.bigbird import _h5

    monkeypatch.setitem(sys.modules, "h5py", None)  # as if not installed
    with pytest.raises(ImportError, match=r"needs h5py: pip install 'tripose\[bigbird\]'"):
        _h5(tmp_path / "x.h5", "depth")
