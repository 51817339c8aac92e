"""Pictures of 6D poses: a mesh's silhouette and outline at a pose, drawn over the image.

Pure numpy and OpenCV; nothing here writes a file except :func:`save_image` (and
:func:`pose_gallery`, through it). Images are (H, W, 3) uint8 RGB, colours (r, g, b); poses are
object to camera, (3, 3) R and (3,) t in metres, OpenCV camera (x right, y down, z forward).
"""
from __future__ import annotations

import colorsys
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from tripose.data.atomic import atomic_path

#: Image file types :func:`save_image` writes.
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
#: Ground truth and prediction in :func:`pose_gallery`.
GT_COLOUR, PRED_COLOUR = (0, 255, 0), (255, 0, 255)
#: Height of a :func:`gallery` tile's caption strip (room for two lines).
CAPTION_H = 34
#: Faces with a vertex at z <= NEAR (metres) are behind the camera, or too close to project.
NEAR = 1e-6
_FONT = cv2.FONT_HERSHEY_SIMPLEX
# Secondaries and mixes first: pure red, green and blue are the axes' colours.
_PALETTE = ((255, 0, 255), (0, 255, 255), (255, 255, 0), (255, 128, 0), (128, 128, 255), (255, 0, 128),
            (128, 255, 0), (255, 255, 255))
# (Face, row) pairs per chunk of the rasteriser: bounds its memory (a few float64 arrays of this).
_CHUNK = 1 << 20


def silhouette(vertices: np.ndarray, faces: np.ndarray, K: np.ndarray, R: np.ndarray, t: np.ndarray,
               shape: tuple[int, int]) -> np.ndarray:
    """The pixels the mesh covers at pose (R, t): a pixel is in when its centre is in a face.

    ``cv2.fillPoly`` with all faces in one call cannot do this: it fills by the even-odd rule, so
    where faces overlap (a mesh's front and back, folds) it leaves holes. Here each face is cut
    into its rows' spans of pixel centres, all faces at once, and a pixel is in when any span
    covers it (counted by a running sum along each row): the work grows with the faces' heights
    in pixels, not their areas. Faces with a vertex behind the camera are skipped.

    Args:
        vertices: (V, 3) metres, object frame; faces: (F, 3) vertex indices.
        K: (3, 3) intrinsics; R: (3, 3), t: (3,) object to camera.
        shape: (H, W) of the mask.

    Returns:
        (H, W) bool mask.
    """
    H, W = shape
    cam = np.asarray(vertices, np.float64) @ np.asarray(R, np.float64).T + np.asarray(t, np.float64)
    f = np.asarray(faces).T  # (3, F): row k holds the faces' k-th vertices (rows keep numpy's loops fast)
    front = cam[:, 2] > NEAR
    f = f[:, front[f[0]] & front[f[1]] & front[f[2]]]
    p = cam @ np.asarray(K, np.float64).T
    uv = p[:, :2] / np.maximum(p[:, 2:], NEAR)  # vertices behind belong to no kept face
    x, y = uv[:, 0][f], uv[:, 1][f]  # (3, F)
    # Pixel centres are at integer coordinates: the rows whose centres each face spans, on the image.
    top = np.clip(np.ceil(np.minimum(np.minimum(y[0], y[1]), y[2])), 0, H).astype(np.int64)
    bottom = np.clip(np.floor(np.maximum(np.maximum(y[0], y[1]), y[2])), -1, H - 1).astype(np.int64)
    rows = np.maximum(bottom - top + 1, 0)
    ends = np.cumsum(rows)
    edges = np.zeros(H * (W + 1), np.int64)  # +1 where a span starts, -1 after it ends, row by row
    # (face, row) pairs in chunks of about _CHUNK: a face close to the camera spans hundreds of rows.
    cuts = np.searchsorted(ends, np.arange(_CHUNK, ends[-1] if len(ends) else 0, _CHUNK))
    for i in np.split(np.arange(f.shape[1]), cuts):
        if not len(i):
            continue
        n = rows[i]
        face = np.repeat(i, n)
        row = (np.repeat(top[i] - (np.cumsum(n) - n), n) + np.arange(len(face))).astype(np.float64)
        lo, hi = np.full(len(face), np.inf), np.full(len(face), -np.inf)
        # The row crosses two of the face's edges (or meets a vertex): the span lies between.
        # An edge along the row needs no case of its own: its neighbours end at its two ends.
        for u, v in ((0, 1), (1, 2), (2, 0)):
            xu, yu, xv, yv = x[u, face], y[u, face], x[v, face], y[v, face]
            with np.errstate(divide="ignore", invalid="ignore"):  # an edge along the row: s is inf or nan, left out
                s = (row - yu) / (yv - yu)
                at = np.where((s >= 0) & (s <= 1), xu + s * (xv - xu), np.nan)
            lo, hi = np.fmin(lo, at), np.fmax(hi, at)
        x0, x1 = np.clip(np.ceil(lo), 0, W), np.clip(np.floor(hi), -1, W - 1)
        ok = x1 >= x0
        at_row = row[ok].astype(np.int64) * (W + 1)
        start, stop = at_row + x0[ok].astype(np.int64), at_row + x1[ok].astype(np.int64) + 1
        edges += np.bincount(start, minlength=len(edges)) - np.bincount(stop, minlength=len(edges))
    return np.cumsum(edges.reshape(H, W + 1), axis=1)[:, :W] > 0


