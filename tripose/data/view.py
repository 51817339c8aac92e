"""The view record shared by the renderer and the dataset adapters, free of OpenGL: importing it
(as the patches, the adapters and the Predictor do) opens no GL context."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class View:
    """One rendered (or captured) view, OpenCV convention.

    Attributes:
        rgb: (H, W, 3) uint8 colour.
        depth: (H, W) float32 depth in metres, 0 where nothing was hit.
        mask: (H, W) bool, the object's pixels.
        K: (3, 3) intrinsics.
        R: (3, 3) object-to-camera rotation.
        t: (3,) object-to-camera translation in metres.
    """

    rgb: np.ndarray
    depth: np.ndarray
    mask: np.ndarray
    K: np.ndarray
    R: np.ndarray
    t: np.ndarray
