"""Viewpoint sampling: icosphere vertices on the upper hemisphere and in-plane angles."""
from __future__ import annotations

import numpy as np
import trimesh


def icosphere_vertices(level: int) -> np.ndarray:
    """Unit vertices of an icosphere subdivided ``level`` times.

    Level 0 is the icosahedron (12 vertices); level 2 has 162, level 3 has 642.

    Returns:
        (V, 3) unit vectors.
    """
    if level < 0:
        raise ValueError(f"icosphere level must be >= 0, got {level}")
    v = np.asarray(trimesh.creation.icosphere(subdivisions=level, radius=1.0).vertices, np.float64)
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def upper_hemisphere(vertices: np.ndarray, min_z: float = -1e-9) -> np.ndarray:
    """Keeps the viewpoints above the object's ground plane (z >= 0, equator included).

    Args:
        vertices: (V, 3) unit vectors.

    Returns:
        (V', 3) the vectors with z >= ``min_z``.
    """
    return vertices[vertices[:, 2] >= min_z]


def hemisphere_viewpoints(level: int) -> np.ndarray:
    """Upper-hemisphere icosphere viewpoints at a subdivision level; (V', 3)."""
    return upper_hemisphere(icosphere_vertices(level))


def inplane_angles(max_deg: float = 45.0, step_deg: float = 15.0) -> np.ndarray:
    """The in-plane rotation set, -max..max in steps, in radians (7 angles by default)."""
    if step_deg <= 0:
        raise ValueError(f"in-plane step must be > 0, got {step_deg}")
    n = int(round(max_deg / step_deg))
    return np.deg2rad(np.arange(-n, n + 1) * step_deg)


def random_hemisphere_viewpoints(n: int, rng: np.random.Generator) -> np.ndarray:
    """Uniform random unit vectors on the upper hemisphere; (n, 3)."""
    v = rng.normal(size=(n, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    v[:, 2] = np.abs(v[:, 2])
    return v
