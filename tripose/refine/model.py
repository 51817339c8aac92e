"""What the refiners know of an object: points sampled evenly over its surface, with normals."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import trimesh


@dataclass(frozen=True)
class RefineModel:
    """An object's surface as the refiners see it, in the object frame of the Predictor's poses
    (metres, the mesh centred as the templates were rendered).

    Attributes:
        points: (P, 3) float64 surface samples.
        normals: (P, 3) float64 unit outward normals of those samples.
        spacing: typical distance between neighbouring samples, metres: a silhouette is drawn at
            a scale where this is under a pixel, so that the splatted points leave no holes.
        diameter: the diagonal of the mesh's box, metres (an upper bound of its diameter).
        points_t, normals_t: (3, P) the points and normals as contiguous rows (what the
            silhouettes project: reductions over rows cost several times less than over columns).
    """

    points: np.ndarray
    normals: np.ndarray
    spacing: float
    diameter: float
    points_t: np.ndarray = field(init=False, repr=False, compare=False)
    normals_t: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "points_t", np.ascontiguousarray(np.asarray(self.points, np.float64).T))
        object.__setattr__(self, "normals_t", np.ascontiguousarray(np.asarray(self.normals, np.float64).T))

    @classmethod
    def from_mesh(cls, mesh: trimesh.Trimesh, n_points: int = 6000, seed: int = 0) -> "RefineModel":
        """Samples ``n_points`` points uniformly over the mesh's area (a fixed seed: the same model
        every time). 6,000 points put about 1/80 of the diameter between samples on LM-O's
        objects, a millimetre on the ape: finer than the pixel the silhouettes are cut at, while
        projecting them stays well under a millisecond."""
        if len(mesh.faces) == 0 or mesh.area <= 0:
            raise ValueError("the mesh has no faces with area: refinement needs a surface")
        pts, face = trimesh.sample.sample_surface(mesh, int(n_points), seed=seed)
        normals = np.asarray(mesh.face_normals, np.float64)[face]
        ext = np.asarray(mesh.bounds[1] - mesh.bounds[0], np.float64)
        spacing = float(np.sqrt(mesh.area / n_points))
        return cls(points=np.asarray(pts, np.float64), normals=normals, spacing=spacing,
                   diameter=float(np.linalg.norm(ext)))
