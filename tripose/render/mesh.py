"""Meshes for rendering: units, colours, textures."""
from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import trimesh


def load_mesh(path: str | Path, scale: float = 1.0, color: tuple[int, int, int] = (180, 180, 180)) -> trimesh.Trimesh:
    """Loads a PLY/OBJ/glTF mesh in metres, keeping vertex colours or textures.

    Args:
        path: mesh file.
        scale: factor to metres (0.001 for millimetre meshes such as BOP's).
        color: plain RGB colour used when the mesh has neither colours nor a readable texture.

    Returns:
        The mesh, scaled to metres.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"mesh file not found: {path}")
    try:
        mesh = trimesh.load(path, force="mesh", process=False)
    except Exception as e:  # trimesh raises many types; name the file in every case
        raise ValueError(f"could not read mesh {path}: {e}") from e
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ValueError(f"mesh {path} has no triangles")
    bad = ~np.isfinite(mesh.vertices).all(axis=1)
    if bad.any():  # would render nothing, or garbage, and make every size check read NaN
        raise ValueError(f"mesh {path} has {int(bad.sum())} vertices with non-finite (NaN/inf) coordinates")
    mesh.apply_scale(scale)
    visual = mesh.visual
    if isinstance(visual, trimesh.visual.TextureVisuals):
        material = getattr(visual, "material", None)
        image = getattr(material, "image", None) or getattr(material, "baseColorTexture", None)
        if image is None or visual.uv is None or _missing_texture_file(path):
            warnings.warn(f"mesh {path}: texture missing, using a plain colour", stacklevel=2)
            mesh.visual = trimesh.visual.ColorVisuals(mesh, vertex_colors=np.tile([*color, 255], (len(mesh.vertices), 1)))
    elif not visual.defined:
        warnings.warn(f"mesh {path}: no colours or texture, using a plain colour {tuple(color)}", stacklevel=2)
        mesh.visual = trimesh.visual.ColorVisuals(mesh, vertex_colors=np.tile([*color, 255], (len(mesh.vertices), 1)))
    return mesh


def _missing_texture_file(path: Path) -> bool:
    """Whether a PLY names a texture file that is not there.

    trimesh logs the missing file and substitutes a tiny placeholder image instead of failing,
    so the header itself is checked (``comment TextureFile <name>``, as BOP and MeshLab write).
    """
    if path.suffix.lower() != ".ply":
        return False
    with open(path, "rb") as f:
        for raw in f:
            line = raw.decode("latin-1").strip()
            if line.startswith("comment TextureFile"):
                name = line.split(None, 2)[2] if len(line.split(None, 2)) > 2 else ""
                return not (path.parent / name).is_file()
            if line == "end_header":
                return False
    return False
