"""BOP's 6D pose errors and recalls (Hodan et al., BOP challenge 2019 onwards).

Errors of an estimate (R_e, t_e) against the ground truth (R_g, t_g) over the model points x:

- MSSD: min over the object's symmetries S of max_x |R_e x + t_e - (R_g S)(x)|, in model units;
  correct when below tau * diameter, tau = 0.05 .. 0.50 (step 0.05).
- MSPD: the same maximum over the points' projections, in pixels scaled to a 640-pixel-wide
  image; correct below 5 .. 50 px (step 5).
- ADD: mean_x |(R_e x + t_e) - (R_g x + t_g)|; ADD-S (ADI): mean over the GT points of the distance
  to the nearest estimated point, for symmetric objects. Correct below 0.1 * diameter.

The average recall of an error is the fraction of targets correct, averaged over its thresholds;
an estimate of the wrong object (or none) counts as wrong at every threshold. Which estimates
score and which targets they may take follow bop_toolkit's BOP19 evaluation (:class:`PoseErrors`):
per image and object, the ``inst_count`` best-scored estimates, matched greedily at each
threshold to the ``inst_count`` most visible GT instances; recalls pooled over every target. Continuous
symmetries are discretised as bop_toolkit does: ceil(pi / step) rotations about the axis, so the
points farthest from the axis travel at most ``step`` diameters between neighbours.

Pure numpy; no I/O. Units: whatever the points and translations share (BOP: millimetres).
"""
from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence

import numpy as np

