"""Where a trained run loses pose on real photos: the ladder from the template grid to the photos.

Each rung changes one thing on the way from the ideal to the real test crops, on the same
instances and poses:

1. ``grid oracle``: the template nearest the GT pose (same object): the grid's own limit.
2. ``renders on black``: each test pose rendered as a template is (same crop), matched.
3. ``renders on real surroundings``: those renders pasted over the real crops' pixels, so the
   object is the rendered one and everything around it is the photo's.
4. ``... at photo brightness``: the same, with the render's colour scaled per channel by the
   measured photo/render ratio over the object's pixels.
5. ``real crops``: the photos themselves.
6. ``real crops, refined`` (:func:`refined_rung`, BOP sources): the same crops' full 6D poses
   estimated on their frames from the GT boxes, as ``tripose-evaluate export=bop`` does, and
   refined against the image (:mod:`tripose.refine`). Its rotation error is the full pose's, so
   it also counts what the ray through the box adds; the same frames' unrefined poses are given
   beside it.

The drop between two rungs is what that difference costs the network; the grid oracle bounds
what 1-NN can reach at all. Every other rung is matched as the run's test is (the ``retrieval``
group: k, refine, vote, the in-plane variants and the box-shape gate; a render's box is its
silhouette's, a real crop's its detection box).
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import torch
from matplotlib.figure import Figure

from tripose.data.patches import InputFormat
from tripose.data.samples import SampleSet
from tripose.data.triplets import nearest_templates
from tripose.geometry.quaternion import quaternion_angle, quaternion_to_matrix
from tripose.metrics.evaluation import edge_inputs, edge_templates, evaluate_descriptors, gate_inputs, template_shapes
from tripose.metrics.pose import retrieval_metrics, symmetric_angle_error
from tripose.retrieval.aspect import mask_log_aspect
from tripose.retrieval.embed import embed, embed_rolled
from tripose.retrieval.match import Matches, RetrievalSettings

#: The rungs, in order.
RUNGS = ("grid oracle", "renders on black", "renders on real surroundings", "... at photo brightness", "real crops")
#: The columns of the ladder's table.
COLUMNS = ("classification", "acc_10", "acc_20", "acc_40", "acc_20_all", "mean_angle_err")
#: The rung of the refined full poses, after :data:`RUNGS` where the source has frames.
REFINED = "real crops, refined"


@dataclass
class Ladder:
    """The ladder of one run on one test set.

    Attributes:
        rows: per rung (:data:`RUNGS`), its figures (:data:`COLUMNS`, plus ``acc_20_sym`` with
            symmetries) over the same instances.
        ratio: (3,) the photo/render colour ratio (R, G, B) over the objects' pixels.
        real_error: (N,) rotation error of each real crop's match, degrees (180 where the object is wrong).
        real_match: (N,) the matched template of each real crop; grid_nearest: (N,) the template
            nearest its GT pose.
        n: test instances.
    """

    rows: dict[str, dict[str, float]]
    ratio: np.ndarray
    real_error: torch.Tensor
    real_match: torch.Tensor
    grid_nearest: torch.Tensor
    n: int

    def table(self) -> str:
        """A markdown table, one row per rung."""
        cols = list(COLUMNS) + (["acc_20_sym"] if any("acc_20_sym" in r for r in self.rows.values()) else [])
        lines = ["| input | " + " | ".join(cols) + " |", "|---" * (len(cols) + 1) + "|"]
        for rung, r in self.rows.items():
            vals = ["-" if c not in r else f"{r[c]:.1f}" if c == "mean_angle_err" else f"{r[c]:.3f}" for c in cols]
            lines.append(f"| {rung} | " + " | ".join(vals) + " |")
        return "\n".join(lines)


def _columns(m: dict[str, float]) -> dict[str, float]:
    """The table's columns of a ``retrieval_metrics`` dict with prefix ``x``."""
    out = {c: m[f"x/{c}"] for c in COLUMNS}
    if "x/acc_20_sym" in m:
        out["acc_20_sym"] = m["x/acc_20_sym"]
    return out


def network_inputs(fmt: InputFormat, rgb: torch.Tensor, depth: torch.Tensor, chunk: int = 512) -> list[torch.Tensor]:
    """Network inputs of (N, 3, S, S) float colour and (N, 1, S, S) depth, by chunks."""
    return [fmt(rgb[i: i + chunk], depth[i: i + chunk]) for i in range(0, len(rgb), chunk)]


