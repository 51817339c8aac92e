"""Several pose hypotheses of one detection refined against the image (and the depth when given),
the best kept by a score that needs no ground truth.

Retrieval's answer is one template of a grid ~15 degrees apart, and its neighbours in descriptor
space (the alternatives) are often nearer the truth than the answer. Each hypothesis (the
answer, the alternatives, the answer rolled in-plane by +-``roll``) is refined; the one whose
refined contour separates object and surroundings best (colour), or whose refined surface meets
the most depth (RGB-D), answers, its object included (the Predictor gives it hypotheses of
retrieval's object only: :meth:`tripose.predictor.Predictor._refined`).
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from tripose.refine.colour import PRIOR, SCHEDULE, ColourImage, refine_colour
from tripose.refine.model import RefineModel

#: ``refine``: how a pose is refined. ``colour``: the contour against the image's colours;
#: ``depth``: ICP against the depth image after the colour step; ``none``: retrieval's pose.
MODES: tuple[str, ...] = ("colour", "depth", "none")


@dataclass
class Hypothesis:
    """One candidate pose of a detection: object index, (3, 3) R, (3,) t (metres), and where it
    came from (its rank among retrieval's answers; its in-plane roll in degrees)."""

    obj: int
    R: np.ndarray
    t: np.ndarray
    rank: int = 0
    roll: float = 0.0


@dataclass
class Refined:
    """The refined winner: its object, pose and score (higher = better; colour: nats per pixel
    of contour lines, depth: the fraction of its visible surface the depth confirms), the
    hypothesis it came from, and every hypothesis' score in the order given (the coarse stage's
    for those not taken further)."""

    obj: int
    R: np.ndarray
    t: np.ndarray
    score: float
    source: Hypothesis
    scores: list[float]


def check_mode(mode: str) -> str:
    if mode not in MODES:
        raise ValueError(f"refine must be one of {list(MODES)}, got {mode!r}")
    return mode


def rolled(h: Hypothesis, degrees: float) -> Hypothesis:
    """``h`` turned by ``degrees`` about the ray through its centre (an in-plane neighbour)."""
    axis = h.t / max(float(np.linalg.norm(h.t)), 1e-12)
    dR, _ = cv2.Rodrigues(axis * np.radians(degrees))
    return Hypothesis(h.obj, dR @ h.R, h.t.copy(), h.rank, h.roll + degrees)


def expand(hyps: Sequence[Hypothesis], rolls: Sequence[float] = (-15.0, 15.0), top: int = 1) -> list[Hypothesis]:
    """The hypotheses, with the first ``top`` also rolled by each of ``rolls`` degrees (the
    template grid's in-plane step: a crop between two in-plane templates is at most that far)."""
    out = list(hyps)
    for h in hyps[:top]:
        out += [rolled(h, a) for a in rolls]
    return out


class PoseRefiner:
    """Refines a detection's hypotheses with the objects' surface models.

    Args:
        models: per object index, its :class:`RefineModel` (None: that object cannot be refined).
        depth_refine: the RGB-D step, ``f(model, depth, K, R, t) -> fit`` with ``fit.R``,
            ``fit.t`` and ``fit.inliers`` (:func:`tripose.refine.depth.refine_depth`).
        keep: hypotheses taken on past the coarse stage (by their coarse score): the fine stages
            cost two thirds of a refinement and rarely reorder hypotheses the coarse stage ranked
            far apart.
        prior: the colour step's Tikhonov weights (:data:`tripose.refine.colour.PRIOR`).
        names: the objects' names, by index, for the error of an object without a model.
    """

    def __init__(self, models: Sequence[RefineModel | None], depth_refine=None, keep: int = 2,
                 prior: np.ndarray = PRIOR, names: Sequence[str] | None = None) -> None:
        self.models = list(models)
        self.names = None if names is None else list(names)
        self.depth_refine = depth_refine
        self.keep = max(1, int(keep))
        self.prior = np.asarray(prior, np.float64)

    def check(self, obj: int) -> RefineModel:
        """The model of object index ``obj``; ValueError naming the object when it has none."""
        m = self.models[obj] if 0 <= obj < len(self.models) else None
        if m is None:
            name = self.names[obj] if self.names is not None and 0 <= obj < len(self.names) else obj
            raise ValueError(f"no mesh for object {name}: it cannot be refined (refine=none)")
        return m

    def refine(self, rgb: np.ndarray | ColourImage, K: np.ndarray, hyps: Sequence[Hypothesis],
               depth: np.ndarray | None = None, mode: str = "colour") -> Refined:
        """Refines each hypothesis; the best by its score answers.

        Args:
            rgb: (H, W, 3) uint8 RGB image, or its :class:`ColourImage` shared across detections.
            K: (3, 3) intrinsics.
            hyps: the candidates, best first (the first wins ties).
            depth: (H, W) metres (0 = missing), needed by ``mode="depth"``.
            mode: ``colour`` or ``depth`` (see :data:`MODES`).
        """
        check_mode(mode)
        K = np.asarray(K, np.float64)
        if K.shape != (3, 3):
            raise ValueError(f"K must be a (3, 3) matrix, got shape {K.shape}")
        if mode == "none" or not hyps:
            raise ValueError("refine needs mode colour or depth and at least one hypothesis")
        image = rgb if isinstance(rgb, ColourImage) else ColourImage(np.asarray(rgb))
        if mode == "depth":
            if depth is None:
                raise ValueError("refine=depth needs a depth image")
            if depth.shape != image.shape:
                raise ValueError(f"depth is {depth.shape[1]}x{depth.shape[0]} but the image is {image.shape[1]}x{image.shape[0]}")
            if self.depth_refine is None:
                raise ValueError("refine=depth: this refiner has no depth step")
        models = [self.check(h.obj) for h in hyps]
        coarse = [refine_colour(m, image, K, h.R, h.t, schedule=SCHEDULE[:1], prior=self.prior) for m, h in zip(models, hyps)]
        order = sorted(range(len(hyps)), key=lambda i: -coarse[i].score)[: self.keep]
        best, scores = None, [float(c.score) for c in coarse]
        for i in sorted(order):
            h, m = hyps[i], models[i]
            fit = refine_colour(m, image, K, coarse[i].R, coarse[i].t, schedule=SCHEDULE[1:], prior=self.prior)
            R, t, score = fit.R, fit.t, fit.score
            if mode == "depth":
                try:
                    d = self.depth_refine(m, depth, K, R, t)
                    R, t, score = d.R, d.t, float(d.inliers)
                except ValueError:  # no depth under this hypothesis: it cannot be confirmed
                    score = -np.inf
            scores[i] = float(score)
            if best is None or score > best.score:
                best = Refined(h.obj, R, t, float(score), h, scores)
        best.scores = scores
        return best

