"""Colour-only refinement: the model's contour aligned with the image's foreground/background
colour statistics (region-based, after RBOT and SRT3D; written from their papers).

Each iteration draws the silhouette at the current pose (:mod:`tripose.refine.silhouette`) and
reads, along lines normal to its contour, where the pixels turn from object to surroundings: per
line, a posterior over the contour's position from the colours' P(object | colour), whose most
likely split says how far that part of the contour should move and whose spread how much to trust
it. One damped Gauss-Newton step then moves the pose so that the contour's 3-D points project
there; a step that makes the contour separate the colours worse is halved from the last pose. The
colour statistics (joint RGB histograms of the silhouette's core against a band around it) are
learnt again at the first pose of each stage; lines run coarse to fine (a wide step first, for a
start 20 degrees off, single pixels at the end).

Why regions and not edges: on LM-O's photos the strongest gradient along a search line is as
often the marker board or a neighbour as the object's edge, and trackers that take it (RAPID)
drift off even from the exact pose; the nearest edge instead did better but less than the colours
(docs/refinement.md). A colour statistic counts every pixel of the line, so a clutter edge with
the surroundings' colours on both sides does not pull.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from tripose.refine.model import RefineModel
from tripose.refine.silhouette import Splat, outline, splat

#: Coarse-to-fine schedule: (line step as a fraction of the silhouette's size, iterations).
#: The first step, size/25, lets a line of 2 x 10 samples see +-40% of the size.
SCHEDULE: tuple[tuple[float, int], ...] = ((1 / 25, 4), (1 / 50, 4), (0.0, 4))
#: Colour statistics: the object's from the silhouette eroded by CORE x its size, the
#: surroundings' from a band beyond GAP x its size, BAND x its size wide.
CORE, GAP, BAND = 0.1, 0.0, 0.2
#: Tikhonov weights on a step's rotation (per rad^2) and translation (per m^2), in the lines'
#: units (pixels^-2 x pixels^2): a contour barely constrains the distance (1 cm at 0.8 m scales a
#: 70-pixel silhouette by 0.4 pixels), so without a prior a fraction of a pixel of bias in the
#: line estimates walks the pose towards the camera by centimetres.
PRIOR = np.array([5e3, 5e3, 5e3, 5e5, 5e5, 5e5])


@dataclass
class ColourFit:
    """A refined pose and how well its contour separates the image's object and surroundings.

    Attributes:
        R: (3, 3), t: (3,) the refined pose (object to camera, metres).
        score: mean log-likelihood gain, nats per pixel, of labelling the contour lines' pixels
            object inside / surroundings outside by the refined contour rather than at chance
            (0: the contour says nothing, log 2 = 0.69: it separates perfectly). Comparable
            between hypotheses of one detection.
        lines: contour lines of the last iteration; iterations: Gauss-Newton steps taken.
    """

    R: np.ndarray
    t: np.ndarray
    score: float
    lines: int
    iterations: int


class ColourImage:
    """An image's pixels quantised for the colour histograms, shared by every hypothesis refined
    in it. ``bins`` per channel: 16 (4,096 colours) leave a few object pixels per bin at LM-O's
    sizes; finer histograms of a few thousand pixels are mostly empty."""

    def __init__(self, rgb: np.ndarray, bins: int = 16) -> None:
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise ValueError(f"rgb must be an (H, W, 3) uint8 image, got {rgb.shape} {rgb.dtype}")
        shift = 8 - int(np.log2(bins))
        if 2 ** (8 - shift) != bins:
            raise ValueError(f"bins must be a power of 2 up to 256, got {bins}")
        q = (rgb >> shift).astype(np.int32)
        self.codes = (q[..., 0] * bins + q[..., 1]) * bins + q[..., 2]
        self.n_codes = bins ** 3
        self.shape = rgb.shape[:2]


def _posterior(img: ColourImage, s: Splat) -> tuple[np.ndarray, float]:
    """(n_codes,) P(object | colour) from the pixels inside the silhouette (eroded) against a band
    around it; and the silhouette's size in image pixels (its box's larger side)."""
    h, w = img.shape
    ys, xs = np.nonzero(s.mask)
    lo, hi = s.to_image(np.stack([xs.min(0), ys.min(0)])), s.to_image(np.stack([xs.max(0), ys.max(0)]))
    size = float(max(hi - lo))
    band = max(6, int(round(BAND * size)))
    x0, y0 = (np.floor(lo) - band - 2).astype(int)
    x1, y1 = (np.ceil(hi) + band + 3).astype(int)
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
    if x1 <= x0 or y1 <= y0:
        return np.full(img.n_codes, 0.5), size
    gx, gy = np.meshgrid(np.arange(x0, x1), np.arange(y0, y1))
    g = np.floor((np.stack([gx, gy], -1) + 0.5 - s.origin) * s.scale).astype(np.int64)
    mh, mw = s.mask.shape
    on = (g[..., 0] >= 0) & (g[..., 0] < mw) & (g[..., 1] >= 0) & (g[..., 1] < mh)
    m = np.zeros(gx.shape, np.uint8)
    m[on] = s.mask[g[..., 1][on], g[..., 0][on]]
    # The object's colours from the silhouette's core, the surroundings' from beyond a gap: a
    # start pose some degrees off puts its contour band over both, and colours learnt there feed
    # back (surroundings learnt as object grow the silhouette, which learns more of them).
    core, gap = max(2, int(round(CORE * size))), max(1, int(round(GAP * size)))
    inside = cv2.distanceTransform(m, cv2.DIST_L2, 3)
    outside = cv2.distanceTransform(1 - m, cv2.DIST_L2, 3)
    fg = inside > core
    if fg.sum() < 10:  # a thin object: its core is its contour's inside
        fg = inside > 2
    bg = (outside > gap) & (outside <= band)
    codes = img.codes[y0:y1, x0:x1]
    hf = np.bincount(codes[fg], minlength=img.n_codes).astype(np.float64)
    hb = np.bincount(codes[bg], minlength=img.n_codes).astype(np.float64)
    if hf.sum() < 10 or hb.sum() < 10:
        return np.full(img.n_codes, 0.5), size
    # Equal priors: each histogram normalised by its own count, so the band's width does not
    # bias the posterior; a small floor keeps unseen colours near 0.5 rather than certain.
    pf, pb = hf / hf.sum(), hb / hb.sum()
    eps = 0.5 / min(hf.sum(), hb.sum())
    return (pf + eps) / (pf + pb + 2 * eps), size


def _line_probabilities(img: ColourImage, post: np.ndarray, uv: np.ndarray, normal: np.ndarray,
                        step: float, half: int) -> np.ndarray:
    """(n, 2 * half) P(object) at the samples along each line, offsets (j + 0.5) * step for
    j = -half .. half - 1 from the contour point (negative: inside); 0.5 off the image."""
    h, w = img.shape
    j = np.arange(-half, half) + 0.5
    p = uv[:, None, :] + (j * step)[None, :, None] * normal[:, None, :]
    x, y = np.round(p[..., 0]).astype(np.int64), np.round(p[..., 1]).astype(np.int64)
    ok = (x >= 0) & (x < w) & (y >= 0) & (y < h)
    out = np.full(x.shape, 0.5)
    out[ok] = post[img.codes[y[ok], x[ok]]]
    return np.clip(out, 1e-3, 1 - 1e-3)


def _contour_shift(p: np.ndarray, step: float, tau: float) -> tuple[np.ndarray, np.ndarray]:
    """Per line, the most likely position (pixels, outward positive) of the contour and the spread of
    the posterior about it: the likelihood of each split of the line into object (before) and
    surroundings (after), tempered by ``tau`` (neighbouring pixels are not independent evidence)."""
    n, m = p.shape
    lf, lb = np.log(p), np.log1p(-p)
    # split k (k = 0..m): samples < k object, >= k surroundings.
    cf = np.concatenate([np.zeros((n, 1)), np.cumsum(lf, 1)], 1)
    cb = np.concatenate([np.zeros((n, 1)), np.cumsum(lb, 1)], 1)
    ll = cf + (cb[:, -1:] - cb)
    ll = (ll - ll.max(1, keepdims=True)) / tau
    pk = np.exp(ll)
    pk /= pk.sum(1, keepdims=True)
    off = (np.arange(m + 1) - m / 2) * step  # split k sits between samples k-1 and k
    # The most likely split, not the mean: where one side's colours are certain and the other's
    # only likely (an object among surroundings of mixed colours), the posterior's tail runs
    # long on the uncertain side, and its mean sat 1-2 pixels out on clean renders at the true pose.
    best = ll.argmax(1)
    # Sub-sample: a parabola through the log-posterior at the best split and its neighbours.
    i = np.clip(best, 1, m - 1)
    r = np.arange(n)
    a, b, c = ll[r, i - 1], ll[r, i], ll[r, i + 1]
    den = a - 2 * b + c
    frac = np.where(den < -1e-9, 0.5 * (a - c) / np.where(den < -1e-9, den, -1.0), 0.0)
    mode = off[i] + np.clip(frac, -0.5, 0.5) * step
    var = (pk * (off[None] - mode[:, None]) ** 2).sum(1)
    return mode, var + step ** 2 / 12


def _jacobian(cam: np.ndarray, t: np.ndarray, K: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """(n, 6) derivative of each contour point's projection along its normal with respect to a
    small motion (w, v): X -> X + w x (R X) + v, rotating about the object's centre."""
    X = cam + t
    fx, fy = K[0, 0], K[1, 1]
    z = X[:, 2]
    # d(u, v)/dX, (n, 2, 3)
    Jp = np.zeros((len(X), 2, 3))
    Jp[:, 0, 0], Jp[:, 0, 2] = fx / z, -fx * X[:, 0] / z ** 2
    Jp[:, 1, 1], Jp[:, 1, 2] = fy / z, -fy * X[:, 1] / z ** 2
    g = np.einsum("ni,nij->nj", normal, Jp)  # (n, 3): d(n . uv)/dX
    # dX/dw = -[R X]_x, so g . (w x c) = w . (c x g)
    return np.concatenate([np.cross(cam, g), g], 1)