def draw_pose(image: np.ndarray, K: np.ndarray, vertices: np.ndarray, faces: np.ndarray, R: np.ndarray,
              t: np.ndarray, color: tuple[int, int, int] = GT_COLOUR, axes: bool = True,
              axis_length: float | None = None, label: str | None = None, thickness: int = 2) -> np.ndarray:
    """A copy of ``image`` with the mesh's outline at pose (R, t), its axes and a label.

    The outline is the silhouette's outer contour; where the object runs past the image border,
    no line is drawn along the border. The axes x, y, z (red, green, blue) start at the object
    frame's origin. The label goes at the outline's top left, on a dark outline of its own. An
    object entirely outside the image or behind the camera draws nothing.

    Args:
        image: (H, W, 3) uint8 RGB.
        K: (3, 3) intrinsics; vertices: (V, 3) metres; faces: (F, 3); R: (3, 3), t: (3,).
        color: the outline's and label's (r, g, b).
        axes: draw the object's axes.
        axis_length: metres; None: half the mesh's largest bounding-box side.
        label: text by the outline; None: none.
        thickness: line width, pixels.

    Returns:
        (H, W, 3) uint8 RGB.
    """
    out = np.ascontiguousarray(image, np.uint8).copy()
    H, W = out.shape[:2]
    color = tuple(int(c) for c in color)
    # The silhouette on a canvas wider than the image: a border-cut silhouette's contour then
    # runs outside the image, where its line is clipped away.
    pad = thickness + 2
    Kp = np.array(K, np.float64)
    Kp[:2, 2] += pad
    mask = silhouette(vertices, faces, Kp, R, t, (H + 2 * pad, W + 2 * pad))
    if not mask[pad:-pad, pad:-pad].any():
        return out
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    cv2.drawContours(out, contours, -1, color, thickness, cv2.LINE_AA, offset=(-pad, -pad))
    if axes:
        V = np.asarray(vertices, np.float64)
        length = 0.5 * float((V.max(axis=0) - V.min(axis=0)).max()) if axis_length is None else axis_length
        _draw_axes(out, np.asarray(K, np.float64), np.asarray(R, np.float64), np.asarray(t, np.float64), length,
                   thickness)
    if label:
        x, y, _, _ = cv2.boundingRect(np.concatenate(contours))
        _label(out, label, (x - pad, y - pad), color)
    return out


def _draw_axes(img: np.ndarray, K: np.ndarray, R: np.ndarray, t: np.ndarray, length: float, thickness: int) -> None:
    """The object's x, y, z axes (red, green, blue) from its origin, each end in front of the camera."""
    ends = np.vstack([np.zeros(3), length * np.eye(3)]) @ R.T + t  # (4, 3): origin, x, y, z
    if ends[0, 2] <= NEAR:
        return
    uv = (ends[:, :2] / np.maximum(ends[:, 2:], NEAR)) @ K[:2, :2].T + K[:2, 2]
    shift = 4  # subpixel ends: short axes keep their direction
    # An end thousands of pixels out (nearly at the camera plane) would overflow OpenCV's ints.
    if (np.abs(uv[0]) > 1e5).any():
        return
    o = tuple(np.round(uv[0] * (1 << shift)).astype(int).tolist())
    for e, z, col in zip(uv[1:], ends[1:, 2], ((255, 0, 0), (0, 255, 0), (0, 0, 255))):
        if z > NEAR and (np.abs(e) <= 1e5).all():
            cv2.line(img, o, tuple(np.round(e * (1 << shift)).astype(int).tolist()), col, thickness, cv2.LINE_AA, shift)


def _text(img: np.ndarray, text: str, org: tuple[int, int], color: tuple[int, int, int], scale: float) -> None:
    """``text`` with its baseline's left end at ``org``, on a dark outline (readable on any image)."""
    # The outline is the text itself moved a pixel each way: a thicker stroke would not do, as
    # OpenCV 5 draws thicker text in a bolder, wider font, off the thin one's letters.
    x, y = org
    for dx, dy in ((-1, -1), (0, -1), (1, -1), (-1, 0), (1, 0), (-1, 1), (0, 1), (1, 1)):
        cv2.putText(img, text, (x + dx, y + dy), _FONT, scale, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, text, org, _FONT, scale, color, 1, cv2.LINE_AA)


