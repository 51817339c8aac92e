"""RGB-D refinement: the model's visible surface pulled onto the measured depth by ICP.

Robust point-to-plane ICP with projective data association, as RGB-D trackers do it: at the
current pose the model points the camera sees (those the splat's z-buffer keeps, facing the
camera) are projected into the depth image, the depth at their nearest pixel is back-projected
to a scene point, and the pose moves each model point towards the model's own tangent plane
through that scene point. The plane is the MODEL's (its normal rotated with the pose), so the
depth image needs no normals of its own: one gather per iteration and a 6x6 solve.

Pairs are rejected where the depth is missing, the pixel is outside the image, or the scene
point is further than a threshold from the model point: the scene much nearer is an occluder in
front, much further is background seen where the pose puts the object. The threshold starts at
``max_distance`` and shrinks with the distances of the pairs it kept and the steps it takes, to
a floor of a few noise levels of a Kinect-like sensor at the object's depth, so that a coarse
start can still find its pairs and the final fit ignores what is not the object. The kept pairs
are weighted by Tukey's biweight on their residual along the ray.

Projective pairs are blind to a sideways error but through the surface's slopes, so before ICP
the start is slid sideways (and in depth) over a grid of image offsets to where most visible
points find their depth.

What depth alone cannot do: slide a flat face along itself (a box seen with fewer than three
faces keeps its error along them), or turn a smooth blob about its axes of near-symmetry more
precisely than the sensor's noise allows; the silhouette and colour constrain those directions.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tripose.refine.model import RefineModel
from tripose.refine.silhouette import splat

#: The threshold's lower bound, metres, whatever the sensor's noise.
MIN_DISTANCE = 0.003
#: The threshold's floor is this many noise sigmas of :func:`depth_sigma` at the object's depth.
NOISE_SIGMAS = 4.0
#: Each iteration's threshold is the larger of SPREAD times the median distance of the pairs the
#: last one kept and STEP_K times the distance its update moved the surface, and never more
#: than the last one's: it stays wide while the pose is far or still moving, and comes down to
#: the floor as it converges. (A fixed shrink per iteration reached the floor while some starts
#: were still a centimetre off; with Tukey weights vanishing at the threshold, each step could
#: then move the surface only a few millimetres, and 15 iterations left 1 start in 8 short.)
SPREAD, STEP_K = 3.0, 6.0
#: Tikhonov damping, relative to the mean diagonal of the (rotation-scaled) normal equations:
#: keeps a near-degenerate fit (a flat face seen alone) from running along its null space.
DAMPING = 1e-6
#: Residuals are divided by the cosine between the normal and the ray, but by no less than this.
COS_CAP = 0.3
#: Visibility (a splat, the costliest step) is recomputed once the surface has moved this many
#: pixels since it was last (points near the outline, the only ones it changes, are mostly
#: rejected anyway): the late, small steps reuse it.
RESPLAT_PX = 8.0
#: The sideways search before ICP (:func:`_slide`): about this many of the visible points, on a
#: grid of image offsets SLIDE_STEP pixels apart (well inside ICP's own basin), at most
#: SLIDE_HALF steps either way (2 cm at 0.8 m is 5 steps).
SLIDE_POINTS, SLIDE_STEP, SLIDE_HALF = 300, 3, 10
#: Fewer kept pairs than this and the 6 unknowns are not worth solving for.
MIN_PAIRS = 12


@dataclass
class DepthFit:
    """The result of :func:`refine_depth`.

    Attributes:
        R: (3, 3) refined rotation, object to camera.
        t: (3,) refined translation, metres.
        inliers: the fraction of the model points visible at the final pose (kept by the
            z-buffer, facing the camera) whose scene point lies within the threshold's floor
            (NOISE_SIGMAS sensor sigmas, at least MIN_DISTANCE) of them. A score to compare
            hypotheses of one object in one frame without ground truth: higher is better.
            Occluded points count against every hypothesis alike.
        rmse: root mean square point-to-plane residual over those inliers, metres (inf if none).
        n: the number of inlier pairs.
        iterations: the updates made.
    """

    R: np.ndarray
    t: np.ndarray
    inliers: float
    rmse: float
    n: int
    iterations: int


def depth_sigma(z: float | np.ndarray) -> float | np.ndarray:
    """The axial noise of a Kinect-like depth sensor at depth ``z`` metres (Nguyen et al. 2012):
    sigma(z) = 0.0012 + 0.0019 (z - 0.4)^2, metres."""
    return 0.0012 + 0.0019 * (np.asarray(z) - 0.4) ** 2


def _check(depth: np.ndarray, K: np.ndarray, R: np.ndarray, t: np.ndarray, iterations: int,
           max_distance: float | None, tol: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    depth = np.asarray(depth)
    if depth.ndim != 2 or not np.issubdtype(depth.dtype, np.floating):
        raise ValueError(f"depth must be a 2-D float image in metres, got shape {depth.shape} dtype {depth.dtype}")
    K = np.asarray(K, np.float64)
    if K.shape != (3, 3) or not np.isfinite(K).all() or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise ValueError(f"K must be a finite (3, 3) intrinsics matrix with positive focal lengths, got shape {K.shape}")
    R = np.asarray(R, np.float64)
    if R.shape != (3, 3) or not np.isfinite(R).all():
        raise ValueError(f"R must be a finite (3, 3) rotation, got shape {R.shape}")
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-4 or np.linalg.det(R) < 0:
        raise ValueError("R is not a rotation (R^T R != I or det(R) != +1)")
    t = np.asarray(t, np.float64)
    if t.shape != (3,) or not np.isfinite(t).all():
        raise ValueError(f"t must be a finite (3,) translation in metres, got shape {t.shape}")
    if int(iterations) < 1:
        raise ValueError(f"iterations must be at least 1, got {iterations}")
    if max_distance is not None and not max_distance > 0:
        raise ValueError(f"max_distance must be positive metres, got {max_distance}")
    if not tol >= 0:
        raise ValueError(f"tol must be >= 0, got {tol}")
    if not (depth > 0).any():
        raise ValueError("depth has no valid pixel (all zero): 0 means missing")
    return np.ascontiguousarray(depth), K, R, t


def _exp(w: np.ndarray) -> np.ndarray:
    """(3,) rotation vector -> (3, 3) rotation (Rodrigues)."""
    a = float(np.linalg.norm(w))
    if a < 1e-12:
        return np.eye(3)
    k = w / a
    Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(a) * Kx + (1 - np.cos(a)) * (Kx @ Kx)


@dataclass
class _Seen:
    """The model points visible at some pose, object frame: points X (V, 3), normals n (V, 3),
    and facing (V,) n . X, so that a point faces a camera centred at c (object frame; -R^T t)
    when facing - n . c < 0."""

    points: np.ndarray
    normals: np.ndarray
    facing: np.ndarray


def _visible(model: RefineModel, K: np.ndarray, R: np.ndarray, t: np.ndarray) -> _Seen | None:
    """The model points the camera sees at (R, t); None when the model is not in front of it.

    The splat's z-buffer keeps one point per working pixel, and its working pixel is coarser
    than the image's (about a sample spacing, so that the points leave no holes): its ``index``
    holds about 1 in 2.5 of the visible points. The others in the same working pixel lie on the
    same surface, and a depth test against the z-buffer (within 2 working pixels of depth, a
    63-degree slope) keeps them too: 2.5 times the pairs, 1.6 times less noise in the pose.
    """
    s = splat(model, K, R, t)
    if s is None:
        return None
    h, w = s.index.shape
    ok = np.flatnonzero(s.z > 1e-6)
    g = np.floor(s.to_grid(s.uv[ok]) + 0.5).astype(np.int64)
    inside = (g[:, 0] >= 0) & (g[:, 0] < w) & (g[:, 1] >= 0) & (g[:, 1] < h)
    ok, g = ok[inside], g[inside]
    near = s.index[g[:, 1], g[:, 0]]
    has = near >= 0
    ok, near = ok[has], near[has]
    slack = 2.0 * s.z[near] / (max(K[0, 0], K[1, 1]) * s.scale)
    idx = ok[s.z[ok] <= s.z[near] + slack]
    pts, nrm = model.points[idx], model.normals[idx]
    return _Seen(points=pts, normals=nrm, facing=np.einsum("ij,ij->i", nrm, pts))


@dataclass
class _Pairs:
    """The association at one pose, for the visible points with a valid depth (N of them).

    Attributes:
        q: (N, 3) R X; n: (N, 3) R n, the model's normals in the camera frame.
        r: (N,) point-to-plane residuals (R X + t - Y) . R n, metres.
        dist: (N,) distances |R X + t - Y|, metres.
        gain: (N,) 1 / max(cos, COS_CAP) of the angle between normal and ray.
        visible: the visible points facing the camera, with or without depth.
    """

    q: np.ndarray
    n: np.ndarray
    r: np.ndarray
    dist: np.ndarray
    gain: np.ndarray
    visible: int


def _associate(seen: _Seen, depth: np.ndarray, K: np.ndarray, Kinv: np.ndarray, R: np.ndarray,
               t: np.ndarray) -> _Pairs:
    # Facing the camera: (R n) . (R X + t) = n . X + n . R^T t < 0, tested before rotating
    # anything. Where the splat left a gap in the front surface a back point shows through the
    # z-buffer; and between splats the set is reused, so a point turned away since goes here.
    front = seen.facing + seen.normals @ (R.T @ t) < 0
    q = seen.points[front] @ R.T
    n = seen.normals[front] @ R.T
    p = q + t
    h, w = depth.shape
    uvw = p @ K.T
    z = np.maximum(uvw[:, 2], 1e-9)
    u = np.rint(uvw[:, 0] / z).astype(np.int64)
    v = np.rint(uvw[:, 1] / z).astype(np.int64)
    inside = (u >= 0) & (u < w) & (v >= 0) & (v < h) & (p[:, 2] > 1e-6)
    d = depth.ravel()[np.where(inside, v * w + u, 0)].astype(np.float64)
    ok = np.flatnonzero(inside & (d > 0) & np.isfinite(d))
    q, n, p, d = q[ok], n[ok], p[ok], d[ok]
    # The measured point on the pixel's own ray: nearest pixel, no interpolation across edges.
    ray = np.outer(u[ok], Kinv[:, 0]) + np.outer(v[ok], Kinv[:, 1]) + Kinv[:, 2]
    diff = p - ray * d[:, None]
    r = np.einsum("ij,ij->i", diff, n)
    # A sensor's noise is along the ray, and its part on the normal is |cos| of it: a residual
    # over |cos| has the same noise everywhere, and least squares on it is the efficient
    # estimate. Capped: at grazing points a pixel's quantisation and the silhouette's edge, not
    # the noise, make the residual.
    cos = -np.einsum("ij,ij->i", n, p) / np.sqrt(np.einsum("ij,ij->i", p, p))
    return _Pairs(q=q, n=n, r=r, dist=np.sqrt(np.einsum("ij,ij->i", diff, diff)),
                  gain=1.0 / np.maximum(cos, COS_CAP), visible=int(front.sum()))


def _slide(seen: _Seen, depth: np.ndarray, K: np.ndarray, R: np.ndarray, t: np.ndarray, reach: float,
           tol: float) -> np.ndarray:
    """(3,) the translation t moved sideways and in depth to where most visible points find
    their depth, the rotation kept.

    Projective pairs see a sideways error only through the surface's slopes, and a centimetre of
    it sends many points onto another part of the object or off it: ICP then turns the model
    instead of sliding it (1 start in 10 to 20 at 1-2 cm went to another minimum on the ape).
    So, first, the visible points are moved over a grid of image offsets within ``reach`` metres,
    each with the median depth offset that suits it, and the offset with the most points within
    ``tol`` of their depth wins.
    """
    front = seen.facing + seen.normals @ (R.T @ t) < 0
    pts = seen.points[front]
    pts = pts[:: max(1, len(pts) // SLIDE_POINTS)]
    p = pts @ R.T + t
    h, w = depth.shape
    uvw = p @ K.T
    u, v, z = uvw[:, 0] / uvw[:, 2], uvw[:, 1] / uvw[:, 2], p[:, 2]
    zc = float(np.median(z))
    reach_px = reach * max(K[0, 0], K[1, 1]) / zc
    step = max(SLIDE_STEP, int(np.ceil(reach_px / SLIDE_HALF)))  # a wide reach: a coarser grid
    half = int(np.ceil(reach_px / step))
    o = np.arange(-half, half + 1) * step
    du, dv = (a.ravel() for a in np.meshgrid(o, o))
    cu = np.rint(u[None] + du[:, None]).astype(np.int64)
    cv = np.rint(v[None] + dv[:, None]).astype(np.int64)
    inside = (cu >= 0) & (cu < w) & (cv >= 0) & (cv < h)
    d = depth.ravel()[np.where(inside, cv * w + cu, 0)].astype(np.float64)
    off = d - z[None]
    near = inside & (d > 0) & (np.abs(off) < reach)
    # Each offset's median depth offset over its points near their depth (the others sort last).
    k = near.sum(1)
    srt = np.sort(np.where(near, off, np.inf), axis=1)
    dz = np.where(k > 0, np.take_along_axis(srt, np.maximum(k - 1, 0)[:, None] // 2, 1)[:, 0], 0.0)
    # Points that find their depth, less points that see through the object (the scene
    # further than them: background where the object would be). The scene nearer is neutral, an
    # occluder: else the offset that moves the model's occluded part onto more of the object's
    # visible faces would win wherever those faces are flat (a box slid 16 mm off the truth).
    res = off - dz[:, None]
    score = (near & (np.abs(res) < tol)).sum(1) - (inside & (d > 0) & (res > tol)).sum(1)
    best = int(np.argmax(score))
    if score[best] <= score[len(score) // 2]:  # the centre is no worse: stay
        return t
    # The shift as a translation at the object's depth: (du, dv) pixels, dz metres.
    zn = zc + dz[best]
    shift = np.array([du[best] * zn / K[0, 0], dv[best] * zn / K[1, 1], 0.0])
    return t + shift + np.array([0.0, 0.0, dz[best]])


def refine_depth(model: RefineModel, depth: np.ndarray, K: np.ndarray, R: np.ndarray, t: np.ndarray,
                 iterations: int = 15, max_distance: float | None = None, tol: float = 1e-5) -> DepthFit:
    """Refines pose (R, t) by robust point-to-plane ICP of ``model`` against ``depth``.

    Each iteration pairs the visible model points with the depth at their projection and solves
    for a small motion about the object's centre, dX = w x (R X) + v (R' = exp(w) R,
    t' = t + v), by damped Gauss-Newton on Tukey-weighted residuals; visibility is recomputed
    whenever the surface has moved RESPLAT_PX pixels since. Before the first, the start is slid
    sideways and in depth to where most of its visible points find their depth.

    Args:
        model: the object's surface samples with normals (object frame, metres).
        depth: (H, W) float depth image, metres, 0 (or non-finite) = missing, taken by a camera
            with intrinsics K (OpenCV: pixel (u, v) is centred at integer u, v).
        K: (3, 3) intrinsics of the depth image.
        R: (3, 3), t: (3,) the start pose, object to camera (OpenCV camera).
        iterations: the most updates.
        max_distance: the starting rejection threshold, metres, on the distance between a model
            point and its scene point; it should exceed the start pose's error at the surface.
            Default 0.1 * model.diameter, at least 2 cm.
        tol: stop once the threshold is at its floor and an update moves the model's points less
            than this, metres (|v| + |w| * diameter / 2).

    Returns:
        The refined pose, with its inlier fraction, rmse and pair count at that pose.

    Raises:
        ValueError: on a depth that is not a 2-D float image or has no valid pixel, a K that is
            not (3, 3), an R that is not a rotation, a model not in front of the camera, or no
            valid depth under the object's projection at the start pose.
    """
    depth, K, R, t = _check(depth, K, R, t, iterations, max_distance, tol)
    Kinv = np.linalg.inv(K)
    radius = 0.5 * model.diameter
    thr = float(max_distance) if max_distance is not None else max(0.1 * model.diameter, 0.02)
    floor = max(MIN_DISTANCE, NOISE_SIGMAS * float(depth_sigma(max(t[2], 0.4))))
    thr = max(thr, floor)
    px_per_m = max(K[0, 0], K[1, 1]) / max(t[2], 1e-3)
    seen = _visible(model, K, R, t)
    if seen is None:
        raise ValueError("the model is not in front of the camera at the start pose")
    pairs = _associate(seen, depth, K, Kinv, R, t)
    if not len(pairs.r):
        raise ValueError("no valid depth under the object's projection at the start pose")
    t = _slide(seen, depth, K, R, t, thr, floor)
    pairs = _associate(seen, depth, K, Kinv, R, t)
    moved = 0.0  # metres the surface moved since visibility was computed
    done = 0
    for i in range(int(iterations)):
        if i:
            if moved * px_per_m > RESPLAT_PX:
                fresh = _visible(model, K, R, t)
                if fresh is None:
                    break
                seen, moved = fresh, 0.0
            pairs = _associate(seen, depth, K, Kinv, R, t)
        keep = pairs.dist < thr
        if keep.sum() < MIN_PAIRS:
            break
        q, n, r, gain = pairs.q[keep], pairs.n[keep], pairs.r[keep], pairs.gain[keep]
        e = np.minimum(np.abs(r * gain) / thr, 1.0)
        wt = (1 - e**2) ** 2 * gain**2  # Tukey's biweight on the ray-normalised residual
        # d r / d w, d r / d v with the normal held: its turn adds (n x diff) . w, whose product
        # with the residual has a mean of sigma^2 and pulled the fit 0.2 degrees off under
        # Kinect noise. The rotation's columns are scaled by the radius so that both halves of
        # the unknown are metres at the surface and one damping fits both.
        J = np.empty((len(r), 6))
        J[:, 0] = q[:, 1] * n[:, 2] - q[:, 2] * n[:, 1]
        J[:, 1] = q[:, 2] * n[:, 0] - q[:, 0] * n[:, 2]
        J[:, 2] = q[:, 0] * n[:, 1] - q[:, 1] * n[:, 0]
        J[:, :3] /= radius
        J[:, 3:] = n
        Jw = J * wt[:, None]
        A = Jw.T @ J
        A[np.diag_indices(6)] += DAMPING * np.trace(A) / 6 + 1e-12
        x = -np.linalg.solve(A, Jw.T @ r)
        w, v = x[:3] / radius, x[3:]
        R, t = _exp(w) @ R, t + v
        done += 1
        step = float(np.linalg.norm(v) + np.linalg.norm(w) * radius)
        moved += step
        if thr <= floor and step < tol:
            break
        thr = max(floor, min(thr, max(SPREAD * float(np.median(pairs.dist[keep])), STEP_K * step)))
    # Orthonormalise: the exp map is exact, but products of many drift by rounding.
    u, _, vt = np.linalg.svd(R)
    R = u @ vt
    seen = _visible(model, K, R, t)
    if seen is None:
        return DepthFit(R=R, t=t, inliers=0.0, rmse=float("inf"), n=0, iterations=done)
    final = _associate(seen, depth, K, Kinv, R, t)
    keep = final.dist < floor
    m = int(keep.sum())
    rmse = float(np.sqrt(np.mean(final.r[keep] ** 2))) if m else float("inf")
    return DepthFit(R=R, t=t, inliers=m / max(final.visible, 1), rmse=rmse, n=m, iterations=done)
