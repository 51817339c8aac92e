"""Patch images for people to look at: training triplets and query / matched-template pairs.

Each function returns an (H, W, 3) uint8 RGB image built from raw patches (colour in [0, 1],
depth normalised in the cube) and writes nothing: ``tripose.preview`` saves them as PNGs, the
TensorBoard callbacks (:mod:`tripose.lit.callbacks`) log them.
"""
from __future__ import annotations

import numpy as np
import torch

from tripose.data.normals import normals_from_depth


def _cell(rgb: torch.Tensor, depth: torch.Tensor, cube: float) -> np.ndarray:
    """(3, S, S) colour and (1, S, S) depth -> (S, 3S, 3) uint8: colour | depth | normals."""
    n = normals_from_depth(depth[None], cube)[0]
    parts = [rgb, depth.expand(3, -1, -1), torch.where(n.abs().sum(0) > 0, (n + 1) / 2, 0)]
    img = torch.cat([p.clamp(0, 1) for p in parts], dim=2)
    return (img.permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)


def triplet_grid(raw: dict[str, torch.Tensor], count: int, cube: float, pad: int = 2) -> np.ndarray:
    """A (3 rows x count) grid of a batch's raw patches (``rgb_<role>`` (B, 3, S, S), ``depth_<role>``
    (B, 1, S, S) for anchor, puller, pusher); cube: the crop cube's side, metres (for the normals)."""
    rows = []
    for role in ("anchor", "puller", "pusher"):
        cells = [_cell(raw[f"rgb_{role}"][i], raw[f"depth_{role}"][i], cube) for i in range(count)]
        cells = [np.pad(c, ((pad, pad), (pad, pad), (0, 0)), constant_values=255) for c in cells]
        rows.append(np.concatenate(cells, axis=1))
    return np.concatenate(rows, axis=0)


def pair_grid(query_rgb: torch.Tensor, template_rgb: torch.Tensor, pad: int = 2) -> np.ndarray:
    """Queries above their matched templates: (N, 3, S, S) colour each -> (2 rows x N) image."""
    rows = []
    for rgb in (query_rgb, template_rgb):
        cells = [(rgb[i].clamp(0, 1).permute(1, 2, 0).numpy() * 255).round().astype(np.uint8) for i in range(len(rgb))]
        cells = [np.pad(c, ((pad, pad), (pad, pad), (0, 0)), constant_values=255) for c in cells]
        rows.append(np.concatenate(cells, axis=1))
    return np.concatenate(rows, axis=0)