# The thresholds as bop_toolkit's eval_bop19_pose.py makes them (np.arange), to the last bit:
# its 0.15 is 0.15000000000000002, and an error is correct strictly below a threshold.
MSSD_TAUS: tuple[float, ...] = tuple(float(t) for t in np.arange(0.05, 0.51, 0.05))
MSPD_TAUS_PX: tuple[float, ...] = tuple(float(t) for t in np.arange(5, 51, 5))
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
    """Scores estimates frame by frame as bop_toolkit's BOP19 evaluation does.

    Per frame and target object (with its ``inst_count``):

    - the estimates of that object, by descending score (ties in the order given, as a stable
      sort of the CSV's rows), are cut to the first ``inst_count`` (``n_top=-1``); estimates of an
      object that is not a target of the frame are ignored;
    - the valid GT instances are the frame's most visible ones (by ``visib_fract``, ties by GT
      index) until each target object has ``inst_count`` (``visib_gt_min=-1``);
    - at each threshold, each estimate in turn takes the unmatched valid instance of its object
      with the smallest error strictly below the threshold (instances in GT order on ties);
    - the recall at a threshold is matched instances over valid instances, pooled over frames.

    MSSD and ADD(-S) are infinite when the translations are a diameter or more apart, as
    bop_toolkit's shortcut has it.

    Args:
        points: per object id, (P, 3) model points (BOP: the vertices of ``models_eval``).
        infos: per object id, its models_info.json entry (``diameter``, symmetries).
        max_sym_step: continuous-symmetry discretisation (:func:`symmetry_transforms`).
    """

    def __init__(self, points: Mapping[int, np.ndarray], infos: Mapping[int, Mapping], max_sym_step: float = 0.01) -> None:
        self.points = {int(o): np.asarray(p, np.float64) for o, p in points.items()}
        self.diameter = {int(o): float(i["diameter"]) for o, i in infos.items()}
        self.syms = {int(o): symmetry_transforms(i, max_sym_step) for o, i in infos.items()}
        # Per valid target instance: its frame and whether it was matched at each threshold of
        # MSSD (10), MSPD (10) and ADD(-S) (1).
        self.frames: list[tuple[int, int]] = []
        self.hits: list[np.ndarray] = []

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
        proj = mspd(R_e, t_e, R_g, t_g, K, pts, syms) * BOP_WIDTH / width
        if np.linalg.norm(t_e - t_g) >= d:  # bop_toolkit's shortcut: no 3-D error can be correct
            return np.inf, proj, np.inf
        # ADD-S for objects with any symmetry (the LineMOD convention for eggbox and glue).
        dist = adi(R_e, t_e, R_g, t_g, pts) if len(syms[0]) > 1 else add(R_e, t_e, R_g, t_g, pts)
        return mssd(R_e, t_e, R_g, t_g, pts, syms) / d, proj, dist / d

    def add_frame(
        self, frame: tuple[int, int], gts: Sequence[tuple[int, np.ndarray, np.ndarray, float]],
        targets: Mapping[int, int], estimates: Sequence[tuple[int, np.ndarray, np.ndarray, float]],
        K: np.ndarray, width: int,
    ) -> None:
        """Scores one frame's estimates against its targets.

        Args:
            frame: its (scene, image) id (the bootstrap resamples whole frames).
            gts: every GT instance of the frame in GT order: (object id, R_g, t_g, visib_fract).
            targets: per target object id, its ``inst_count``.
            estimates: (object id, R_e, t_e, score), in the results file's order.
        """
        budget = {int(o): int(c) for o, c in targets.items()}
        valid: list[int] = []
        for i in sorted(range(len(gts)), key=lambda i: -float(gts[i][3])):  # stable: ties in GT order
            o = int(gts[i][0])
            if budget.get(o, 0) > 0:
                valid.append(i)
                budget[o] -= 1
        valid.sort()
        ranked = sorted(range(len(estimates)), key=lambda j: -float(estimates[j][3]))  # stable
        taus = (MSSD_TAUS, MSPD_TAUS_PX, (ADD_TAU,))
        for o, count in targets.items():
            mine = [i for i in valid if int(gts[i][0]) == int(o)]
            if not mine:
                continue
            kept = [j for j in ranked if int(estimates[j][0]) == int(o)][: int(count)]
            err = {(j, i): self.errors(int(o), gts[i][1], gts[i][2], K, width, estimates[j][1], estimates[j][2])
                   for j in kept for i in mine}
            hit = {i: [] for i in mine}
            for kind, ths in enumerate(taus):
                for th in ths:
                    taken: set[int] = set()
                    for j in kept:
                        best, best_err = None, th
                        for i in mine:
                            e = err[(j, i)][kind]
                            if i not in taken and e < best_err:
                                best, best_err = i, e
                        if best is not None:
                            taken.add(best)
                    for i in mine:
                        hit[i].append(i in taken)
            for i in mine:
                self.frames.append((int(frame[0]), int(frame[1])))
                self.hits.append(np.asarray(hit[i], bool))

    def recalls(self) -> np.ndarray:
        """(N, 3): per valid target, its recall averaged over the thresholds of MSSD, MSPD and ADD(-S)."""
        if not self.hits:
            return np.zeros((0, 3))
        h = np.stack(self.hits).astype(np.float64)
        n1, n2 = len(MSSD_TAUS), len(MSPD_TAUS_PX)
        return np.stack([h[:, :n1].mean(1), h[:, n1:n1 + n2].mean(1), h[:, n1 + n2:].mean(1)], axis=1)

    def scores(self, prefix: str = "test/bop", frames: Iterable[tuple[int, int]] | None = None,
               n_boot: int = 2000) -> dict[str, float | list[float]]:
        """The recalls over every target scored (or those of ``frames``), each with its 95%
        interval from a bootstrap over frames (``<key>_ci95``), and ``<prefix>/n`` (targets) and
        ``<prefix>/frames``.

        Returns:
            ``<prefix>/ar_mssd``, ``/ar_mspd``, ``/ar_mssd_mspd`` (their mean: BOP's AR without VSD,
            which needs depth), ``/add_s_0.1d`` (ADD(-S) < 0.1 diameter), their ``_ci95``.
        """
        from tripose.metrics.intervals import bootstrap_mean

        r = self.recalls()
        where = np.asarray(self.frames, np.int64).reshape(-1, 2)
        if frames is not None:
            keep = set(map(tuple, frames))
            sel = np.asarray([tuple(f) in keep for f in where.tolist()], bool)
            r, where = r[sel], where[sel]
        group = where[:, 0] * 1_000_000 + where[:, 1]
        out: dict[str, float | list[float]] = {f"{prefix}/n": float(len(r)), f"{prefix}/frames": float(len(set(group.tolist())))}
        cols = {"ar_mssd": r[:, 0], "ar_mspd": r[:, 1], "ar_mssd_mspd": r[:, :2].mean(axis=1), "add_s_0.1d": r[:, 2]}
        for name, v in cols.items():
            out[f"{prefix}/{name}"] = float(v.mean()) if len(v) else 0.0
            out[f"{prefix}/{name}_ci95"] = list(bootstrap_mean(v, group, n_boot)) if len(v) else [0.0, 1.0]
        return out
