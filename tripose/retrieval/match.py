"""Matching queries to templates: k nearest neighbours, and an optional rotation refinement.

1-NN (the paper) answers with the nearest template's object and pose, so its rotation error
can never fall below the template spacing. With ``refine``, the rotation is instead the
distance-weighted average of the top-k neighbours that show the top-1's object at a pose near
the top-1's; that interpolates between grid poses. Neighbours far from the top-1's pose (the
other side of a symmetric object, say) are left out, since averaging across them gives a pose
that none of them supports. With ``vote``, the object is the one the top-k favour (inverse
distance weights), not the top-1's alone. With ``aspect_tol``, the neighbours are the nearest
templates whose silhouette box has the detection box's shape (:mod:`tripose.retrieval.aspect`).
With ``verify="edges"``, the nearest ``verify_k`` are re-ranked by how well their image gradients
line up with the query's, and the best answers (:mod:`tripose.retrieval.verify`).
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

from tripose.geometry.quaternion import quaternion_angle, rotate_pose
from tripose.retrieval.aspect import aspect_allowed
from tripose.retrieval.index import Index
from tripose.retrieval.matches import Matches
from tripose.retrieval.verify import verify

#: Neighbours fetched per query before the box-shape gate keeps the first k allowed ones.
GATE_FETCH = 256


@dataclass(frozen=True)
class RetrievalSettings:
    """How queries are matched (the ``retrieval`` config group): the index's ``backend`` and
    ``kind`` (:class:`~tripose.retrieval.index.Index`), and :func:`match`'s ``k``, ``refine`` and
    ``vote``. The defaults are the paper's exact 1-NN."""

    backend: str = "auto"
    kind: str = "flat"
    k: int = 1
    refine: bool = False
    vote: bool = False
    #: In-plane rolls of each query, degrees, matched besides the query itself (``tripose.evaluate``
    #: and a run's ensemble figures): the most confident match wins (:func:`merge_rolled`).
    inplane_tta: tuple[float, ...] = ()
    #: The largest ``|log(w/h)|`` difference between a query's detection box and a candidate
    #: template's silhouette box (None: no gate; :mod:`tripose.retrieval.aspect`).
    aspect_tol: float | None = None
    #: Re-rank the nearest ``verify_k`` templates by their gradients against the query's colour
    #: (:mod:`tripose.retrieval.verify`): None, or ``"edges"``. It picks object and pose itself,
    #: each template also tried rolled by ``verify_rolls`` (degrees) and shifted by up to
    #: ``verify_shift`` pixels, so ``refine``, ``vote`` and ``inplane_tta`` are not combined with
    #: it (the config check says so).
    verify: str | None = None
    verify_k: int = 50
    verify_rolls: tuple[float, ...] = (-10.0, -5.0, 5.0, 10.0)
    verify_shift: int = 1

    def index(self, descriptors: torch.Tensor) -> Index:
        """The templates' index under these settings; ``descriptors`` (N, D)."""
        return Index(descriptors, self.backend, self.kind)

    def match(self, index: Index, db_obj: torch.Tensor, db_q: torch.Tensor, queries: torch.Tensor,
              aspect: tuple[torch.Tensor, torch.Tensor] | None = None, edges=None) -> Matches:
        """:func:`match` under these settings; ``aspect`` = ((Q,) queries', (N,) templates'
        ``log(w/h)``) applies ``aspect_tol`` (without it, or without a tolerance, no gate).
        ``edges`` = (the templates' :class:`~tripose.retrieval.verify.EdgeTemplates`, the queries'
        (Q, ...) :func:`~tripose.retrieval.verify.response_maps`) is needed with ``verify``."""
        gate = aspect if self.aspect_tol is not None else None
        if self.verify is None:
            return match(index, db_obj, db_q, queries, self.k, self.refine, vote=self.vote, aspect=gate,
                         aspect_tol=self.aspect_tol)
        if edges is None:
            raise ValueError(f"retrieval.verify={self.verify} needs the templates' edge features and the queries' colour")
        m = match(index, db_obj, db_q, queries, max(self.k, self.verify_k), aspect=gate, aspect_tol=self.aspect_tol)
        return verify(m, db_obj, db_q, *edges, keep=self.k)


