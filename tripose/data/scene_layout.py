"""Cluttered scene layouts for the rendered scene crops (config group ``scenes``), free of OpenGL.

A scene crop shows a training object standing on a textured ground plane among other objects,
the way LineMOD photos show it on its table among its neighbours (BOP's ``train_pbr`` renders
follow the same idea: Denninger et al., BlenderProc, 2020). A layout says, in the anchor
object's frame (its +z up, as the upper-hemisphere views assume):

- the ground plane: the horizontal plane through the anchor's lowest point, with one of the
  ground textures, turned and shifted at random;
- the neighbours: the dataset's other objects and generated distractors (boxes, cylinders),
  each upright on the plane, turned about its vertical axis, at a gap from the anchor of one to
  ``gap`` times the sum of their footprint radii, never overlapping each other;
- one light, drawn as :func:`tripose.render.lighting.sample_lights` draws them.

Layouts are drawn from a generator in view order (one per object,
:func:`tripose.data.scene_set.render_object_scenes`), so a set of scenes is replayable from its
seed. Whether a layout hides too much of the anchor is for the renderer to say
(:mod:`tripose.data.scene_set` redraws it).
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, field

import numpy as np

from tripose.render.lighting import LightSpec, sample_lights


def _pair(name: str, r: Sequence[float], lo: float, cast: type = float) -> tuple:
    if len(r) != 2 or not lo <= r[0] <= r[1]:
        raise ValueError(f"scenes.{name} must be [low, high] with {lo} <= low <= high, got {list(r)}")
    return cast(r[0]), cast(r[1])


@dataclass(frozen=True)
class SceneSpec:
    """How scene crops are drawn (config group ``scenes``).

    Attributes:
        per_object: scene crops rendered per object (0: none, the scene set is off).
        neighbours: [low, high] count of the dataset's other objects around the anchor.
        distractors: [low, high] count of generated boxes and cylinders around it.
        gap: [low, high] centre distance of a neighbour from the anchor over their footprint
            radii's sum (1: touching footprints).
        min_visib: a layout hiding more than ``1 - min_visib`` of the anchor is redrawn (the
            LM-O test crops are those with ``visib_fract >= 0.7``).
        tries: layouts drawn per view before its neighbours are dropped.
        textures: a folder of ground images (its ``*color*``/``*rgb*`` files, as ``noise=real``
            reads them), or None; the procedural ones are added.
        procedural_textures: smooth colour-noise ground textures added to ``textures``.
        shadows: cast the light's shadows (pyrender's directional shadow maps).
        lights: the light sampler's ranges (its ``sets`` unused).
        seed: the layouts' seed.
    """

    per_object: int = 0
    neighbours: tuple[int, int] = (2, 5)
    distractors: tuple[int, int] = (0, 3)
    gap: tuple[float, float] = (1.0, 1.6)
    min_visib: float = 0.7
    tries: int = 4
    textures: str | None = None
    procedural_textures: int = 8
    shadows: bool = True
    lights: LightSpec = field(default_factory=LightSpec)
    seed: int = 0

    def __post_init__(self) -> None:
        if self.per_object < 0:
            raise ValueError(f"scenes.per_object must be >= 0, got {self.per_object}")
        object.__setattr__(self, "neighbours", _pair("neighbours", self.neighbours, 0, int))
        object.__setattr__(self, "distractors", _pair("distractors", self.distractors, 0, int))
        object.__setattr__(self, "gap", _pair("gap", self.gap, 0.8))
        if not 0.0 <= self.min_visib <= 1.0:
            raise ValueError(f"scenes.min_visib must be in [0, 1], got {self.min_visib}")
        if self.tries < 1:
            raise ValueError(f"scenes.tries must be >= 1, got {self.tries}")
        if self.procedural_textures < 0 or (self.procedural_textures == 0 and not self.textures):
            raise ValueError("scenes: give ground textures (scenes.textures) or procedural_textures >= 1")

    def key(self) -> dict:
        """What shapes the scenes, for cache keys (the texture files are keyed by the caller)."""
        d = asdict(self)
        d["lights"] = self.lights.key()
        del d["textures"]
        return d


@dataclass(frozen=True)
class Layout:
    """One scene around an anchor, in the anchor object's frame (metres).

    Attributes:
        items: indices of the neighbours into the scene's mesh bank (objects, then distractors).
        poses: (len(items), 4, 4) their object-to-anchor-frame poses.
        ground: index of the ground texture; ground_pose: (4, 4) the plane's pose (its z = 0
            plane, turned and shifted, at the anchor's lowest point).
        light: (7,) the light row (:data:`tripose.render.lighting.LIGHT_COLUMNS`, camera frame).
    """

    items: np.ndarray
    poses: np.ndarray
    ground: int
    ground_pose: np.ndarray
    light: np.ndarray

    def without_neighbours(self) -> Layout:
        """The same ground and light, no neighbour (a view whose layouts all hid the anchor)."""
        return Layout(self.items[:0], self.poses[:0], self.ground, self.ground_pose, self.light)


def footprint(vertices: np.ndarray) -> tuple[float, float]:
    """(radius of the vertices about the z axis, lowest z); vertices (V, 3) in the object frame."""
    v = np.asarray(vertices, np.float64)
    return float(np.sqrt((v[:, :2] ** 2).sum(1)).max()), float(v[:, 2].min())


def _yaw(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def draw_layout(
    anchor: int, R: np.ndarray, footprints: Sequence[tuple[float, float]], n_objects: int, n_textures: int,
    spec: SceneSpec, rng: np.random.Generator,
) -> Layout:
    """One layout around object ``anchor`` seen at rotation ``R`` (3, 3).

    Args:
        anchor: the anchor's index among the first ``n_objects`` meshes of the bank.
        footprints: per mesh of the bank (objects, then distractors), :func:`footprint`.
        n_objects: how many of the bank's meshes are the dataset's objects.
        n_textures: ground textures to choose from.
    """
    r_a, z_a = footprints[anchor]
    others = np.array([i for i in range(n_objects) if i != anchor], np.int64)
    distractors = np.arange(n_objects, len(footprints), dtype=np.int64)
    n_nb = min(int(rng.integers(spec.neighbours[0], spec.neighbours[1] + 1)), len(others))
    n_ds = min(int(rng.integers(spec.distractors[0], spec.distractors[1] + 1)), len(distractors))
    pick = np.concatenate([rng.choice(others, n_nb, replace=False) if n_nb else others[:0],
                           rng.choice(distractors, n_ds, replace=False) if n_ds else distractors[:0]])
    items, poses, placed = [], [], []  # placed: (x, y, r) of the neighbours so far
    for i in pick:
        r_i, z_i = footprints[int(i)]
        for _ in range(8):  # a few draws for a free spot; a crowded scene just has fewer
            phi = rng.uniform(0, 2 * np.pi)
            dist = (r_a + r_i) * rng.uniform(*spec.gap)
            x, y = dist * np.cos(phi), dist * np.sin(phi)
            if all(np.hypot(x - px, y - py) >= r_i + pr for px, py, pr in placed):
                break
        else:
            continue
        placed.append((x, y, r_i))
        T = np.eye(4)
        T[:3, :3] = _yaw(rng.uniform(0, 2 * np.pi))
        T[:3, 3] = [x, y, z_a - z_i]  # its lowest point on the anchor's ground
        items.append(int(i))
        poses.append(T)
    G = np.eye(4)
    G[:3, :3] = _yaw(rng.uniform(0, 2 * np.pi))
    G[:3, 3] = [*rng.uniform(-0.3, 0.3, 2), z_a]
    light = sample_lights(np.asarray(R, np.float64)[None], spec.lights, rng)[0]
    return Layout(np.array(items, np.int64), np.array(poses).reshape(-1, 4, 4), int(rng.integers(n_textures)), G, light)
