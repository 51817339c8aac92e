"""A structured-light depth sensor's faults, for rendered depth: noise along the ray that grows
with the distance, and pixels lost along depth discontinuities (and a few anywhere)."""
from __future__ import annotations

import numpy as np

from tripose.refine.depth import depth_sigma


def kinect_like(depth: np.ndarray, rng: np.random.Generator, jump: float = 0.02, edge_loss: float = 0.7,
                random_loss: float = 0.01) -> np.ndarray:
    """(H, W) rendered depth (metres, 0 = none) as a Kinect-like sensor would give it: Gaussian
    noise of :func:`tripose.refine.depth.depth_sigma` on every valid pixel, ``edge_loss`` of the
    pixels within one pixel of a jump larger than ``jump`` metres lost, and ``random_loss`` of all
    pixels. Returns a new float32 array."""
    depth = np.asarray(depth, np.float64).copy()
    h, w = depth.shape
    valid = depth > 0
    depth[valid] += rng.normal(size=int(valid.sum())) * depth_sigma(depth[valid])
    pad = np.pad(depth, 1, mode="edge")
    jumps = np.zeros_like(depth, bool)
    for dy, dx in ((0, 1), (2, 1), (1, 0), (1, 2)):
        jumps |= np.abs(pad[dy:dy + h, dx:dx + w] - depth) > jump
    j = np.pad(jumps, 1)
    edge = j[1:-1, 1:-1] | j[:-2, 1:-1] | j[2:, 1:-1] | j[1:-1, :-2] | j[1:-1, 2:]
    depth[(edge & (rng.random(depth.shape) < edge_loss)) | (rng.random(depth.shape) < random_loss)] = 0
    return depth.astype(np.float32)
