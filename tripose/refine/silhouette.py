"""The model's silhouette at a pose, without a renderer: its surface points splatted into a small
grid around their projection, with a z-buffer, and the outline of what they cover.

Drawn at a scale where neighbouring samples fall at most ``fill`` pixels apart, so that a 3x3
closing leaves no holes; the outline is then at most a working pixel (about a sample spacing)
from the true contour. Each outline point keeps the surface sample that drew it, whose 3-D
position is what the contour alignment moves.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from tripose.refine.model import RefineModel

#: Neighbouring samples at most this many working pixels apart: a 3x3 closing then fills the gaps.
FILL = 0.8
#: (25, 2) the working pixels within 2 of an outline pixel, nearest first (where the outline
#: looks for the sample that drew it).
_OFFSETS = np.array([(dx, dy) for dy in range(-2, 3) for dx in range(-2, 3)])
_OFFSETS = _OFFSETS[np.argsort(np.abs(_OFFSETS).sum(1), kind="stable")]


@dataclass
class Splat:
    """The points of a model at one pose, drawn into a working grid.

    Attributes:
        cam: (P, 3) the points in the camera frame (before the pose's translation was applied: R X).
        uv: (P, 2) their projections, image pixels (NaN behind the camera); z: (P,) their depths (metres).
        mask: (h, w) bool, the silhouette in the working grid.
        index: (h, w) int, the nearest point drawn at each working pixel (-1: none).
        origin: (2,) the image pixel (x, y) of working pixel (0, 0); scale: working pixels per image pixel.
        R: (3, 3), t: (3,) the pose; model_normals: (3, P) the points' normals in the object
            frame, as rows (:meth:`grazing`).
    """

    cam: np.ndarray
    uv: np.ndarray
    z: np.ndarray
    mask: np.ndarray
    index: np.ndarray
    origin: np.ndarray
    scale: float
    R: np.ndarray
    t: np.ndarray
    model_normals: np.ndarray

    def grazing(self) -> np.ndarray:
        """(P,) |cos| of the angle between each point's normal and its ray: 0 on the contour generator."""
        n = self.R @ self.model_normals
        X = self.cam.T + self.t[:, None]
        return np.abs((n * X).sum(0)) / np.sqrt((X * X).sum(0))

    def to_image(self, ij: np.ndarray) -> np.ndarray:
        """(N, 2) working pixels (x, y) -> image pixels."""
        return self.origin + (ij + 0.5) / self.scale - 0.5

    def to_grid(self, uv: np.ndarray) -> np.ndarray:
        """(N, 2) image pixels -> working pixels (x, y), float."""
        return (uv + 0.5 - self.origin) * self.scale - 0.5


def splat(model: RefineModel, K: np.ndarray, R: np.ndarray, t: np.ndarray, margin: int = 4,
          max_side: int = 400) -> Splat | None:
    """Splats ``model`` at pose (R, t) seen through K; None when no point lies in front of the camera.

    Args:
        model: the object's surface samples.
        K: (3, 3) intrinsics; R: (3, 3), t: (3,) object to camera, metres.
        margin: working pixels of empty border around the silhouette (room for the closing).
        max_side: the working grid's longest side at most (a very near object is drawn coarser).
    """
    # Coordinates as contiguous rows (RefineModel.points_t): the refiners splat some 30 times
    # per detection.
    Rp = R @ model.points_t  # (3, P)
    z = Rp[2] + t[2]
    front = z > 1e-6
    if not front.any():
        return None
    zf = np.where(front, z, 1.0)
    u = (Rp[0] + t[0]) / zf * K[0, 0] + K[0, 2]
    v = (Rp[1] + t[1]) / zf * K[1, 1] + K[1, 2]
    ids = np.flatnonzero(front)
    uf, vf, zs = u[ids], v[ids], z[ids]
    lo = np.array([uf.min(), vf.min()])
    hi = np.array([uf.max(), vf.max()])
    px = max(K[0, 0], K[1, 1]) * model.spacing / float(zs.mean())  # sample spacing in image pixels
    scale = min(1.0, FILL / max(px, 1e-9), max_side / max(float((hi - lo).max()), 1.0))
    origin = np.floor(lo) - margin / scale
    gx = np.floor((uf + 0.5 - origin[0]) * scale).astype(np.int64)
    gy = np.floor((vf + 0.5 - origin[1]) * scale).astype(np.int64)
    w, h = int(gx.max()) + margin + 1, int(gy.max()) + margin + 1
    # z-buffer: per working pixel the nearest point (ties: any of them).
    flat = gy * w + gx
    zbuf = np.full(h * w, np.inf)
    np.minimum.at(zbuf, flat, zs)
    near = zs <= zbuf[flat]
    index = np.full(h * w, -1, np.int64)
    index[flat[near]] = ids[near]
    index = index.reshape(h, w)
    mask = cv2.morphologyEx((index >= 0).astype(np.uint8), cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8))
    uv = np.stack([np.where(front, u, np.nan), np.where(front, v, np.nan)], 1)
    return Splat(cam=Rp.T, uv=uv, z=z, mask=mask.astype(bool), index=index, origin=origin, scale=scale,
                 R=np.asarray(R, np.float64), t=np.asarray(t, np.float64), model_normals=model.normals_t)


