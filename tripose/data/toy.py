"""Embedded toy objects: distinct, non-symmetric, coloured meshes built from primitives.

Nothing is shipped as files: the same seed always builds the same objects.
"""
from __future__ import annotations

import numpy as np
import trimesh

_PRIMITIVES = ("box", "cylinder", "cone", "sphere", "capsule")


def _primitive(kind: str, rng: np.random.Generator) -> trimesh.Trimesh:
    a, b, c = rng.uniform(0.25, 1.0, size=3)
    if kind == "box":
        return trimesh.creation.box(extents=(a, b, c))
    if kind == "cylinder":
        return trimesh.creation.cylinder(radius=a / 2, height=b, sections=24)
    if kind == "cone":
        return trimesh.creation.cone(radius=a / 2, height=b, sections=24)
    if kind == "sphere":
        return trimesh.creation.icosphere(subdivisions=2, radius=a / 2)
    return trimesh.creation.capsule(height=b, radius=a / 4, count=(12, 12))


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    return trimesh.transformations.quaternion_matrix(q / np.linalg.norm(q))


def toy_mesh(index: int, seed: int = 0, min_size: float = 0.10, max_size: float = 0.25) -> trimesh.Trimesh:
    """Builds toy object ``index``: 4 coloured primitives at asymmetric offsets.

    The parts differ in kind, size, colour and placement, so no rotation maps the object onto
    itself; the largest bounding-box side is drawn uniformly in [min_size, max_size] metres and
    the object is centred on its bounding box (the crop cube's centre).

    Returns:
        A mesh in metres with per-face colours.
    """
    rng = np.random.default_rng([seed, index])
    parts = []
    hue0 = rng.uniform()
    for k in range(4):
        kind = _PRIMITIVES[int(rng.integers(len(_PRIMITIVES)))] if k else "box"
        part = _primitive(kind, rng)
        part.apply_transform(_random_rotation(rng))
        # The first part anchors the object; the others are pushed out along distinct directions.
        if k:
            d = rng.normal(size=3)
            part.apply_translation(0.45 * k ** 0.5 * d / np.linalg.norm(d))
        hue = (hue0 + k * 0.27 + rng.uniform(-0.05, 0.05)) % 1.0
        rgb = np.array(_hsv_to_rgb(hue, rng.uniform(0.55, 0.95), rng.uniform(0.55, 1.0))) * 255
        part.visual.face_colors = np.tile([*rgb.astype(np.uint8), 255], (len(part.faces), 1))
        parts.append(part)
    mesh = trimesh.util.concatenate(parts)
    lo, hi = mesh.bounds
    mesh.apply_translation(-(lo + hi) / 2)
    mesh.apply_scale(rng.uniform(min_size, max_size) / float(np.max(hi - lo)))
    return mesh


def toy_meshes(num_objects: int = 6, seed: int = 0) -> list[trimesh.Trimesh]:
    """The first ``num_objects`` toy objects for ``seed``."""
    if num_objects < 1:
        raise ValueError(f"data.num_objects must be >= 1, got {num_objects}")
    return [toy_mesh(i, seed) for i in range(num_objects)]


def _hsv_to_rgb(h: float, s: float, v: float) -> tuple[float, float, float]:
    i = int(h * 6) % 6
    f = h * 6 - int(h * 6)
    p, q, t = v * (1 - s), v * (1 - f * s), v * (1 - (1 - f) * s)
    return [(v, t, p), (q, v, p), (p, v, t), (p, q, v), (t, p, v), (v, p, q)][i]


class ToyObjects:
    """Object source for ``data=toy``: ``num_objects`` generated meshes.

    Args:
        num_objects: how many objects.
        seed: the generator's seed (same seed, same objects).
    """

    def __init__(self, num_objects: int = 6, seed: int = 0) -> None:
        if num_objects < 1:
            raise ValueError(f"data.num_objects must be >= 1, got {num_objects}")
        self.num_objects, self.seed = int(num_objects), int(seed)

    @property
    def names(self) -> list[str]:
        return [f"toy{i}" for i in range(self.num_objects)]

    def key(self) -> dict:
        """What identifies these objects in cache keys."""
        return {"source": "toy", "num_objects": self.num_objects, "seed": self.seed, "generator": 1}

    def meshes(self) -> list[trimesh.Trimesh]:
        return toy_meshes(self.num_objects, self.seed)