def _label(img: np.ndarray, text: str, corner: tuple[int, int], color: tuple[int, int, int]) -> None:
    """``text`` just above ``corner`` (x, y), or below it at the image's top, kept on the image."""
    (w, h), base = cv2.getTextSize(text, _FONT, 0.5, 1)
    x, y = corner
    y = y - 4 if y - 4 - h >= 0 else y + h + 4
    x = int(np.clip(x, 0, max(img.shape[1] - w, 0)))
    y = int(np.clip(y, h, max(img.shape[0] - base, h)))
    _text(img, text, (x, y), color, 0.5)


def colours(n: int) -> list[tuple[int, int, int]]:
    """``n`` distinct bright (r, g, b) colours, none of them an axis's pure red, green or blue."""
    extra = (colorsys.hsv_to_rgb((0.83 + 0.618 * i) % 1.0, 0.8, 1.0) for i in range(max(n - len(_PALETTE), 0)))
    return [*_PALETTE[:n], *(tuple(int(round(255 * c)) for c in rgb) for rgb in extra)]


def draw_predictions(rgb: np.ndarray, K: np.ndarray, meshes: Sequence, predictions: Sequence[dict],
                     labels: Sequence[str] | None = None) -> np.ndarray:
    """A copy of ``rgb`` with each prediction's outline, axes and label drawn, each in a colour of
    its own (:func:`colours`).

    Args:
        rgb: (H, W, 3) uint8; K: (3, 3).
        meshes: meshes (``vertices``, ``faces``) by object index, metres, in the predictions' object frame.
        predictions: dicts with obj, name, R (3, 3), t (3,), and optionally refined.
        labels: one text per prediction; default its name, with " refined" where it was.
    """
    img = rgb
    for i, (d, colour) in enumerate(zip(predictions, colours(len(predictions)))):
        mesh = meshes[d["obj"]]
        label = labels[i] if labels is not None else d["name"] + (" refined" if d.get("refined") is True else "")
        img = draw_pose(img, K, mesh.vertices, mesh.faces, np.asarray(d["R"]), np.asarray(d["t"]), colour, label=label)
    return img


def _window(box: Sequence[float], margin: float) -> tuple[int, int, int]:
    """The square crop around ``box`` [x, y, w, h]: its top-left pixel (x0, y0) and side."""
    x, y, w, h = (float(v) for v in box)
    if w <= 0 or h <= 0:
        raise ValueError(f"box {list(box)} is [x, y, width, height] with a positive width and height")
    side = max(int(round(max(w, h) * (1 + 2 * margin))), 1)
    return int(round(x + (w - side) / 2)), int(round(y + (h - side) / 2)), side


def crop_around(image: np.ndarray, box: Sequence[float], margin: float = 0.3, size: int = 160) -> np.ndarray:
    """The square around ``box``, resized to ``size``; black where it leaves the image.

    Args:
        image: (H, W, 3) uint8.
        box: [x, y, w, h] pixels; margin: added on each side, a fraction of the box's larger side.
        size: the crop's side, pixels.

    Returns:
        (size, size, 3) uint8, centred on the box.
    """
    x0, y0, s = _window(box, margin)
    H, W = image.shape[:2]
    out = np.zeros((s, s, *image.shape[2:]), image.dtype)
    xa, ya, xb, yb = max(x0, 0), max(y0, 0), min(x0 + s, W), min(y0 + s, H)
    if xb > xa and yb > ya:
        out[ya - y0: yb - y0, xa - x0: xb - x0] = image[ya:yb, xa:xb]
    return cv2.resize(out, (size, size), interpolation=cv2.INTER_AREA if s > size else cv2.INTER_LINEAR)


def crop_intrinsics(K: np.ndarray, box: Sequence[float], margin: float = 0.3, size: int = 160) -> np.ndarray:
    """(3, 3) intrinsics of :func:`crop_around`'s crop: drawing with them draws in the crop."""
    x0, y0, s = _window(box, margin)
    f = size / s
    # cv2.resize maps pixel centres: crop pixel d samples image pixel x0 + (d + 0.5) / f - 0.5.
    A = np.array([[f, 0, f * (0.5 - x0) - 0.5], [0, f, f * (0.5 - y0) - 0.5], [0, 0, 1]])
    return A @ np.asarray(K, np.float64)