def _score(p: np.ndarray) -> float:
    """Mean log-likelihood gain over chance of the labelling at offset 0 (see :class:`ColourFit`)."""
    half = p.shape[1] // 2
    lab = np.concatenate([np.log(p[:, :half]), np.log1p(-p[:, half:])], 1)
    return float(np.mean(lab) + np.log(2.0))


def refine_colour(model: RefineModel, image: ColourImage, K: np.ndarray, R: np.ndarray, t: np.ndarray,
                  schedule: Sequence[tuple[float, int]] = SCHEDULE, lines: int = 160, half: int = 10,
                  tau: float = 4.0, damping: float = 0.2, prior: np.ndarray = PRIOR) -> ColourFit:
    """Refines a pose against an image's colours.

    Args:
        model: the object's surface samples.
        image: the image's quantised colours (:class:`ColourImage`).
        K: (3, 3) intrinsics; R: (3, 3), t: (3,) the start pose, object to camera (metres).
        schedule: (line step as a fraction of the silhouette's size, iterations) pairs, coarse
            to fine; a step of 0 means one pixel.
        lines: contour lines per iteration; half: samples on either side of the contour.
        tau: how many pixels of a line count as one independent observation.
        damping: Levenberg-Marquardt weight on the normal equations' diagonal (1: each step
            moves about half-way), which keeps a step from overshooting on a few confident lines.
        prior: (6,) Tikhonov weights on a step's rotation and translation (:data:`PRIOR`).

    Returns:
        The refined pose and its score; the start pose with score -inf when its silhouette has
        no contour in the image (behind the camera, or entirely outside).
    """
    R, t = np.asarray(R, np.float64).copy(), np.asarray(t, np.float64).copy()
    done, kept = 0, None  # kept: (energy, R, t, step) of the last pose that did not get worse
    for frac, its in schedule:
        post = None  # the colour statistics, learnt again at each stage's first pose
        for _ in range(its):
            s = splat(model, K, R, t)
            if s is None:
                return ColourFit(R, t, -np.inf, 0, done)
            idx, uv, nrm = outline(s, lines)
            if len(idx) < 12:
                return ColourFit(R, t, -np.inf, len(idx), done)
            if post is None:
                post, size = _posterior(image, s)
                kept = None  # energies under other statistics do not compare
            energy = _score(_line_probabilities(image, post, uv, nrm, 1.0, half))
            done += 1
            if kept is not None and energy < kept[0] - 1e-3:
                # The step made the contour separate worse: back to the last pose, half the step.
                _, R0, t0, xi = kept
                xi = xi / 2
                kept = (kept[0], R0, t0, xi)
                R, t = cv2.Rodrigues(xi[:3])[0] @ R0, t0 + xi[3:]
                continue
            step = max(1.0, frac * size)
            p = _line_probabilities(image, post, uv, nrm, step, half)
            mode, var = _contour_shift(p, step, tau)
            # A line whose best split is at its end found no contour within its reach.
            wgt = np.where(np.abs(mode) < 0.8 * half * step, 1.0 / var, 0.0)
            if (wgt > 0).sum() < 12:
                break
            J = _jacobian(s.cam[idx], t, K, nrm)
            A = (J * wgt[:, None]).T @ J
            b = (J * wgt[:, None]).T @ mode
            A += damping * np.diag(np.diag(A)) + np.diag(prior)
            xi = np.linalg.solve(A, b)
            kept = (energy, R, t, xi)
            R, t = cv2.Rodrigues(xi[:3])[0] @ R, t + xi[3:]
    fit = _final(model, image, K, R, t, lines, half, done)
    if kept is not None and fit.score < kept[0]:  # the last step made it worse
        return ColourFit(kept[1], kept[2], kept[0], fit.lines, done)
    return fit


def _final(model: RefineModel, image: ColourImage, K: np.ndarray, R: np.ndarray, t: np.ndarray,
           lines: int, half: int, done: int) -> ColourFit:
    """The fit at (R, t) with its score (-inf when the silhouette has no contour in the image)."""
    s = splat(model, K, R, t)
    if s is None:
        return ColourFit(R, t, -np.inf, 0, done)
    idx, uv, nrm = outline(s, lines)
    if len(idx) < 12:
        return ColourFit(R, t, -np.inf, len(idx), done)
    post, _ = _posterior(image, s)
    return ColourFit(R, t, _score(_line_probabilities(image, post, uv, nrm, 1.0, half)), len(idx), done)
