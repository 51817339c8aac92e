"""Cameras in the OpenCV convention (x right, y down, z forward); poses are object-to-camera."""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

#: LineMOD / LM-O colour camera (BOP ``scene_camera.json``), 640 x 480.
LINEMOD_K = np.array([[572.4114, 0.0, 325.2611], [0.0, 573.57043, 242.04899], [0.0, 0.0, 1.0]])
LINEMOD_SIZE = (640, 480)  # (width, height)


def look_at_rotation(viewpoint: np.ndarray, inplane: float = 0.0) -> np.ndarray:
    """Object-to-camera rotation of a camera on ``viewpoint`` looking at the object origin.

    The camera's "up" is the object's +z, projected onto the image plane (image y points down,
    so y_cam = -up); top views, where +z is the viewing direction, fall back to the object's +y.
    ``inplane`` then rolls the camera about its optical axis (positive = the image content turns
    clockwise on screen, as rotating the camera counter-clockwise).

    Args:
        viewpoint: (3,) unit vector from the object to the camera, object frame.
        inplane: in-plane angle in radians.

    Returns:
        (3, 3) rotation R with x_cam = R @ x_obj + t.
    """
    v = np.asarray(viewpoint, np.float64)
    v = v / np.linalg.norm(v)
    z = -v
    up = np.array([0.0, 0.0, 1.0])
    if abs(np.dot(up, z)) > 0.999:
        up = np.array([0.0, 1.0, 0.0])
    y = -(up - np.dot(up, z) * z)
    y /= np.linalg.norm(y)
    x = np.cross(y, z)
    R = np.stack([x, y, z])
    return inplane_rotation(inplane) @ R


def inplane_rotation(angle: float) -> np.ndarray:
    """Rotation about the camera's optical axis (z) by ``angle`` radians; (3, 3)."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def crop_intrinsics(K: np.ndarray, center: np.ndarray, half: float, size: int) -> np.ndarray:
    """Intrinsics of the square window ``center +- half`` pixels of ``K``'s image, resized to ``size``.

    Rendering with these intrinsics gives exactly the crop-and-resize of a full-frame render,
    without rendering the pixels that would be thrown away.

    Args:
        K: (3, 3) intrinsics of the full image.
        center: (2,) window centre in pixels (u, v).
        half: half the window side in pixels.
        size: output side in pixels.

    Returns:
        (3, 3) intrinsics of the cropped, resized image.
    """
    s = size / (2.0 * half)
    x0, y0 = center[0] - half, center[1] - half
    # Pixel i covers [i - 0.5, i + 0.5]; the window's left edge x0 lands on the crop's -0.5.
    return np.array(
        [
            [K[0, 0] * s, K[0, 1] * s, (K[0, 2] - x0) * s - 0.5],
            [0.0, K[1, 1] * s, (K[1, 2] - y0) * s - 0.5],
            [0.0, 0.0, 1.0],
        ]
    )


def project(K: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Projects camera-frame points to pixels. points (N, 3) -> (N, 2)."""
    p = np.asarray(points, np.float64) @ K.T
    return p[:, :2] / p[:, 2:3]


def ray_to_axis_rotation(center: np.ndarray) -> np.ndarray:
    """The smallest camera rotation that puts ``center`` on the optical axis; (3, 3).

    An off-axis object is seen along the ray through its centre, so its crop looks like an
    on-axis template of the pose ``Rc @ R``, not ``R``. Rotating a camera about its own centre
    maps its image by the homography ``K Rc K^-1``, which makes the correction exact.

    Args:
        center: (3,) point in the camera frame (z > 0).

    Returns:
        Rc with ``Rc @ center = (0, 0, |center|)``.
    """
    r = np.asarray(center, np.float64) / np.linalg.norm(center)
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(r, z)
    s, c = np.linalg.norm(axis), float(np.dot(r, z))
    if s < 1e-12:
        return np.eye(3)
    k = axis / s
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    # Rodrigues with sin = s, cos = c.
    return np.eye(3) + s * kx + (1 - c) * (kx @ kx)


def translation_from_template(Rc: np.ndarray, focal: float, template_centre: np.ndarray, template_focal: float) -> np.ndarray:
    """The object centre in the camera frame, from a box crop and the template it matched.

    Box crops show the object at the same size in the patch whatever its distance, so a query
    that looks like a template has its centre at the template's offsets across the patch axis and
    at the template's depth scaled by the ratio of the two patches' focal lengths (a point X of a
    patch frame lands at ``focal * X[:2] / X[2]`` from the patch centre).

    Args:
        Rc: (3, 3) the query cut's virtual camera rotation (camera -> patch frame).
        focal: the query patch's focal length, patch pixels.
        template_centre: (3,) the template's object centre in its patch frame, metres.
        template_focal: the template patch's focal length, patch pixels.

    Returns:
        (3,) metres, in the camera frame of the query image.
    """
    c = np.asarray(template_centre, np.float64)
    return Rc.T @ np.array([c[0], c[1], c[2] * focal / float(template_focal)])


#: The forms :func:`as_intrinsics` accepts, for its messages.
INTRINSICS_FORMS = ("[fx, fy, cx, cy], a 3x3 matrix [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] "
                    "(nested lists or an array) or its 9 numbers row by row")


def as_intrinsics(K: np.ndarray | Sequence[float] | Sequence[Sequence[float]]) -> np.ndarray:
    """The (3, 3) float64 intrinsic matrix of ``K`` in any of its usual forms.

    The CLI's ``K=[fx,fy,cx,cy]`` and the API's matrix are the same camera: each entry point
    takes either, so a user who has one form does not have to rebuild the other.

    Args:
        K: [fx, fy, cx, cy] (pixels), a (3, 3) matrix (nested lists or an array), or its 9
            entries row by row.

    Returns:
        (3, 3) float64 ``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]``.

    Raises:
        ValueError: for any other shape or non-numbers (listing the accepted forms), a focal
            length that is not positive, or a last row other than [0, 0, 1] (a transposed K has
            cx, cy there).
    """
    shown = K.tolist() if isinstance(K, np.ndarray) else K
    try:
        a = np.asarray(K, np.float64)
    except (TypeError, ValueError):
        a = None
    if a is None or a.dtype != np.float64 or a.shape not in ((4,), (9,), (3, 3)) or not np.isfinite(a).all():
        raise ValueError(f"K must be [fx, fy, cx, cy], got {shown!r}: the accepted forms are {INTRINSICS_FORMS}")
    if a.shape == (4,):
        fx, fy, cx, cy = a
        a = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    a = a.reshape(3, 3)
    if not np.array_equal(a[2], [0.0, 0.0, 1.0]):
        # A transposed matrix (e.g. from a column-major file) carries cx, cy in its last row.
        hint = ": it looks transposed, give K.T" if a[2, 2] == 1 and a[0, 2] == a[1, 2] == 0 else ""
        raise ValueError(f"K's last row must be [0, 0, 1], got {a[2].tolist()}{hint} (K = {a.tolist()})")
    if not (a[0, 0] > 0 and a[1, 1] > 0):
        raise ValueError(f"K's focal lengths must be positive pixels, got fx={a[0, 0]:g}, fy={a[1, 1]:g} (K = {a.tolist()})")
    return a
