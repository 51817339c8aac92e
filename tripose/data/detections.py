"""2D detections in BOP's default-detection format, the boxes a pose estimator starts from.

The file is a JSON list with one entry per detection::

    {"scene_id": 2, "image_id": 3, "category_id": 5, "bbox": [x, y, w, h], "score": 0.98, "time": 0.1}

(``bbox`` in pixels, COCO style; ``time`` optional). This is what the BOP challenge hands out as
its default detections (from CosyPose / GDRNPP detectors); ``export=bop detections=<file>``
estimates a pose for each of them.
"""
from __future__ import annotations

import json
import math
from collections.abc import Collection
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class Detection:
    """One detector box: the frame, the detector's object id, [x, y, w, h] pixels, its score, and
    its position in the file (``entry``, from 0: what an error about it names)."""

    scene_id: int
    im_id: int
    obj_id: int
    bbox: tuple[float, float, float, float]
    score: float
    entry: int = -1


def _number(v, where: str, key: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ValueError(f"{where}: {key} must be a finite number, got {v!r}")
    return float(v)


def read_detections(
    path: str | Path, obj_ids: Collection[int] | None = None, frames: Collection[tuple[int, int]] | None = None,
) -> dict[tuple[int, int], list[Detection]]:
    """Reads and checks a detections file.

    Args:
        path: the JSON file.
        obj_ids: the dataset's object ids; a ``category_id`` outside them is refused (a file of
            another dataset). None: any.
        frames: the (scene, image) ids the data has; a detection elsewhere is refused. None: any.

    Returns:
        The detections per (scene_id, image_id), in file order.

    Raises:
        ValueError: naming the file and the entry: not a list, a missing key, a wrong type, a box
            of no area, an unknown object or frame.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"detections file not found: {path}")
    try:
        entries = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ValueError(f"{path}: not a JSON file of detections ({e})") from None
    if not isinstance(entries, list):
        raise ValueError(f"{path}: must hold a JSON list of detections (BOP's default-detection format), "
                         f"got {type(entries).__name__}")
    out: dict[tuple[int, int], list[Detection]] = {}
    for i, e in enumerate(entries):
        where = f"{path}: entry {i}"
        if not isinstance(e, dict):
            raise ValueError(f"{where}: a detection is an object with scene_id, image_id, category_id, bbox, score")
        missing = [k for k in ("scene_id", "image_id", "category_id", "bbox", "score") if k not in e]
        if missing:
            raise ValueError(f"{where}: lacks {', '.join(missing)}")
        ids = {}
        for k in ("scene_id", "image_id", "category_id"):
            v = e[k]
            if isinstance(v, bool) or not isinstance(v, int):
                raise ValueError(f"{where}: {k} must be an integer, got {v!r}")
            ids[k] = v
        box = e["bbox"]
        if not isinstance(box, list) or len(box) != 4:
            raise ValueError(f"{where}: bbox must be [x, y, w, h], got {box!r}")
        x, y, w, h = (_number(v, where, "bbox") for v in box)
        if w <= 0 or h <= 0:
            raise ValueError(f"{where}: bbox {box} has no area (width and height must be > 0)")
        score = _number(e["score"], where, "score")
        if obj_ids is not None and ids["category_id"] not in obj_ids:
            raise ValueError(f"{where}: category_id {ids['category_id']} is not an object of this dataset "
                             f"(ids {sorted(obj_ids)}): detections of another dataset?")
        frame = (ids["scene_id"], ids["image_id"])
        if frames is not None and frame not in frames:
            raise ValueError(f"{where}: scene {frame[0]} image {frame[1]} is not a frame of the data "
                             "(data.split, data.scenes)")
        out.setdefault(frame, []).append(Detection(frame[0], frame[1], ids["category_id"], (x, y, w, h), score, i))
    return out