def gallery(tiles: Sequence[tuple[np.ndarray, str]], columns: int) -> np.ndarray:
    """A grid of equal-size tiles, each with its caption under it on a dark strip.

    Args:
        tiles: (image (h, w, 3) uint8 RGB, caption of one or two lines split by ``\\n``), row by row.
        columns: tiles per row (fewer when there are fewer tiles).

    Returns:
        (rows * (h + CAPTION_H), min(columns, len(tiles)) * w, 3) uint8 RGB; empty cells black.
    """
    if not tiles:
        raise ValueError("gallery: no tiles")
    if columns < 1:
        raise ValueError(f"gallery: columns={columns}, needs at least 1")
    h, w = tiles[0][0].shape[:2]
    cols = min(columns, len(tiles))
    rows = -(-len(tiles) // cols)
    grid = np.zeros((rows * (h + CAPTION_H), cols * w, 3), np.uint8)
    for n, (img, caption) in enumerate(tiles):
        if img.shape != (h, w, 3) or img.dtype != np.uint8:
            raise ValueError(f"gallery: tile {n} is {img.dtype} {img.shape}, the first is uint8 {(h, w, 3)}")
        lines = caption.split("\n") if caption else []
        if len(lines) > 2:
            raise ValueError(f"gallery: tile {n}'s caption has {len(lines)} lines, at most 2 fit: {caption!r}")
        y, x = n // cols * (h + CAPTION_H), n % cols * w
        grid[y: y + h, x: x + w] = img
        grid[y + h: y + h + CAPTION_H, x: x + w] = 32
        for i, line in enumerate(lines):
            tw = cv2.getTextSize(line, _FONT, 0.42, 1)[0][0]
            scale = 0.42 * min(1.0, (w - 6) / max(tw, 1))  # a long line shrinks to the tile's width
            _text(grid, line, (x + 3, y + h + 14 + 15 * i), (235, 235, 235), scale)
    return grid


def check_image_path(path: str | Path) -> Path:
    """``path`` as a Path; a ValueError naming it unless it ends in .png, .jpg or .jpeg."""
    suffix = Path(path).suffix.lower()
    if suffix not in IMAGE_SUFFIXES:
        raise ValueError(f"{path}: images are written as {', '.join(IMAGE_SUFFIXES)}, not "
                         f"{suffix or 'a name without an extension'}")
    return Path(path)


def save_image(rgb: np.ndarray, path: str | Path) -> Path:
    """Writes (H, W, 3) uint8 RGB as a PNG or JPEG (by ``path``'s extension), atomically; the folder
    is created. Returns ``path``."""
    path = check_image_path(path)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValueError(f"{path}: save_image takes an (H, W, 3) uint8 RGB image, got {rgb.dtype} {rgb.shape}")
    with atomic_path(path, suffix=path.suffix) as tmp:  # OpenCV picks the format by the extension
        if not cv2.imwrite(str(tmp), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)):
            raise OSError(f"cannot write {path}")
    return path


ENTRY_KEYS = ("rgb", "K", "vertices", "faces", "box", "R_gt", "t_gt", "R_pred", "t_pred", "caption")


def pose_gallery(entries: Sequence[dict], path: str | Path, title: str | None = None, columns: int = 4,
                 size: int = 160) -> Path:
    """Ground truth (green outline) against prediction (magenta outline and axes), a tile per entry.

    Each tile is :func:`crop_around` the entry's box, the outlines drawn in the crop (lines keep
    their width whatever the box's size).

    Args:
        entries: dicts with :data:`ENTRY_KEYS`: rgb (H, W, 3) uint8, K (3, 3), vertices (V, 3) metres,
            faces (F, 3), box [x, y, w, h], R_gt / R_pred (3, 3), t_gt / t_pred (3,), caption (str).
        path: the image file (.png, .jpg); title: a line above the grid.
        columns: tiles per row; size: a tile's side, pixels.

    Returns:
        ``path``.
    """
    path = check_image_path(path)
    tiles = []
    for n, e in enumerate(entries):
        missing = [k for k in ENTRY_KEYS if k not in e]
        if missing:
            raise ValueError(f"pose_gallery: entry {n} lacks {', '.join(missing)}")
        K = crop_intrinsics(e["K"], e["box"], size=size)
        tile = crop_around(e["rgb"], e["box"], size=size)
        tile = draw_pose(tile, K, e["vertices"], e["faces"], e["R_gt"], e["t_gt"], GT_COLOUR, axes=False)
        tile = draw_pose(tile, K, e["vertices"], e["faces"], e["R_pred"], e["t_pred"], PRED_COLOUR, axes=True)
        tiles.append((tile, e["caption"]))
    grid = gallery(tiles, columns)
    if title:
        head = np.full((28, grid.shape[1], 3), 32, np.uint8)
        _text(head, title, (6, 19), (255, 255, 255), 0.55)
        grid = np.vstack([head, grid])
    return save_image(grid, path)