def outline(s: Splat, n: int = 160, smooth: int = 2) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Up to ``n`` points spread evenly along the silhouette's outer contours.

    Returns:
        idx: (n,) the surface sample nearest each outline pixel (the point the alignment moves);
        uv: (n, 2) that sample's projection, image pixels; normal: (n, 2) unit outward normals of
        the contour there (image axes). Empty arrays when the silhouette has no contour.
    """
    m = s.mask.astype(np.uint8)
    contours, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    contours = [c[:, 0, :] for c in contours if len(c) >= 8]
    empty = (np.zeros(0, np.int64), np.zeros((0, 2)), np.zeros((0, 2)))
    if not contours:
        return empty
    total = sum(len(c) for c in contours)
    pts, nrm = [], []
    for c in contours:
        k = max(1, round(n * len(c) / total))
        at = np.linspace(0, len(c), k, endpoint=False).astype(np.int64)
        # Tangent from neighbours `smooth` steps either way (a pixel chain's own steps are 45-degree noisy).
        tan = (c[(at + 2 * smooth) % len(c)] - c[(at - 2 * smooth) % len(c)]).astype(np.float64)
        nr = np.stack([tan[:, 1], -tan[:, 0]], 1)
        nr /= np.maximum(np.linalg.norm(nr, axis=1, keepdims=True), 1e-9)
        pts.append(c[at])
        nrm.append(nr)
    p, nr = np.concatenate(pts), np.concatenate(nrm)
    # Outward: the side where the mask is not (orientation of OpenCV's chains varies with the contour).
    probe = np.round(p + 2 * nr).astype(np.int64)
    hh, ww = m.shape
    inside = m[np.clip(probe[:, 1], 0, hh - 1), np.clip(probe[:, 0], 0, ww - 1)] > 0
    nr[inside] *= -1
    # The sample drawn nearest each outline pixel, within 2 working pixels (the closing fills at most 1).
    offs = _OFFSETS
    cand = p[:, None, :] + offs[None]
    cx, cy = np.clip(cand[..., 0], 0, ww - 1), np.clip(cand[..., 1], 0, hh - 1)
    ids = s.index[cy, cx]  # (n, 25)
    has = ids >= 0
    found = has.any(1)
    # Of the samples drawn there, the one nearest the contour generator (its normal square to the
    # ray): samples are random, so the one nearest the outline pixel lies on average a fraction
    # of a spacing inside the true rim, and every line would then pull the contour outward.
    graze = s.grazing()[np.maximum(ids, 0)]
    graze = np.where(has, graze + 0.05 * np.abs(offs).sum(1)[None], np.inf)
    idx = ids[np.arange(len(p)), graze.argmin(1)][found]
    if not len(idx):
        return empty
    return idx, s.uv[idx], nr[found]
