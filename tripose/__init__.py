"""tripose: 3D object instance recognition and pose estimation with learned descriptors.

Implements Zakharov et al., "3D Object Instance Recognition and Pose Estimation Using Triplet
Loss with Dynamic Margin" (IROS 2017), extending Wohlhart & Lepetit (CVPR 2015).
"""
from __future__ import annotations

__version__ = "0.1.0"

__all__ = ["Predictor", "__version__"]


def __getattr__(name: str):
    # Lazy: ``import tripose`` stays light; ``from tripose import Predictor`` loads torch & co.
    if name == "Predictor":
        from tripose.predictor import Predictor

        return Predictor
    raise AttributeError(f"module 'tripose' has no attribute {name!r}")
