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


#: Sizes (the bounding box's longest side, metres) of the objects a 40 cm cube and a 0.6 m camera
#: distance can show: a model outside it is almost always in other units than ``data.units``.
SIZE_RANGE = (0.01, 3.0)


def _units_hint(size: float, units: float) -> str:
    """The units that would make a model of ``size`` metres (at ``units``) a tabletop object:
    the first, in order of how often scans and CAD files use them, that makes it 2 cm to 1 m."""
    for name, scale in (("millimetres", 0.001), ("centimetres", 0.01), ("metres", 1.0), ("inches", 0.0254)):
        if scale != units and 0.02 <= size / units * scale <= 1.0:
            return f"is it in {name}? give data.units={scale:g}"
    return "wrong data.units (metres per model unit)?"


class MeshObjects:
    """Every mesh file in ``root`` (sorted by name) is one object, named after its file stem.

    Args:
        root: folder of mesh files (not searched recursively).
        units: metres per model unit (0.001 for millimetre models, as BOP's).
        color: plain RGB colour for meshes without colours or a readable texture (with a warning).
        units_check: a model outside :data:`SIZE_RANGE` with ``units`` stops with an error
            (``data.units_check``); False: a warning, and the model trains as it is.
    """

    def __init__(self, root: str | Path | None, units: float = 1.0, color: tuple[int, int, int] = (180, 180, 180),
                 units_check: bool = True) -> None:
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
        self.units, self.color, self.units_check = float(units), tuple(int(c) for c in color), bool(units_check)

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
            if not SIZE_RANGE[0] <= size <= SIZE_RANGE[1]:
                msg = f"mesh {p} is {size:.3g} m across with data.units={self.units}: {_units_hint(size, self.units)}"
                if self.units_check:
                    raise ValueError(f"{msg}; data.units_check=false trains it as it is")
                warnings.warn(msg, stacklevel=2)
            m.apply_translation(-(lo + hi) / 2)
            out.append(m)
        return out