def ladder(
    net: torch.nn.Module, fmt: InputFormat, db: SampleSet, test: SampleSet,
    render_test_poses: Callable[[torch.Tensor, torch.Tensor, np.ndarray], dict[str, np.ndarray]],
    names: Sequence[str], symmetries: Sequence[torch.Tensor] | None = None, bf16: bool = False,
    retrieval: RetrievalSettings = RetrievalSettings(), cache_dir: str | None = None,
) -> Ladder:
    """Measures the ladder.

    Args:
        net: the run's network; fmt: its input format.
        db: the templates; test: the real test crops (their ``centre`` gives each one's distance).
        render_test_poses: ``(obj (N,), q (N, 4), distances (N,)) -> arrays`` of renders cut as
            the templates are (:func:`tripose.data.sets.render_views` per object): ``rgb``,
            ``depth``, ``mask`` and their own stored ``q``, in the order given.
        names, symmetries: the objects' names and symmetry quaternions (for ``acc_20_sym``).
        bf16, retrieval: as the run evaluates; cache_dir: where the verification's template
            features are cached (None: not cached).
    """
    index = retrieval.index(embed(net, network_inputs(fmt, db.rgb.float() / 255, db.depth.float()), bf16))
    rows: dict[str, dict[str, float]] = {}
    shapes = template_shapes(db, retrieval)  # the gate's template side, the same for every rung
    edges = edge_templates(db.rgb, db.object_mask(), retrieval, cache_dir)  # and the verification's

    def rung(name: str, rgb: torch.Tensor, depth: torch.Tensor, mask: torch.Tensor, gt_q: torch.Tensor,
             shape: torch.Tensor) -> Matches:
        # Matched as the run's test matches: its in-plane variants, box-shape gate and verification too
        # (``shape``: each query's box, log(w/h)).
        f = embed(net, network_inputs(fmt, rgb, depth), bf16)
        # Rolled from 8-bit colour, as tripose.evaluate rolls the stored crops.
        rolled = embed_rolled(net, fmt, (rgb * 255).round().to(torch.uint8), depth, mask, retrieval.inplane_tta, bf16)
        ev = evaluate_descriptors(None, db.obj, db.q, f, test.obj, gt_q, retrieval, names, "x", symmetries, index,
                                  f_rolled=rolled, **gate_inputs(shapes, shape), **edge_inputs(edges, rgb))
        rows[name] = _columns(ev.metrics)
        return ev.matches

    nearest = nearest_templates(test.obj, test.q, db.obj, db.q, k=1)[:, 0]
    rows[RUNGS[0]] = _columns(retrieval_metrics(test.obj, db.q[nearest], test.obj, test.q, names, "x", symmetries=symmetries))

    s = synthetic_rungs(test, render_test_poses)
    for name in RUNGS[1:4]:
        rung(name, s.rgb[name], s.depth[name], s.mask, s.q, s.shape)
    m = rung(RUNGS[4], test.rgb.float() / 255, test.depth.float(), test.mask, test.q, test.box_aspect())
    err = torch.rad2deg(quaternion_angle(m.q.double(), test.q.double()))
    if symmetries is not None:
        err = torch.minimum(err, symmetric_angle_error(m.q, test.obj, test.q, symmetries))
    err = torch.where(m.obj == test.obj, err, torch.full_like(err, 180.0))
    return Ladder(rows, s.ratio, err, m.best, nearest, len(test))


def refined_rung(metrics: dict[str, float], prefix: str = "test/pose") -> dict[str, float]:
    """The ladder's columns of full poses from their per-crop accuracies (``<prefix>/acc_{a}_all``
    over every crop, a wrong object a miss; ``classification``; ``mean_angle_err`` of the
    recognised), as ``tripose.run.bop_export`` measures them; ``acc_{a}`` is over the recognised
    crops, as in the other rungs. Those errors are already the least over the object's
    symmetries, so ``acc_20_sym`` is ``acc_20``."""
    cls = metrics[f"{prefix}/classification"]
    row = {"classification": cls, "acc_20_all": metrics[f"{prefix}/acc_20_all"],
           "mean_angle_err": metrics[f"{prefix}/mean_angle_err"]}
    for a in (10, 20, 40):
        row[f"acc_{a}"] = metrics[f"{prefix}/acc_{a}_all"] / cls if cls > 0 else 0.0
    return {**{c: row[c] for c in COLUMNS}, "acc_20_sym": row["acc_20"]}


