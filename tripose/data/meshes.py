"""Object source for ``data=meshes``: a user's own CAD or scanned models from a folder."""
from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import trimesh

from tripose.data.source import file_fingerprint, require_root
from tripose.render.mesh import load_mesh

#: File types read (by trimesh).
MESH_SUFFIXES = (".ply", ".obj", ".glb", ".gltf", ".off", ".stl")


class MeshObjects:
    """Every mesh file in ``root`` (sorted by name) is one object, named after its file stem.

    Args:
        root: folder of mesh files (not searched recursively).
        units: metres per model unit (0.001 for millimetre models, as BOP's).
        color: plain RGB colour for meshes without colours or a readable texture (with a warning).
    """

    def __init__(self, root: str | Path | None, units: float = 1.0, color: tuple[int, int, int] = (180, 180, 180)) -> None:
        self.root = require_root(root, "mesh folder", "give a folder of PLY/OBJ/glTF meshes")
        if not units > 0:
            raise ValueError(f"data.units must be > 0 (metres per model unit), got {units}")
        self.files = sorted(p for p in self.root.iterdir() if p.suffix.lower() in MESH_SUFFIXES and p.is_file())
        if not self.files:
            raise FileNotFoundError(f"data.root: no mesh file ({', '.join(MESH_SUFFIXES)}) in {self.root}")
        by_name: dict[str, list[Path]] = {}
        for p in self.files:
            by_name.setdefault(p.stem, []).append(p)
        twice = [files for files in by_name.values() if len(files) > 1]
        if twice:  # one model in two formats would become two objects of one name
            raise ValueError(f"data.root: {' and '.join(p.name for p in twice[0])} in {self.root} are one object "
                             "in two formats: keep one file per object")
        self.units, self.color = float(units), tuple(int(c) for c in color)

    @property
    def names(self) -> list[str]:
        return [p.stem for p in self.files]

    def key(self) -> dict:
        return {"source": "meshes", "root": str(self.root), "units": self.units, "color": list(self.color),
                "files": file_fingerprint(self.files, self.root)}

    def meshes(self) -> list[trimesh.Trimesh]:
        """The meshes in metres, centred on their bounding box."""
        out = []
        for p in self.files:
            m = load_mesh(p, scale=self.units, color=self.color)
            lo, hi = m.bounds
            size = float(np.max(hi - lo))
            if not 0.01 <= size <= 3.0:
                warnings.warn(f"mesh {p} is {size:.3g} m across with data.units={self.units}: wrong units?", stacklevel=2)
            m.apply_translation(-(lo + hi) / 2)
            out.append(m)
        return out
