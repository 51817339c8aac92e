"""Where a patch's window lies in a view: around the object's 3D centre, or on a detection box.

Two crop modes (``data.crop``):

- ``centre``: the cube of side ``patch.cube`` around the object's 3D centre, seen along the ray
  through that centre (the paper's patches; needs the centre's position, i.e. depth or ground
  truth).
- ``box``: a square window of ``patch.box_scale`` times the larger side of a 2D detection box,
  seen along the ray through the box centre. This is what a colour-only user can cut: a
  detector gives the box, nothing gives the distance. Rendered templates and training views are
  cut the same way, from the box of their rendered silhouette, so every patch shows its object at
  the same scale whatever its distance.

Either way the image is first turned by the virtual camera rotation ``Rc`` that puts the
window's ray on the optical axis (an exact homography), so a patch of an off-axis object looks
like an on-axis view of the pose ``Rc @ R``: the pose every patch stores.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from tripose.data.patches import RawPatch, extract
from tripose.data.view import View
from tripose.geometry.camera import ray_to_axis_rotation

#: Crop modes (``data.crop``); ``auto`` resolves to ``box`` for colour-only channel sets.
CROPS = ("centre", "box")


def check_crop(crop: str, allow_auto: bool = False) -> str:
    """``crop`` when it is a crop mode (or ``auto`` where allowed), else a ValueError naming
    ``data.crop`` and its valid choices."""
    if crop not in CROPS and not (allow_auto and crop == "auto"):
        raise ValueError(f"data.crop must be one of {['auto', *CROPS]}, got {crop!r}")
    return crop


def resolve_crop(crop: str, needs_depth: bool) -> str:
    """The crop mode for ``data.crop``: ``auto`` is ``box`` when no channel needs depth (a
    colour-only user has a box, not a distance), else ``centre``.

    Raises:
        ValueError: naming ``data.crop`` and its valid choices.
    """
    if check_crop(crop, allow_auto=True) == "auto":
        return "centre" if needs_depth else "box"
    return crop


def mask_box(mask: np.ndarray) -> list[float] | None:
    """The box [x, y, w, h] of a mask's pixels in BOP's convention (x, y the first column and
    row, w, h in pixels), or None when the mask is empty.

    Args:
        mask: (H, W) bool.
    """
    cols, rows = np.flatnonzero(mask.any(axis=0)), np.flatnonzero(mask.any(axis=1))
    if len(cols) == 0:
        return None
    return [float(cols[0]), float(rows[0]), float(cols[-1] - cols[0] + 1), float(rows[-1] - rows[0] + 1)]


@dataclass
class Cut:
    """A patch and where it came from.

    Attributes:
        patch: the raw patch.
        Rc: (3, 3) virtual camera rotation applied before cutting: a pose R in the view is
            ``Rc @ R`` in the patch.
        centre: (3,) object centre in the patch's (rotated) camera frame, metres.
        focal: focal length of the patch's camera in patch pixels (its principal point is the
            patch centre), so a point X of that frame lands at ``focal * X[:2] / X[2]`` from it.
    """

    patch: RawPatch
    Rc: np.ndarray
    centre: np.ndarray
    focal: float


def cut_centre(view: View, centre: np.ndarray, cube: float, size: int) -> Cut:
    """The cube of side ``cube`` around the 3D ``centre`` (camera frame, metres), seen along its ray."""
    centre = np.asarray(centre, np.float64)
    Rc = ray_to_axis_rotation(centre)
    on_axis = np.allclose(Rc, np.eye(3))
    p = extract(view, centre, cube, size, rotate=None if on_axis else Rc)
    c = Rc @ centre
    return Cut(p, Rc, c, size * float(c[2]) / cube)


def box_window(K: np.ndarray, box: Sequence[float], distance: float, box_scale: float) -> tuple[np.ndarray, np.ndarray, float]:
    """The window of a box crop.

    Args:
        K: (3, 3) intrinsics; box: [x, y, w, h] pixels (BOP convention: pixel centres at
            integers, the box spans [x - 0.5, x + w - 0.5]).
        distance: metres from the camera along the box centre's ray to the depth-normalisation
            cube's centre (any positive value for colour-only patches).
        box_scale: window side over the box's larger side.

    Returns:
        (point (3,) on the ray at ``distance``, Rc (3, 3) that puts the ray on the axis, half
        side of the window in pixels of the rotated image).
    """
    x, y, w, h = (float(b) for b in box)
    K = np.asarray(K, np.float64)
    Kinv = np.linalg.inv(K)
    ray = Kinv @ np.array([x + (w - 1) / 2, y + (h - 1) / 2, 1.0])
    point = ray / np.linalg.norm(ray) * distance
    Rc = ray_to_axis_rotation(point)
    # The box's sides measured in the turned image, between the midpoints of opposite edges (an
    # off-axis box shrinks by up to ~cos of its angle; the turned corners' bounds would overstate
    # the silhouette, which touches each edge of its box, not the corners).
    lo_u, hi_u, lo_v, hi_v, cu, cv = x - 0.5, x + w - 0.5, y - 0.5, y + h - 0.5, x + (w - 1) / 2, y + (h - 1) / 2
    mids = np.array([[lo_u, hi_u, cu, cu], [cv, cv, lo_v, hi_v], [1.0, 1.0, 1.0, 1.0]])
    turned = K @ Rc @ Kinv @ mids
    uv = turned[:2] / turned[2]
    side = max(float(np.hypot(*(uv[:, 1] - uv[:, 0]))), float(np.hypot(*(uv[:, 3] - uv[:, 2]))))
    return point, Rc, box_scale * float(side) / 2


def cut_box(
    view: View, box: Sequence[float], distance: float, cube: float, size: int, box_scale: float,
    centre: np.ndarray | None = None,
) -> Cut:
    """A square window of ``box_scale`` times the box's larger side around the box centre.

    Args:
        view: the image; box: [x, y, w, h] in its pixels (see :func:`box_window`).
        distance: metres along the box centre's ray to the centre of the cube that depth is
            normalised in (the object's distance when known).
        cube: the depth-normalisation cube's side, metres.
        size: patch side, pixels.
        box_scale: window side over the box's larger side.
        centre: the object's 3D centre (camera frame, metres) when known, for ``Cut.centre``;
            else the point on the ray at ``distance``.
    """
    if box[2] <= 0 or box[3] <= 0:
        raise ValueError(f"box {list(box)} has no area")
    point, Rc, half = box_window(view.K, box, distance, box_scale)
    p = extract(view, point, cube, size, rotate=Rc, half=half)
    c = Rc @ (point if centre is None else np.asarray(centre, np.float64))
    return Cut(p, Rc, c, size * float(view.K[0, 0]) / (2 * half))