@dataclass
class SyntheticRungs:
    """The inputs of the ladder's rendered rungs, one per real test crop.

    Attributes:
        rgb, depth: per rung (``RUNGS[1:4]``), (N, 3, S, S) colour in [0, 1] and (N, 1, S, S) depth.
        mask: (N, 1, S, S) the renders' silhouettes; q: (N, 4) their rotations (the crops' GT,
            as stored after cutting); shape: (N,) their boxes' ``log(w/h)``.
        ratio: (3,) the photo/render colour ratio (R, G, B) over the objects' pixels.
    """

    rgb: dict[str, torch.Tensor]
    depth: dict[str, torch.Tensor]
    mask: torch.Tensor
    q: torch.Tensor
    shape: torch.Tensor
    ratio: np.ndarray


def synthetic_rungs(test: SampleSet, render_test_poses: Callable[[torch.Tensor, torch.Tensor, np.ndarray], dict[str, np.ndarray]]) -> SyntheticRungs:
    """Renders the real test crops' poses (:func:`ladder`'s ``render_test_poses``) and builds the
    rungs from them: on black, pasted over the crops' own pixels, and there dimmed per channel
    to the photos' brightness over the objects."""
    dist = test.centre.norm(dim=1).double().numpy() if test.centre is not None else np.full(len(test), 1.0)
    r = render_test_poses(test.obj, test.q, dist)
    r_rgb = torch.from_numpy(r["rgb"]).float() / 255
    r_depth = torch.from_numpy(r["depth"]).float()
    r_mask = torch.from_numpy(r["mask"])
    real_rgb, real_depth = test.rgb.float() / 255, test.depth.float()
    obj_px = r_mask.expand_as(r_rgb)
    ratio = np.array([float(real_rgb[:, c][obj_px[:, c]].sum() / r_rgb[:, c][obj_px[:, c]].sum().clamp(min=1e-6))
                      for c in range(3)])
    dim = (r_rgb * torch.tensor(ratio, dtype=torch.float32).view(1, 3, 1, 1)).clamp(0, 1)
    on_real_depth = torch.where(r_mask, r_depth, real_depth)
    rgb = {RUNGS[1]: r_rgb, RUNGS[2]: torch.where(r_mask, r_rgb, real_rgb), RUNGS[3]: torch.where(r_mask, dim, real_rgb)}
    depth = {RUNGS[1]: r_depth, RUNGS[2]: on_real_depth, RUNGS[3]: on_real_depth}
    # A render is cut from its silhouette's box.
    return SyntheticRungs(rgb, depth, r_mask, torch.from_numpy(r["q"]).float(), mask_log_aspect(r_mask), ratio)


def worst_crops_figure(lad: Ladder, test: SampleSet, db: SampleSet, names: Sequence[str], n: int = 32) -> Figure:
    """The ``n`` worst real crops (wrong object first, then the largest rotation error), each
    beside its matched template and the template nearest its GT pose."""
    order = torch.argsort(lad.real_error, descending=True, stable=True)[:n]
    cols, groups = 4, 3
    rows = (len(order) + cols - 1) // cols
    fig = Figure(figsize=(cols * groups * 1.1, rows * 1.35), dpi=100)

    def show(ax, img: torch.Tensor, title: str) -> None:
        ax.imshow(img.permute(1, 2, 0).numpy())
        ax.set_title(title, fontsize=6)
        ax.set_xticks([])
        ax.set_yticks([])

    for k, i in enumerate(order.tolist()):
        r, c = divmod(k, cols)
        j, g = int(lad.real_match[i]), int(lad.grid_nearest[i])
        err = float(lad.real_error[i])
        base = r * cols * groups + c * groups + 1
        show(fig.add_subplot(rows, cols * groups, base), test.rgb[i],
             f"real {names[int(test.obj[i])]}" + (" (wrong obj)" if err >= 180 else f" {err:.0f}°"))
        show(fig.add_subplot(rows, cols * groups, base + 1), db.rgb[j], f"match {names[int(db.obj[j])]}")
        show(fig.add_subplot(rows, cols * groups, base + 2), db.rgb[g], "GT-nearest")
    fig.tight_layout(pad=0.3)
    return fig


def rotations_of(q: torch.Tensor) -> np.ndarray:
    """(N, 4) quaternions -> (N, 3, 3) rotation matrices (float64)."""
    return quaternion_to_matrix(q.double().numpy())
