"""Verifying a query's candidate templates by their image gradients (``retrieval.verify=edges``).

The descriptor finds the right object and the right neighbourhood of poses far more often than
it puts the right template first: on real photos the clutter, the exposure and the scans'
texture move a descriptor more than a few degrees of rotation do. The outline of the object and
its inner edges are what the photo and the render share best, so the nearest ``verify_k``
templates are re-ranked by how well their strongest gradients line up with the query's.

The similarity is LINE-2D's (Hinterstoisser et al., "Gradient Response Maps for Real-Time
Detection of Texture-Less Objects", TPAMI 2012), at patch scale:

- each pixel's gradient is the one of the colour channel where it is strongest; its orientation
  is taken modulo 180 degrees (an outline is the same edge whether the object is darker or
  brighter than what is behind it) and quantised into :data:`N_BINS` bins;
- a template keeps up to ``n_features`` of its strongest gradients on and just around its
  silhouette, spread out by a non-maximum suppression;
- the query's response to a bin at a pixel is the best ``|cos|^SHARPNESS`` between that bin and
  the query's orientations within a ``spread`` x ``spread`` neighbourhood (strong gradients
  only), so a feature one pixel off still counts. LINE-2D's plain ``|cos|`` gives a clutter edge
  22 deg off 0.92 of an exact match's credit, so a cluttered crop lifts every candidate alike;
  sharpened (:data:`SHARPNESS`), only orientations within about a bin count;
- a template's score is the mean response over its features, in [0, 1], at the best of the
  whole-template offsets within ``shift`` pixels (a detection box is off by a pixel or two, and
  all of a template's features move together when it is).

A photo's edges are weaker than a render's (LineMOD's objects are about 0.6 as bright in the
photos as in the renders, DESIGN.md), so the query's gradients count from
:data:`QUERY_MIN_GRADIENT`, below the templates' :data:`MIN_GRADIENT`.

The template grid's in-plane step (15 deg) is coarse for the edges, so each template is also
scored rolled by the ``rolls``: a template rolled by ``a`` shows its pose rolled by ``a``
(:func:`tripose.augment.inplane.rotate_patches`' convention), which becomes the answer when
that roll scores best.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from tripose.augment.inplane import rotate_patches
from tripose.geometry.quaternion import rotate_pose
from tripose.retrieval.matches import Matches

#: Orientation bins over [0, pi). 16 rather than LINE-2D's 8: the response is sharpened (see
#: :data:`SHARPNESS`), and an edge half a bin off its bin's centre must still count nearly fully.
N_BINS = 16
#: The smallest gradient that counts, in colour units (of [0, 1]) per pixel: below it the
#: orientation is the sensor's noise, not an edge.
MIN_GRADIENT = 0.02
#: The smallest query gradient that counts: photos are darker than renders (see above). Chosen
#: with :data:`SHARPNESS` on rendered crops no network trained on (docs/real-photos.md).
QUERY_MIN_GRADIENT = 0.015
#: The exponent of the query's ``|cos|`` response: an orientation 11 deg off counts 0.74, 22.5
#: deg off 0.28 (plain ``|cos|``: 0.98 and 0.92). Half a bin off (5.6 deg) it counts 0.93.
SHARPNESS = 16.0
_CENTRES = (torch.arange(N_BINS, dtype=torch.float32) + 0.5) * math.pi / N_BINS


def window_max(x: torch.Tensor, size: int) -> torch.Tensor:
    """The maximum over each ``size`` x ``size`` window (odd ``size``), centred, the borders
    clipped: ``F.max_pool2d(x, size, 1, size // 2)`` exactly, for (..., H, W) ``x``.

    Two one-dimensional passes of shifted maxima: PyTorch's CPU max pooling at stride 1 took
    about 10x longer (3.4 ms against 0.3 ms for one query's 16 response maps; 12 s against
    1.3 s for LM-O's templates at five rolls).
    """
    r = size // 2
    out = x
    for dim in (-1, -2):
        src, out = out, out.clone()
        n = src.shape[dim]
        for k in range(1, min(r, n - 1) + 1):
            lo, hi = out.narrow(dim, k, n - k), out.narrow(dim, 0, n - k)
            torch.maximum(lo, src.narrow(dim, 0, n - k), out=lo)
            torch.maximum(hi, src.narrow(dim, k, n - k), out=hi)
    return out


def _sharpen(x: torch.Tensor, exponent: float) -> torch.Tensor:
    """``x ** exponent`` in place; a power of two by repeated squaring (8x faster than ``pow``)."""
    n = int(exponent)
    if n == exponent and n >= 1 and n & (n - 1) == 0:
        while n > 1:
            x.mul_(x)
            n //= 2
        return x
    return x.pow_(exponent)


def colour_gradients(rgb: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Each pixel's strongest colour gradient.

    Args:
        rgb: (B, 3, S, S) colour in [0, 1].

    Returns:
        (B, S, S) magnitude (colour units per pixel) and (B, S, S) orientation in [0, pi).
    """
    if rgb.ndim != 4 or rgb.shape[1] != 3:
        raise ValueError(f"colour_gradients expects (B, 3, S, S) colour, got {tuple(rgb.shape)}")
    p = F.pad(rgb.float(), (1, 1, 1, 1), mode="replicate")
    # Sobel by shifted differences (a unit ramp gives 1).
    dx = p[..., 2:] - p[..., :-2]  # (B, 3, S + 2, S)
    dy = p[..., 2:, :] - p[..., :-2, :]  # (B, 3, S, S + 2)
    gx = (dx[..., :-2, :] + 2 * dx[..., 1:-1, :] + dx[..., 2:, :]) / 8
    gy = (dy[..., :-2] + 2 * dy[..., 1:-1] + dy[..., 2:]) / 8
    sq = gx * gx + gy * gy  # (B, 3, S, S) squared magnitude per channel
    # The strongest channel by two comparisons: an argmax over three planes is several times slower.
    best, bx, by = sq[:, 0], gx[:, 0], gy[:, 0]
    for ch in (1, 2):
        up = sq[:, ch] > best
        best, bx, by = torch.where(up, sq[:, ch], best), torch.where(up, gx[:, ch], bx), torch.where(up, gy[:, ch], by)
    return best.sqrt(), torch.atan2(by, bx) % math.pi


def response_maps(rgb: torch.Tensor, spread: int = 3, sharpness: float = SHARPNESS,
                  min_gradient: float = QUERY_MIN_GRADIENT) -> torch.Tensor:
    """The queries' response to each orientation bin (LINE-2D's spread response maps, sharpened).

    Args:
        rgb: (Q, 3, S, S) colour in [0, 1].
        spread: side of the neighbourhood (odd) over which an orientation counts.
        sharpness: the exponent of ``|cos|`` (1: LINE-2D's own); min_gradient: the smallest
            gradient that counts (:data:`SHARPNESS`, :data:`QUERY_MIN_GRADIENT`).

    Returns:
        (Q, N_BINS * S * S) responses in [0, 1], bin-major: bin ``b`` at pixel (y, x) is at
        ``b * S * S + y * S + x``.
    """
    if spread < 1 or spread % 2 == 0:
        raise ValueError(f"retrieval.verify_spread must be an odd number >= 1, got {spread}")
    mag, theta = colour_gradients(rgb)
    sim = _sharpen(torch.cos(theta[:, None] - _CENTRES[None, :, None, None]).abs_(), sharpness)
    sim = sim * (mag[:, None] > min_gradient)
    return window_max(sim, spread).reshape(len(rgb), -1)


def gradient_features(rgb: torch.Tensor, mask: torch.Tensor, n_features: int = 64) -> tuple[torch.Tensor, torch.Tensor]:
    """Each template's strongest gradients on and around its silhouette.

    Args:
        rgb: (N, 3, S, S) colour in [0, 1]; mask: (N, 1, S, S) bool silhouette.
        n_features: features kept per template (fewer where it has fewer strong gradients).

    Returns:
        (N, n) int64 positions in :func:`response_maps`' layout and (N, n) bool: which are real.
    """
    mag, theta = colour_gradients(rgb)
    n, size = mag.shape[0], mag.shape[-1]
    # The outline's own gradient lies on the silhouette's border pixels and the one outside it.
    near = window_max(mask.float(), 3)[:, 0] > 0
    mag = mag * near
    # A 5x5 non-maximum suppression spreads the features over the outline instead of bunching
    # them on its strongest stretch.
    peak = (mag == window_max(mag, 5)) & (mag > MIN_GRADIENT)
    k = min(n_features, size * size)
    val, pos = (mag * peak).reshape(n, -1).topk(k, dim=1)
    bins = (theta.reshape(n, -1).gather(1, pos) / (math.pi / N_BINS)).long().clamp_(0, N_BINS - 1)
    return bins * size * size + pos, val > 0


def check_shift(shift: int, size: int) -> None:
    """Refuses a ``retrieval.verify_shift`` that is not a whole number of pixels below a quarter
    of the ``size`` px patch (a template moved further is mostly off the crop)."""
    if isinstance(shift, bool) or not isinstance(shift, int) or not 0 <= shift < size // 4:
        raise ValueError(f"retrieval.verify_shift must be an integer in [0, {size // 4}) pixels, got {shift!r}")


@dataclass(frozen=True)
class EdgeTemplates:
    """The templates' gradient features, for every in-plane roll tried.

    Attributes:
        rolls: (R,) roll angles, radians (0 for the templates as rendered).
        positions: (R, N, n) feature positions (:func:`gradient_features`).
        valid: (R, N, n) bool.
        shift: each template is scored at every whole offset within ``shift`` pixels of the
            query's centre (``retrieval.verify_shift``), its best offset counting.
    """

    rolls: torch.Tensor
    positions: torch.Tensor
    valid: torch.Tensor
    shift: int = 1

    @classmethod
    def from_patches(cls, rgb: torch.Tensor, mask: torch.Tensor, rolls_deg: Sequence[float] = (0.0,),
                     n_features: int = 64, chunk: int = 1024, shift: int = 1) -> EdgeTemplates:
        """Features of ``rgb`` (N, 3, S, S) uint8 templates with their (N, 1, S, S) bool
        silhouettes, rolled by each of ``rolls_deg`` (degrees; 0 is always included), scored
        within ``shift`` pixels."""
        if rgb.ndim != 4 or rgb.shape[1] != 3 or mask.shape != (rgb.shape[0], 1, *rgb.shape[2:]):
            raise ValueError(f"EdgeTemplates needs (N, 3, S, S) colour and (N, 1, S, S) masks, got "
                             f"{tuple(rgb.shape)} and {tuple(mask.shape)}")
        check_shift(shift, rgb.shape[-1])
        rolls = sorted({0.0, *map(float, rolls_deg)})
        pos, valid = [], []
        for deg in rolls:
            p_r, v_r = [], []
            for i in range(0, len(rgb), chunk):
                c, m = rgb[i:i + chunk], mask[i:i + chunk].bool()
                if deg:
                    angle = torch.full((len(c),), math.radians(deg))
                    c, _, m, _ = rotate_patches(c, torch.ones(len(c), 1, *c.shape[2:]), m, angle)
                else:
                    c = c.float() / 255 if c.dtype == torch.uint8 else c.float()
                p, v = gradient_features(c, m, n_features)
                p_r.append(p)
                v_r.append(v)
            pos.append(torch.cat(p_r))
            valid.append(torch.cat(v_r))
        return cls(torch.deg2rad(torch.tensor(rolls)), torch.stack(pos), torch.stack(valid), shift)

    def __len__(self) -> int:
        return self.positions.shape[1]

    def to_arrays(self) -> dict[str, np.ndarray]:
        """The features as plain arrays (int32 positions), for a cache; ``shift`` is not stored:
        it is how they are scored, not what they are."""
        return {"rolls": self.rolls.numpy(), "positions": self.positions.to(torch.int32).numpy(),
                "valid": self.valid.numpy()}

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, np.ndarray], shift: int = 1) -> EdgeTemplates:
        """The inverse of :meth:`to_arrays`, scored within ``shift`` pixels."""
        return cls(torch.from_numpy(arrays["rolls"]), torch.from_numpy(arrays["positions"]).long(),
                   torch.from_numpy(arrays["valid"]), shift)

    def scores(self, response: torch.Tensor, candidates: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Each candidate's best score over the rolls and offsets, and that roll.

        Args:
            response: (Q, N_BINS * S * S) the queries' :func:`response_maps`.
            candidates: (Q, C) template indices (-1: none; it scores -1).

        Returns:
            (Q, C) scores in [0, 1] (-1 for missing candidates) and (Q, C) roll angles, radians.
        """
        if len(response) != len(candidates):
            raise ValueError(f"{len(response)} query response maps for {len(candidates)} candidate rows")
        q, p = len(response), self.shift
        size = math.isqrt(response.shape[1] // N_BINS)
        if N_BINS * size * size != response.shape[1]:
            raise ValueError(f"response maps of {response.shape[1]} values are not {N_BINS} square bins")
        # Zero borders of ``shift`` pixels: a template moved off the patch loses those features.
        width = size + 2 * p
        padded = F.pad(response.reshape(q, N_BINS, size, size), (p, p, p, p)).reshape(q, -1)
        offsets = torch.tensor([dy * width + dx for dy in range(-p, p + 1) for dx in range(-p, p + 1)])
        ok = candidates >= 0
        c = candidates.clamp(min=0)
        n_r, n_o, (n_c, n_f) = len(self.rolls), len(offsets), (candidates.shape[1], self.positions.shape[2])
        best, arg = torch.empty(candidates.shape), torch.empty(candidates.shape, dtype=torch.long)
        # Every roll and offset in one gather per chunk of queries (a loop over the 45 pairs spent
        # its time in Python); chunks keep the index under about 4M entries.
        chunk = max(1, 4_000_000 // max(1, n_r * n_o * n_c * n_f))
        for i in range(0, q, chunk):
            cc = c[i:i + chunk]
            pos, valid = self.positions[:, cc].transpose(0, 1), self.valid[:, cc].transpose(0, 1)  # (q, R, C, n)
            b, yx = pos.div(size * size, rounding_mode="floor"), pos.remainder(size * size)
            at = b * width * width + (yx.div(size, rounding_mode="floor") + p) * width + yx.remainder(size) + p
            at = at[:, :, None] + offsets.view(1, 1, -1, 1, 1)  # (q, R, O, C, n)
            got = padded[i:i + chunk].gather(1, at.reshape(len(cc), -1)).reshape(at.shape)
            s = (got * valid[:, :, None]).sum(-1) / valid.sum(-1).clamp(min=1)[:, :, None]
            s = s.reshape(len(cc), n_r * n_o, n_c)  # (q, R x O, C), roll-major
            # argmax takes the first maximum: the lowest roll, then the first offset, on a tie.
            arg[i:i + chunk] = s.argmax(1)
            best[i:i + chunk] = s.gather(1, arg[i:i + chunk, None])[:, 0]
        roll = self.rolls[arg.div(n_o, rounding_mode="floor")]
        return torch.where(ok, best, torch.tensor(-1.0)), torch.where(ok, roll, torch.tensor(0.0))


def verify(matches: Matches, db_obj: torch.Tensor, db_q: torch.Tensor, templates: EdgeTemplates,
           response: torch.Tensor, keep: int | None = None) -> Matches:
    """Re-ranks each query's neighbours by their gradient score; the best one answers.

    Args:
        matches: the descriptor's matches, whose ``neighbours`` are the candidates.
        db_obj: (N,) template objects; db_q: (N, 4) template rotations.
        templates: the templates' :class:`EdgeTemplates` (the same N templates).
        response: (Q, N_BINS * S * S) the queries' :func:`response_maps`.
        keep: neighbours kept in the answer (the best ``keep`` by score; None: all).

    Returns:
        :class:`Matches` whose answer is the best-scoring candidate at its best roll; the
        neighbours are re-ordered by score, best first; ``distance`` stays the descriptor's
        distance to the answer's template; ``roll`` is the answer's roll.
    """
    if len(templates) != len(db_obj):
        raise ValueError(f"edge features of {len(templates)} templates for {len(db_obj)} templates")
    score, roll = templates.scores(response, matches.neighbours)
    order = torch.sort(score, dim=1, descending=True, stable=True).indices[:, :keep]
    nb, nd = matches.neighbours.gather(1, order), matches.distances.gather(1, order)
    best, angle = nb[:, 0].clamp(min=0), roll.gather(1, order[:, :1])[:, 0]
    q = rotate_pose(db_q[best], angle)
    return Matches(obj=db_obj[best], q=q, distance=nd[:, 0], neighbours=nb, distances=nd, best=best, roll=angle)