def average_quaternions(q: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """Weighted mean rotation (Markley et al. 2007): the top eigenvector of sum_i w_i q_i q_i^T.

    Sign-free (q and -q are the same rotation), unlike a plain weighted sum.

    Args:
        q: (Q, k, 4) unit quaternions.
        w: (Q, k) non-negative weights (rows with all zeros are not allowed).

    Returns:
        (Q, 4) unit quaternions with w >= 0.
    """
    M = torch.einsum("qk,qki,qkj->qij", w.double(), q.double(), q.double())
    _, vecs = torch.linalg.eigh(M)  # ascending eigenvalues
    mean = vecs[..., -1]
    return torch.where(mean[:, :1] < 0, -mean, mean).to(q.dtype)


def match(
    index: Index, db_obj: torch.Tensor, db_q: torch.Tensor, queries: torch.Tensor, k: int = 1,
    refine: bool = False, refine_max_deg: float = 25.0, vote: bool = False,
    aspect: tuple[torch.Tensor, torch.Tensor] | None = None, aspect_tol: float | None = None,
) -> Matches:
    """Matches query descriptors against the templates.

    Args:
        index: the templates' descriptors (N of them).
        db_obj: (N,) template objects; db_q: (N, 4) template rotations.
        queries: (Q, D) query descriptors.
        k: neighbours kept (and averaged over, with ``refine``).
        refine: average the rotations of the top-1's object among the top-k, weighted by inverse
            descriptor distance, keeping neighbours within ``refine_max_deg`` of the top-1's pose.
        vote: the object is the one with the largest sum of inverse descriptor distances over
            the top-k (not the top-1's alone), and its nearest neighbour takes the top-1's place.
        aspect: ((Q,) the queries' detection boxes', (N,) the templates' silhouette boxes'
            ``log(w / h)``), with ``aspect_tol``: the k neighbours are the nearest templates within
            the tolerance among the :data:`GATE_FETCH` nearest (a query with none there keeps its
            plain neighbours: the descriptor is then all the evidence there is).

    Returns:
        :class:`Matches`.
    """
    if aspect is not None and aspect_tol is not None:
        d, i = _gated_search(index, queries, k, aspect[0], aspect[1], aspect_tol)
    else:
        d, i = index.search(queries, k=k)
    valid = i >= 0
    i_safe = i.clamp(min=0)
    first = torch.zeros(len(i), dtype=torch.long)  # the answer's position among the neighbours
    if vote and i.shape[1] > 1:
        w = valid / (d.clamp(min=0).sqrt() + 1e-6)
        n_obj = int(db_obj.max()) + 1 if len(db_obj) else 1
        votes = torch.zeros(len(i), n_obj, dtype=w.dtype).scatter_add_(1, db_obj[i_safe], w)
        winner = votes.argmax(1)
        first = ((db_obj[i_safe] == winner[:, None]) & valid).float().argmax(1)
    best = i_safe.gather(1, first[:, None])[:, 0]
    obj, q = db_obj[best], db_q[best]
    if refine and i.shape[1] > 1:
        nq = db_q[i_safe]  # (Q, k, 4)
        near = quaternion_angle(nq, q[:, None, :].expand_as(nq)) <= torch.deg2rad(torch.tensor(refine_max_deg))
        keep = valid & (db_obj[i_safe] == obj[:, None]) & near
        keep[torch.arange(len(i)), first] = True  # the answer's own template always counts
        # Inverse L2 distance, floored so that an exact hit does not take all the weight of its neighbours
        # unless it is far closer than they are.
        l2 = d.clamp(min=0).sqrt()
        l2_best = l2.gather(1, first[:, None])
        w = keep / (l2 + 1e-3 * l2_best + 1e-12)
        q = average_quaternions(nq, w)
    return Matches(obj=obj, q=q, distance=d.gather(1, first[:, None])[:, 0], neighbours=i, distances=d, best=best)


def _gated_search(index: Index, queries: torch.Tensor, k: int, q_aspect: torch.Tensor, db_aspect: torch.Tensor,
                  tol: float) -> tuple[torch.Tensor, torch.Tensor]:
    """(Q, k) distances and indices of the nearest templates the box shape allows (-1 / inf pads)."""
    if len(q_aspect) != len(queries):
        raise ValueError(f"{len(q_aspect)} query box shapes for {len(queries)} queries")
    d, i = index.search(queries, k=max(k, GATE_FETCH))
    if i.numel() and len(db_aspect) <= int(i.max()):
        raise ValueError(f"{len(db_aspect)} template box shapes for an index of more templates")
    ok = aspect_allowed(q_aspect.to(d.device), db_aspect.to(d.device), i, tol)
    ok |= ~ok.any(1, keepdim=True)  # nothing allowed: the plain neighbours
    # Allowed neighbours first, each group in distance order (a stable sort on the flag).
    order = torch.sort((~ok).to(torch.int8), dim=1, stable=True).indices[:, :k]
    d, i, ok = d.gather(1, order), i.gather(1, order), ok.gather(1, order)
    return torch.where(ok, d, torch.inf), torch.where(ok, i, -1)


def merge_rolled(plain: Matches, rolled: list[tuple[float, Matches]]) -> Matches:
    """Per query, the most confident of its matches: as given, or rolled in-plane by an angle.

    A query rolled by ``a`` looks like the object at ``Rz(a) R`` (:func:`tripose.augment.inplane.rotate_patches`),
    so a rolled match's rotation is rolled back by ``-a``. The neighbours and their distances stay
    those of the winning variant.

    Args:
        plain: the queries' own matches.
        rolled: (angle in radians, the matches of the queries rolled by it).
    """
    obj, q, dist = plain.obj.clone(), plain.q.clone(), plain.distance.clone()
    nb, nd, best = plain.neighbours.clone(), plain.distances.clone(), plain.best.clone()
    for angle, m in rolled:
        win = m.distance < dist
        if not win.any():
            continue
        back = rotate_pose(m.q[win], torch.full((int(win.sum()),), -float(angle), dtype=m.q.dtype))
        obj[win], q[win], dist[win] = m.obj[win], back, m.distance[win]
        nb[win], nd[win], best[win] = m.neighbours[win], m.distances[win], m.best[win]
    return Matches(obj=obj, q=q, distance=dist, neighbours=nb, distances=nd, best=best)
