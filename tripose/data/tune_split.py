"""The fixed split of a real test set's frames into ``tune`` and ``report`` crops.

Settings (retrieval, verification, presets' levers) are chosen on the ``tune`` crops; the
``report`` crops are only reported, so a quoted figure was never maximised over. The rule is
fixed and needs no random draw: within each scene, the posed frames in increasing id order are
tune, report, tune, report, ... (their position in the scene, even or odd). A crop takes its
frame's role, so the two sets never share a frame (frame-mates share clutter, light and pose).

With ``data.real_split=frames`` (real training crops from frames that no test crop comes from),
half of the frames train instead: positions 0, 1, 2, 3 (mod 4) are tune, report, train, train.
Its tune frames are a subset of the paper protocol's tune frames and its report frames of its
report frames, so both protocols' ``report`` figures are on frames never chosen on.
"""
from __future__ import annotations

from collections.abc import Iterable, Mapping

import numpy as np
import torch

#: The roles of the test crops, in the order the figures are reported.
ROLES: tuple[str, ...] = ("tune", "report")
#: ``data.real_split``: how the real crops are split between S_train and S_test.
REAL_SPLITS: tuple[str, ...] = ("poses", "frames")
_CYCLE = {"poses": ("tune", "report"), "frames": ("tune", "report", "train", "train")}


def frame_positions(frames: Iterable[tuple[int, int]]) -> dict[tuple[int, int], int]:
    """Each (scene, frame) id's position among its scene's frames in increasing id order."""
    by_scene: dict[int, list[int]] = {}
    for s, f in frames:
        by_scene.setdefault(int(s), []).append(int(f))
    return {(s, f): i for s, fs in by_scene.items() for i, f in enumerate(sorted(set(fs)))}


def frame_role(position: int, real_split: str = "poses") -> str:
    """``tune``, ``report`` or (``real_split=frames`` only) ``train`` for a frame's position."""
    if real_split not in _CYCLE:
        raise ValueError(f"data.real_split must be one of {list(REAL_SPLITS)}, got {real_split!r}")
    cycle = _CYCLE[real_split]
    return cycle[position % len(cycle)]


def crop_roles(scene: np.ndarray, frame: np.ndarray, positions: Mapping[tuple[int, int], int],
               real_split: str = "poses") -> np.ndarray:
    """(N,) the role of each crop (its frame's), from (N,) scene and frame ids.

    Raises:
        ValueError: a crop's frame is not among ``positions``.
    """
    out = []
    for s, f in zip(np.asarray(scene).tolist(), np.asarray(frame).tolist()):
        if (s, f) not in positions:
            raise ValueError(f"crop of scene {s} frame {f}: the frame is not among the source's posed frames")
        out.append(frame_role(positions[(s, f)], real_split))
    return np.asarray(out)


def role_masks(roles: np.ndarray) -> dict[str, torch.Tensor]:
    """Per role of :data:`ROLES`, the (N,) bool mask of the crops that have it."""
    return {r: torch.from_numpy(np.asarray(roles) == r) for r in ROLES}
