"""Viewpoint sampling: icosphere vertices on the upper hemisphere (or the whole sphere) and
in-plane angles.

The paper's objects stand on a table: their model frame's +z is up and the camera sees them from
above. A user's model file may have another up axis (glTF is y-up by its standard; scans come in
any frame) or no "up" at all. The view range (``views.hemisphere``) and the up axis
(``data.up_axis``) say which part of the view sphere the templates and training views cover;
every rotation stays in the model file's own frame.
"""
from __future__ import annotations

import numpy as np
import trimesh

#: The view ranges: ``upper``, the viewpoints on the up axis' side (equator included); ``full``, all.
HEMISPHERES = ("upper", "full")

#: The up axes a model frame may have, as ``data.up_axis`` names them.
UP_AXES = {"z": (0, 0, 1), "-z": (0, 0, -1), "y": (0, 1, 0), "-y": (0, -1, 0), "x": (1, 0, 0), "-x": (-1, 0, 0)}


def check_view_range(hemisphere: str, up_axis: str) -> None:
    """Raises ValueError naming the key of a view range or up axis that does not exist."""
    if hemisphere not in HEMISPHERES:
        raise ValueError(f"views.hemisphere must be one of {list(HEMISPHERES)} (upper: seen from the up axis' side; "
                         f"full: from every side), got {hemisphere!r}")
    if up_axis not in UP_AXES:
        raise ValueError(f"data.up_axis must be one of {list(UP_AXES)} (the model frame's axis that points up), "
                         f"got {up_axis!r}")


def up_rotation(up_axis: str = "z") -> np.ndarray:
    """The rotation U that turns +z onto the model frame's up axis; (3, 3).

    Views are sampled about +z and a rotation R of that frame becomes ``R @ U.T`` in the model's:
    the camera then sees the model from the same side of its own up axis, with that axis up in
    the image. For ``z`` it is the identity, so the paper's datasets keep their rotations.
    """
    check_view_range("upper", up_axis)
    u = np.asarray(UP_AXES[up_axis], np.float64)
    if u[2] == 1:
        return np.eye(3)
    if u[2] == -1:  # half a turn about x
        return np.diag([1.0, -1.0, -1.0])
    # A quarter turn about the axis z x u takes z onto u.
    a = np.cross([0.0, 0.0, 1.0], u)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + K + K @ K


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


def hemisphere_viewpoints(level: int, hemisphere: str = "upper") -> np.ndarray:
    """Icosphere viewpoints at a subdivision level, about +z: the upper half (z >= 0) or all of
    them (``hemisphere="full"``); (V', 3)."""
    check_view_range(hemisphere, "z")
    v = icosphere_vertices(level)
    return upper_hemisphere(v) if hemisphere == "upper" else v


def inplane_angles(max_deg: float = 45.0, step_deg: float = 15.0) -> np.ndarray:
    """The in-plane rotation set, -max..max in steps, in radians (7 angles by default)."""
    if step_deg <= 0:
        raise ValueError(f"in-plane step must be > 0, got {step_deg}")
    n = int(round(max_deg / step_deg))
    return np.deg2rad(np.arange(-n, n + 1) * step_deg)


def random_hemisphere_viewpoints(n: int, rng: np.random.Generator, hemisphere: str = "upper") -> np.ndarray:
    """Uniform random unit vectors on the upper hemisphere (z >= 0), or on the whole sphere; (n, 3)."""
    check_view_range(hemisphere, "z")
    v = rng.normal(size=(n, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    if hemisphere == "upper":
        v[:, 2] = np.abs(v[:, 2])
    return v


def coverage_line(hemisphere: str, up_axis: str, db_viewpoints: int, inplane: int) -> str:
    """The one line a training logs about the part of each object's view sphere it covers."""
    if hemisphere == "full":
        where = f"the whole view sphere of each object (model frame, {up_axis} up in the image)"
        unseen = "every side is covered"
    else:
        where = f"the upper half of each object's view sphere: seen from its model frame's +{up_axis.lstrip('-')} side" \
            if not up_axis.startswith("-") else f"the upper half of each object's view sphere: seen from its {up_axis} side"
        unseen = ("a view from the other side is not recognised (views.hemisphere=full covers it; data.up_axis "
                  "names the model frame's up axis)")
    return f"views: {where}, {db_viewpoints} template viewpoints x {inplane} in-plane angles; {unseen}"
