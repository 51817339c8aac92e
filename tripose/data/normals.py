"""Surface normals from normalised depth patches, with OpenCV's LINEMOD method.

A patch covers the object's cube (side ``cube`` metres) with ``S`` pixels, so its pixels are
``cube / S`` metres apart at the object's distance. Normals depend on the ratio of depth steps to
that spacing, not on the distance itself, so they are computed as if the patch were seen by a
pinhole camera at a nominal 1 m with focal length ``S / cube`` pixels: no per-sample camera is
needed, and the same depth patch always gives the same normals.

OpenCV 5.x takes the LINEMOD method's depth as 16-bit integers. Depth is passed in units of
0.1 mm (scaling a scene leaves its normals unchanged) so that the 1 mm quantisation of the
usual millimetre units does not show in the normals of a 64 px patch.
"""
from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np
import torch

_NOMINAL_DISTANCE = 1.0  # metres
_UNITS_PER_METRE = 10_000  # depth units handed to OpenCV (0.1 mm)
_WINDOW = 5  # LINEMOD window, pixels
_DIFF_THRESHOLD_M = 0.05  # neighbours further apart in depth are not the same surface


@lru_cache(maxsize=8)
def _estimator(size: int, cube: float):
    f = _NOMINAL_DISTANCE * size / cube
    c = (size - 1) / 2
    K = np.array([[f, 0, c], [0, f, c], [0, 0, 1]], np.float32)
    return cv2.RgbdNormals_create(
        size, size, cv2.CV_32F, K, _WINDOW, _DIFF_THRESHOLD_M * _UNITS_PER_METRE,
        cv2.RgbdNormals_RGBD_NORMALS_METHOD_LINEMOD,
    )


def normals_from_depth(depth: torch.Tensor, cube: float) -> torch.Tensor:
    """Camera-frame unit normals (x right, y down, z forward; facing the camera, so z < 0).

    Args:
        depth: (B, 1, S, S) normalised depth in [0, 1] across the cube; 1 means far or missing.
        cube: cube side in metres.

    Returns:
        (B, 3, S, S) float32 normals; 0 where depth is missing or no normal could be fitted.
    """
    if depth.ndim != 4 or depth.shape[1] != 1:
        raise ValueError(f"depth must be (B, 1, S, S), got {tuple(depth.shape)}")
    b, _, s, _ = depth.shape
    est = _estimator(s, float(cube))
    d = depth[:, 0].float().numpy()
    valid = d < 1.0
    z = _NOMINAL_DISTANCE + (d - 0.5) * cube
    # Missing depth goes far behind the cube rather than to 0 (which LINEMOD would read as a
    # surface at the camera): the depth-difference threshold then keeps it out of the fits.
    far = _NOMINAL_DISTANCE + cube
    units = np.round(np.where(valid, z, far) * _UNITS_PER_METRE).astype(np.uint16)
    out = np.zeros((b, 3, s, s), np.float32)
    for i in range(b):
        n = est.apply(units[i])[..., :3]  # 5.x returns 4 channels
        n = np.nan_to_num(n, nan=0.0, posinf=0.0, neginf=0.0)
        out[i] = np.moveaxis(n, -1, 0) * valid[i]
    return torch.from_numpy(out)
