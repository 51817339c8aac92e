"""Detector-like errors on GT boxes (``data.box_jitter``): real-frame figures from GT boxes are
optimistic, since ``bbox_visib`` is tighter than any detector's box.

Each side is scaled by U(1 - J, 1 + J) and the centre moved by U(-J/2, J/2) of the side, drawn
from a generator seeded by (seed, scene, frame, instance): the same instance gets the same box in
every run and every command (training crops, test crops, ``export=bop``).
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

#: ``data.box_jitter`` must lie in [0, MAX_BOX_JITTER).
MAX_BOX_JITTER: float = 0.5


def check_jitter(jitter: float) -> float:
    """``jitter`` as a float after checking its range.

    Raises:
        ValueError: ``jitter`` outside [0, :data:`MAX_BOX_JITTER`), naming ``data.box_jitter``.
    """
    if not 0 <= jitter < MAX_BOX_JITTER:
        raise ValueError(f"data.box_jitter must be in [0, {MAX_BOX_JITTER}), got {jitter}")
    return float(jitter)


def jitter_box(box: Sequence[float], jitter: float, seed: int, scene: int, frame: int, inst: int) -> list[float]:
    """An [x, y, w, h] box with its sides scaled and its centre moved (see the module); the box
    itself for ``jitter`` 0.

    Raises:
        ValueError: ``jitter`` outside [0, :data:`MAX_BOX_JITTER`), naming ``data.box_jitter``.
    """
    if check_jitter(jitter) == 0:
        return [float(b) for b in box]
    x, y, w, h = (float(b) for b in box)
    u = np.random.default_rng([int(seed), int(scene), int(frame), int(inst)]).uniform(-1.0, 1.0, 4)
    cx, cy = x + w / 2 + u[2] * jitter / 2 * w, y + h / 2 + u[3] * jitter / 2 * h
    w2, h2 = w * (1 + u[0] * jitter), h * (1 + u[1] * jitter)
    return [cx - w2 / 2, cy - h2 / 2, w2, h2]
