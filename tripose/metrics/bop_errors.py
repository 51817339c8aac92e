"""BOP's 6D pose errors and recalls (Hodan et al., BOP challenge 2019 onwards).

Errors of an estimate (R_e, t_e) against the ground truth (R_g, t_g) over the model points x:

- MSSD: min over the object's symmetries S of max_x |R_e x + t_e - (R_g S)(x)|, in model units;
  correct when below tau * diameter, tau = 0.05 .. 0.50 (step 0.05).
- MSPD: the same maximum over the points' projections, in pixels scaled to a 640-pixel-wide
  image; correct below 5 .. 50 px (step 5).
- ADD: mean_x |(R_e x + t_e) - (R_g x + t_g)|; ADD-S (ADI): mean over the GT points of the distance
  to the nearest estimated point, for symmetric objects. Correct below 0.1 * diameter.

The average recall of an error is the fraction of targets correct, averaged over its thresholds;
an estimate of the wrong object (or none) counts as wrong at every threshold. Continuous
symmetries are discretised as bop_toolkit does: ceil(pi / step) rotations about the axis, so the
points farthest from the axis travel at most ``step`` diameters between neighbours.

Pure numpy; no I/O. Units: whatever the points and translations share (BOP: millimetres).
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

MSSD_TAUS: tuple[float, ...] = tuple(round(0.05 * i, 2) for i in range(1, 11))
MSPD_TAUS_PX: tuple[float, ...] = tuple(float(5 * i) for i in range(1, 11))
ADD_TAU: float = 0.1
BOP_WIDTH: float = 640.0


def _axis_rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """(3, 3) rotation by ``angle`` radians about the unit vector ``axis`` (Rodrigues)."""
    a = axis / np.linalg.norm(axis)
    k = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + np.sin(angle) * k + (1.0 - np.cos(angle)) * (k @ k)


def symmetry_transforms(info: Mapping, max_step: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
    """The object's symmetry transforms from its models_info.json entry, identity first.

    Args:
        info: ``symmetries_discrete`` (flattened 4x4 matrices) and/or ``symmetries_continuous``
            (``axis``, ``offset``), both optional.
        max_step: a continuous symmetry's discretisation step, as a fraction of the diameter that
            the farthest point travels (bop_toolkit's ``max_sym_disc_step``).

    Returns:
        R (S, 3, 3) and t (S, 3): model points x map to R x + t.
    """
    disc = [(np.eye(3), np.zeros(3))]
    for m in info.get("symmetries_discrete", []) or []:
        m = np.asarray(m, np.float64).reshape(4, 4)
        disc.append((m[:3, :3], m[:3, 3]))
    cont = []
    for sym in info.get("symmetries_continuous", []) or []:
        axis, offset = np.asarray(sym["axis"], np.float64), np.asarray(sym["offset"], np.float64)
        n = int(np.ceil(np.pi / max_step))
        for i in range(n):
            R = _axis_rotation(axis, i * 2.0 * np.pi / n)
            cont.append((R, offset - R @ offset))  # rotation about the axis through ``offset``
    if cont:  # every discrete symmetry followed by every continuous step
        pairs = [(Rc @ Rd, Rc @ td + tc) for Rd, td in disc for Rc, tc in cont]
    else:
        pairs = disc
    return np.stack([p[0] for p in pairs]), np.stack([p[1] for p in pairs])


def _sym_gt_points(R_g: np.ndarray, t_g: np.ndarray, pts: np.ndarray, syms: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """(S, P, 3): the points under each symmetric equivalent of the GT pose, R_g (R_s x + t_s) + t_g."""
    Rs, ts = syms
    local = np.einsum("sij,pj->spi", Rs, pts) + ts[:, None, :]
    return local @ R_g.T + t_g


def mssd(R_e: np.ndarray, t_e: np.ndarray, R_g: np.ndarray, t_g: np.ndarray, pts: np.ndarray,
         syms: tuple[np.ndarray, np.ndarray]) -> float:
    """Maximum symmetry-aware surface distance; pts (P, 3), t (3,), units of pts."""
    est = pts @ R_e.T + t_e
    gt = _sym_gt_points(R_g, t_g, pts, syms)
    return float(np.linalg.norm(gt - est[None], axis=2).max(axis=1).min())


def _project(X: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(..., 3) camera-frame points -> (..., 2) pixels."""
    uvw = X @ K.T
    return uvw[..., :2] / uvw[..., 2:3]


def mspd(R_e: np.ndarray, t_e: np.ndarray, R_g: np.ndarray, t_g: np.ndarray, K: np.ndarray, pts: np.ndarray,
         syms: tuple[np.ndarray, np.ndarray]) -> float:
    """Maximum symmetry-aware projection distance, pixels of the image K projects into."""
    est = _project(pts @ R_e.T + t_e, K)
    gt = _project(_sym_gt_points(R_g, t_g, pts, syms), K)
    return float(np.linalg.norm(gt - est[None], axis=2).max(axis=1).min())


def add(R_e: np.ndarray, t_e: np.ndarray, R_g: np.ndarray, t_g: np.ndarray, pts: np.ndarray) -> float:
    """Average distance of corresponding model points (Hinterstoisser et al., ACCV 2012)."""
    return float(np.linalg.norm((pts @ R_e.T + t_e) - (pts @ R_g.T + t_g), axis=1).mean())


def adi(R_e: np.ndarray, t_e: np.ndarray, R_g: np.ndarray, t_g: np.ndarray, pts: np.ndarray,
        chunk: int = 1024) -> float:
    """ADD-S: mean over the GT points of the distance to the nearest estimated point."""
    est, gt = pts @ R_e.T + t_e, pts @ R_g.T + t_g
    near = np.empty(len(gt))
    for i in range(0, len(gt), chunk):  # chunks keep the (chunk, P) distance table small
        d2 = ((gt[i:i + chunk, None, :] - est[None]) ** 2).sum(axis=2)
        near[i:i + chunk] = np.sqrt(d2.min(axis=1))
    return float(near.mean())


def average_recall(errors: Sequence[float] | np.ndarray, thresholds: Sequence[float]) -> float:
    """The fraction of errors below each threshold (strictly, as BOP), averaged over thresholds;
    inf marks a target with no estimate of its object. 0 for no targets."""
    e = np.asarray(errors, np.float64)
    if e.size == 0:
        return 0.0
    return float(np.mean([(e < th).mean() for th in thresholds]))


def bop_scores(mssd_rel: np.ndarray, mspd_px640: np.ndarray, add_rel: np.ndarray, prefix: str = "test/bop") -> dict[str, float]:
    """BOP recalls from per-target errors (inf where the object was wrong).

    Args:
        mssd_rel: (N,) MSSD over the object's diameter; mspd_px640: (N,) MSPD in pixels of a
            640-wide image; add_rel: (N,) ADD (ADD-S for symmetric objects) over the diameter.

    Returns:
        ``<prefix>/ar_mssd``, ``<prefix>/ar_mspd``, ``<prefix>/ar_mssd_mspd`` (their mean: BOP's AR
        without VSD, which needs depth) and ``<prefix>/add_s_0.1d`` (ADD(-S) < 0.1 diameter).
    """
    ar_mssd = average_recall(mssd_rel, MSSD_TAUS)
    ar_mspd = average_recall(mspd_px640, MSPD_TAUS_PX)
    return {
        f"{prefix}/ar_mssd": ar_mssd,
        f"{prefix}/ar_mspd": ar_mspd,
        f"{prefix}/ar_mssd_mspd": (ar_mssd + ar_mspd) / 2,
        f"{prefix}/add_s_0.1d": average_recall(add_rel, (ADD_TAU,)),
    }


class PoseErrors:
    """Collects the BOP errors of one estimate per target.

    Args:
        points: per object id, (P, 3) model points (BOP: the vertices of ``models_eval``).
        infos: per object id, its models_info.json entry (``diameter``, symmetries).
        max_sym_step: continuous-symmetry discretisation (:func:`symmetry_transforms`).
    """

    def __init__(self, points: Mapping[int, np.ndarray], infos: Mapping[int, Mapping], max_sym_step: float = 0.01) -> None:
        self.points = {int(o): np.asarray(p, np.float64) for o, p in points.items()}
        self.diameter = {int(o): float(i["diameter"]) for o, i in infos.items()}
        self.syms = {int(o): symmetry_transforms(i, max_sym_step) for o, i in infos.items()}
        self.rows: list[tuple[float, float, float]] = []

    def errors(
        self, obj_id: int, R_g: np.ndarray, t_g: np.ndarray, K: np.ndarray, width: int,
        R_e: np.ndarray, t_e: np.ndarray,
    ) -> tuple[float, float, float]:
        """The errors of an estimate of the right object: (MSSD / diameter, MSPD in pixels of a
        640-wide image, ADD(-S) / diameter), for GT object ``obj_id`` at (R_g, t_g) in an image
        ``width`` pixels wide seen through K."""
        pts, syms, d = self.points[obj_id], self.syms[obj_id], self.diameter[obj_id]
        R_e, t_e = np.asarray(R_e, np.float64), np.asarray(t_e, np.float64).reshape(3)
        R_g, t_g = np.asarray(R_g, np.float64), np.asarray(t_g, np.float64).reshape(3)
        # ADD-S for objects with any symmetry (the LineMOD convention for eggbox and glue).
        dist = adi(R_e, t_e, R_g, t_g, pts) if len(syms[0]) > 1 else add(R_e, t_e, R_g, t_g, pts)
        return (mssd(R_e, t_e, R_g, t_g, pts, syms) / d,
                mspd(R_e, t_e, R_g, t_g, K, pts, syms) * BOP_WIDTH / width,
                dist / d)

    def add(
        self, obj_id: int, R_g: np.ndarray, t_g: np.ndarray, K: np.ndarray, width: int,
        est_obj_id: int | None = None, R_e: np.ndarray | None = None, t_e: np.ndarray | None = None,
    ) -> tuple[float, float, float]:
        """Scores one target against its own estimate (``est_obj_id``, R_e, t_e), if any.

        Returns:
            :meth:`errors`, or inf for a wrong object or no estimate.
        """
        if est_obj_id != obj_id or R_e is None or t_e is None:
            row = (np.inf, np.inf, np.inf)
        else:
            row = self.errors(obj_id, R_g, t_g, K, width, R_e, t_e)
        self.rows.append(row)
        return row

    def add_frame(self, targets: Sequence[tuple[int, np.ndarray, np.ndarray]],
                  estimates: Sequence[tuple[int, np.ndarray, np.ndarray, float]], K: np.ndarray, width: int) -> None:
        """Scores a frame's targets against a detector's estimates, which are not paired with them.

        Estimates go by descending score; each takes the unmatched target of its object with the
        smallest MSSD (BOP matches per threshold; one greedy pass is the same whenever an object
        has one target per frame, as in LineMOD). A target left unmatched is wrong at every threshold.

        Args:
            targets: (object id, R_g, t_g) per target; estimates: (object id, R_e, t_e, score).
        """
        rows: list[tuple[float, float, float] | None] = [None] * len(targets)
        for obj_id, R_e, t_e, _ in sorted(estimates, key=lambda e: -e[3]):
            free = [i for i, t in enumerate(targets) if t[0] == obj_id and rows[i] is None]
            if free:
                cand = {i: self.errors(obj_id, targets[i][1], targets[i][2], K, width, R_e, t_e) for i in free}
                best = min(cand, key=lambda i: cand[i][0])
                rows[best] = cand[best]
        self.rows.extend(r if r is not None else (np.inf, np.inf, np.inf) for r in rows)

    def scores(self, prefix: str = "test/bop") -> dict[str, float]:
        """:func:`bop_scores` over every target added, plus ``<prefix>/n``."""
        e = np.asarray(self.rows, np.float64).reshape(-1, 3)
        return {**bop_scores(e[:, 0], e[:, 1], e[:, 2], prefix), f"{prefix}/n": float(len(e))}
