"""The one evaluation of descriptors against templates: match, then every figure.

The LightningModule's val/test epochs, ``tripose.evaluate``, its ``export=bop`` and
``tripose.diagnose``'s ladder all evaluate through :func:`evaluate_descriptors`, so a figure
means the same wherever it is printed.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import torch

from tripose.metrics.pose import retrieval_metrics
from tripose.retrieval.index import Index
from tripose.retrieval.match import Matches, RetrievalSettings, merge_rolled


@dataclass(frozen=True)
class Evaluation:
    """The figures of one query set and what they were computed from.

    Attributes:
        metrics: :func:`tripose.metrics.pose.retrieval_metrics`' flat dict (``<prefix>/...``).
        matches: the queries' answers (:class:`tripose.retrieval.match.Matches`).
        index: the templates' index (reusable for more queries against the same templates).
    """

    metrics: dict[str, float]
    matches: Matches
    index: Index


def evaluate_descriptors(
    f_db: torch.Tensor | None, db_obj: torch.Tensor, db_q: torch.Tensor, f_q: torch.Tensor,
    gt_obj: torch.Tensor, gt_q: torch.Tensor, settings: RetrievalSettings = RetrievalSettings(),
    names: Sequence[str] | None = None, prefix: str = "test", symmetries: Sequence[torch.Tensor] | None = None,
    index: Index | None = None, f_rolled: Sequence[tuple[float, torch.Tensor]] = (),
    aspect: tuple[torch.Tensor, torch.Tensor] | None = None, rolled_db_aspect: Sequence[torch.Tensor] = (),
    edges: tuple | None = None, subsets: Mapping[str, torch.Tensor] | None = None,
) -> Evaluation:
    """Matches query descriptors against the templates and computes the figures.

    Args:
        f_db: (N, D) template descriptors (unused when ``index`` is given).
        db_obj: (N,) template objects; db_q: (N, 4) template rotations (w, x, y, z).
        f_q: (Q, D) query descriptors.
        gt_obj: (Q,) the queries' true objects; gt_q: (Q, 4) their true rotations.
        settings: the matching (``retrieval``).
        names: object names for the per-object keys; prefix: the keys' prefix (``val``, ``test``).
        symmetries: per object, (n_o, 4) symmetry quaternions: adds the ``*_sym`` figures.
        index: an index already built over the templates' descriptors.
        f_rolled: (angle in radians, (Q, D) descriptors of the queries rolled in-plane by it):
            each query's most confident variant answers (:func:`tripose.retrieval.match.merge_rolled`).
        aspect: ((Q,) the queries' detection boxes', (N,) the templates' ``log(w/h)``): the box-shape
            gate of ``settings.aspect_tol``.
        rolled_db_aspect: per ``f_rolled`` variant, (N,) the templates' ``log(w/h)`` rolled back
            by its angle (:func:`tripose.retrieval.aspect.rolled_mask_log_aspects`); without
            them, the variants are gated on the plain templates' shapes.
        edges: (the templates' :class:`~tripose.retrieval.verify.EdgeTemplates`, the queries'
            response maps), for ``settings.verify`` (:func:`edge_inputs`).
        subsets: per name, a (Q,) bool mask of queries whose figures are also given under that
            name as the prefix (a real test set's ``tune`` and ``report`` crops,
            :mod:`tripose.data.tune_split`); the matches are the same, only the counting differs.
    """
    if index is None:
        if f_db is None:
            raise ValueError("evaluate_descriptors needs the template descriptors or their index")
        index = settings.index(f_db)
    m = settings.match(index, db_obj, db_q, f_q, aspect, edges)
    if f_rolled:
        shapes = list(rolled_db_aspect) or [None] * len(f_rolled)
        if len(shapes) != len(f_rolled):
            raise ValueError(f"{len(shapes)} rolled template shapes for {len(f_rolled)} rolled query sets")
        gates = [aspect if aspect is None or t is None else (aspect[0], t) for t in shapes]
        m = merge_rolled(m, [(a, settings.match(index, db_obj, db_q, f, g)) for (a, f), g in zip(f_rolled, gates)])
    metrics = retrieval_metrics(m.obj, m.q, gt_obj, gt_q, names, prefix, symmetries=symmetries)
    for name, sel in (subsets or {}).items():
        if len(sel) != len(gt_obj):
            raise ValueError(f"the {name!r} subset masks {len(sel)} queries, the set has {len(gt_obj)}")
        metrics.update(retrieval_metrics(m.obj[sel], m.q[sel], gt_obj[sel], gt_q[sel], names, name, symmetries=symmetries))
    return Evaluation(metrics, m, index)


def template_shapes(db, settings: RetrievalSettings) -> tuple[torch.Tensor, list[torch.Tensor]] | None:
    """The templates' side of the box-shape gate, computed once per template set: (N,) their box
    shapes and, per in-plane variant of ``settings``, (N,) those shapes rolled back by its angle
    (``db``: a :class:`tripose.data.samples.SampleSet`); None when ``settings`` has no gate."""
    if settings.aspect_tol is None:
        return None
    from tripose.retrieval.aspect import rolled_mask_log_aspects

    return db.box_aspect(), rolled_mask_log_aspects(db.object_mask(), settings.inplane_tta)


def gate_inputs(shapes: tuple[torch.Tensor, list[torch.Tensor]] | None, q_aspect: torch.Tensor) -> dict:
    """:func:`evaluate_descriptors`' box-shape keywords from :func:`template_shapes` and the
    queries' (Q,) box shapes; nothing without a gate."""
    if shapes is None:
        return {}
    return {"aspect": (q_aspect, shapes[0]), "rolled_db_aspect": shapes[1]}


def edge_templates(rgb: torch.Tensor, mask: torch.Tensor, settings: RetrievalSettings, cache_dir: str | None = None):
    """The templates' side of ``settings.verify``, computed once per template set from their
    (N, 3, S, S) uint8 colour and (N, 1, S, S) bool object masks (a set's ``rgb`` and
    ``object_mask()``): their :class:`~tripose.retrieval.verify.EdgeTemplates` at every roll of
    ``settings.verify_rolls``, through the cache in ``cache_dir`` (None: not cached); None when
    ``settings`` does not verify."""
    if settings.verify is None:
        return None
    from tripose.data.edge_cache import cached_edge_templates

    return cached_edge_templates(rgb, mask, settings.verify_rolls, settings.verify_shift, cache_dir)


def edge_inputs(templates, q_rgb: torch.Tensor) -> dict:
    """:func:`evaluate_descriptors`' ``edges`` keyword from :func:`edge_templates` and the queries'
    (Q, 3, S, S) colour (uint8, or float in [0, 1]); nothing without a verification."""
    if templates is None:
        return {}
    from tripose.retrieval.verify import response_maps

    rgb = q_rgb.float() / 255 if q_rgb.dtype == torch.uint8 else q_rgb.float()
    return {"edges": (templates, response_maps(rgb))}
