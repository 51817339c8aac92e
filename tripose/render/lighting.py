"""Sampled lights for rendered views (config group ``lighting``), free of OpenGL.

The renderer's fixed light is a directional lamp on the camera plus an ambient term: every view
of a pose looks the same, and unlike the photos, which are lit from above the table. A sampled
light per view (Sundermeyer et al., ECCV 2018, randomise the light position and the diffuse,
specular and ambient levels of each render) draws:

- a direction: with probability ``p_headlight`` near the camera's axis (tilted by up to
  ``headlight_tilt`` degrees), else around the scene's overhead light, the object's up axis
  (+z unless ``data.up_axis`` says otherwise: LineMOD objects stand upright on their table, and
  the templates look from the upper hemisphere), tilted by up to ``max_tilt`` degrees in a
  random azimuth;
- the lamp's intensity, the ambient level, and the material's metallic and roughness factors
  (the specular term of pyrender's metallic-roughness shading), each uniform in its range.

Lights are drawn for a whole set up front from one seed, in view order, so a set is the same
for any number of render processes and is part of its cache key.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

#: Columns of a light row: direction towards the lamp (camera frame, unit), lamp intensity,
#: ambient level, metallic and roughness factors.
LIGHT_COLUMNS = ("dir_x", "dir_y", "dir_z", "intensity", "ambient", "metallic", "roughness")

#: Sets that may be rendered under sampled lights.
LIT_SETS = ("db", "train", "val")


def _range(name: str, r: Sequence[float], lo: float, hi: float) -> tuple[float, float]:
    if len(r) != 2 or not lo <= r[0] <= r[1] <= hi:
        raise ValueError(f"lighting.{name} must be [low, high] with {lo} <= low <= high <= {hi}, got {list(r)}")
    return float(r[0]), float(r[1])


@dataclass(frozen=True)
class LightSpec:
    """How lights are sampled (config group ``lighting``); see the module docstring.

    Attributes:
        sets: which rendered sets get sampled lights (``train``, ``db``, ``val``); empty = the
            renderer's fixed light everywhere.
        p_headlight: probability of a light near the camera's axis instead of overhead.
        headlight_tilt, max_tilt: largest tilts in degrees (headlight from the view axis,
            overhead from the object's +z).
        intensity, ambient, metallic, roughness: [low, high] uniform ranges.
        seed: the sampler's seed.
    """

    sets: tuple[str, ...] = ()
    p_headlight: float = 0.3
    headlight_tilt: float = 30.0
    max_tilt: float = 60.0
    intensity: tuple[float, float] = (1.5, 4.5)
    ambient: tuple[float, float] = (0.15, 0.5)
    metallic: tuple[float, float] = (0.0, 0.4)
    roughness: tuple[float, float] = (0.4, 1.0)
    seed: int = 0

    def __post_init__(self) -> None:
        for s in self.sets:
            if s not in LIT_SETS:
                raise ValueError(f"lighting.sets: unknown set {s!r}; choose from {list(LIT_SETS)}")
        if not 0.0 <= self.p_headlight <= 1.0:
            raise ValueError(f"lighting.p_headlight must be in [0, 1], got {self.p_headlight}")
        for name in ("headlight_tilt", "max_tilt"):
            if not 0.0 <= getattr(self, name) <= 90.0:
                raise ValueError(f"lighting.{name} must be in [0, 90] degrees, got {getattr(self, name)}")
        object.__setattr__(self, "intensity", _range("intensity", self.intensity, 0.0, 100.0))
        object.__setattr__(self, "ambient", _range("ambient", self.ambient, 0.0, 1.0))
        object.__setattr__(self, "metallic", _range("metallic", self.metallic, 0.0, 1.0))
        object.__setattr__(self, "roughness", _range("roughness", self.roughness, 0.0, 1.0))
        object.__setattr__(self, "sets", tuple(self.sets))

    def key(self) -> dict:
        """What shapes the lights, for cache keys."""
        d = asdict(self)
        del d["sets"]
        return d


def _tilted(axis: np.ndarray, max_deg: float, rng: np.random.Generator) -> np.ndarray:
    """Unit vectors tilted from unit ``axis`` (N, 3) by a uniform angle in [0, max_deg], uniform azimuth."""
    a = np.where(np.abs(axis[:, :1]) < 0.9, np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 1.0, 0.0]]))
    u = np.cross(axis, a)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.cross(axis, u)
    tilt = np.radians(rng.uniform(0.0, max_deg, len(axis)))[:, None]
    phi = rng.uniform(0.0, 2 * np.pi, len(axis))[:, None]
    return np.cos(tilt) * axis + np.sin(tilt) * (np.cos(phi) * u + np.sin(phi) * v)


def sample_lights(rotations: np.ndarray, spec: LightSpec, rng: np.random.Generator,
                  up: Sequence[float] = (0.0, 0.0, 1.0)) -> np.ndarray:
    """One light per view.

    Args:
        rotations: (N, 3, 3) object-to-camera rotations of the views.
        spec: the ranges.
        rng: the generator (drawn in a fixed order: same seed, same lights).
        up: (3,) the model frame's up axis (``data.up_axis``), where the overhead light is.

    Returns:
        (N, 7) light rows, columns :data:`LIGHT_COLUMNS`.
    """
    n = len(rotations)
    towards_camera = np.tile([0.0, 0.0, -1.0], (n, 1))  # from the object to the camera, camera frame
    head = _tilted(towards_camera, spec.headlight_tilt, rng)
    up = rotations @ np.asarray(up, np.float64)  # the object's up axis in the camera frame
    over = _tilted(up / np.linalg.norm(up, axis=1, keepdims=True), spec.max_tilt, rng)
    use_head = rng.uniform(size=n) < spec.p_headlight
    direction = np.where(use_head[:, None], head, over)
    cols = [rng.uniform(*getattr(spec, k), n) for k in ("intensity", "ambient", "metallic", "roughness")]
    return np.concatenate([direction, np.stack(cols, 1)], 1).astype(np.float64)
