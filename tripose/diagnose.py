"""Diagnosis entry point: where a trained run loses pose on real photos.

``python -m tripose.diagnose run_dir=<run> [ckpt=best|last|<file>] [out=<dir>] [overrides...]``

The run's config is composed again with the overrides on top (any BOP root: ``data=linemod
data.root=<root> data.real_train_fraction=0``), its templates and real test crops prepared
(cached), and the ladder of :mod:`tripose.analysis.ladder` measured on the test crops: the grid
oracle, renders of the test poses on black, on the real surroundings, at photo brightness, and
the real crops; on a BOP source whose ``retrieval.pose_refine`` is not ``none``, also the
crops' full poses refined on their frames (the ``real crops, refined`` rung, as ``tripose-evaluate
export=bop`` measures them; ``retrieval.pose_refine=none`` leaves it out). Into ``out`` (default
``<run>/diagnose/<data.name>``) go ``ladder.md``, ``ladder.json`` and ``worst_real_crops.png`` (the
32 worst real crops beside their matched template and the template nearest their GT pose), and
for the refined rung ``bop/`` (the BOP results CSV and the gallery of the refined poses).
"""
from __future__ import annotations

import logging
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig

from tripose.analysis.ladder import REFINED, ladder, refined_rung, rotations_of, worst_crops_figure
from tripose.analysis.plots import save_png
from tripose.data.atomic import write_json_atomic, write_text_atomic
from tripose.data.bop import BopObjects
from tripose.data.samples import PatchSpec, SampleSet
from tripose.data.scene_set import build_scenes
from tripose.data.sets import render_views
from tripose.data.source import RealFrames
from tripose.data.triplets import nearest_templates
from tripose.retrieval.aspect import aspect_tolerance
from tripose.run.bop_export import export_bop
from tripose.run.builders import build_datamodule, retrieval_settings
from tripose.run.config import validate
from tripose.run.folders import cpu_bf16, load_ensemble, open_run, parse_run_args, run_cli
from tripose.run.members import run_members

log = logging.getLogger(__name__)

#: Keys of this command (everything else is a config override).
OWN_KEYS = ("run_dir", "ckpt", "out")

USAGE = """usage: tripose-diagnose run_dir=<run> [ckpt=best|last|<file>] [out=<dir>] [overrides...]
       (or python -m tripose.diagnose ...)

The ladder of a trained run on its real test crops (or another BOP root's):
grid oracle | renders of the test poses on black | on the real surroundings | at photo brightness | real crops.
Example: python -m tripose.diagnose run_dir=outputs/real/runs/<time>
         python -m tripose.diagnose run_dir=<run> data.root=/data/bop/lmo data.real_train_fraction=0"""


def parse_args(argv: list[str]) -> tuple[dict[str, str], list[str]]:
    """Splits ``key=value`` arguments into this command's keys and config overrides."""
    return parse_run_args(argv, OWN_KEYS, "tripose.diagnose", USAGE)


def pose_renderer(meshes: Sequence, patch: PatchSpec) -> Callable[[torch.Tensor, torch.Tensor, np.ndarray], dict[str, np.ndarray]]:
    """The ladder's ``render_test_poses``: ``(obj (N,), q (N, 4), distances (N,)) -> arrays`` of
    the objects' ``meshes`` rendered at those poses and cut as the templates are (``patch``)."""

    def render_test_poses(obj: torch.Tensor, q: torch.Tensor, dist: np.ndarray) -> dict[str, np.ndarray]:
        from tripose.render.renderer import Renderer

        Rs = rotations_of(q)
        out: dict[str, np.ndarray] = {}
        side = patch.size * patch.render_scale
        with Renderer(side, side) as r:
            for o in obj.unique().tolist():
                sel = (obj == o).nonzero().squeeze(1).numpy()
                r.set_mesh(meshes[o])
                a = render_views(r, Rs[sel], dist[sel], patch, f"render test poses obj {o}")
                for k, v in a.items():
                    out.setdefault(k, np.zeros((len(obj), *v.shape[1:]), v.dtype))[sel] = v
        return out

    return render_test_poses


def diagnose(cfg: DictConfig, ckpt: Path, out_dir: Path, members: Sequence[Path] = ()) -> dict:
    """Measures the ladder and writes ``ladder.md``, ``ladder.json`` and ``worst_real_crops.png``;
    ``members``: the run's other networks (``members=K``), matched with it as an ensemble."""
    validate(cfg)
    t0 = time.perf_counter()
    dm = build_datamodule(cfg)
    if not isinstance(dm.objects, RealFrames):
        raise ValueError(f"the ladder needs real test crops (a BOP or BigBIRD source), not data={cfg.data.name}")
    dm.setup("test")  # refuses depth channels on colour-only frames, naming the channel set
    net = load_ensemble(cfg, ckpt, members)
    db, test = dm.sets["db"], dm.sets["test"]
    meshes = dm.objects.meshes()
    patch = dm.patch
    r = cfg.retrieval
    lad = ladder(net, dm.fmt, db, test, pose_renderer(meshes, patch), dm.names, dm.symmetries, cpu_bf16(cfg),
                 retrieval_settings(cfg), dm.cache_dir)
    pose_refine = str(r.get("pose_refine", "auto"))
    coarse = None
    if pose_refine != "none" and isinstance(dm.objects, BopObjects):
        # The same crops' full poses, estimated on their frames from their GT boxes and refined.
        poses = export_bop(cfg, dm, net, cpu_bf16(cfg), None, out_dir / "bop")
        lad.rows[REFINED], coarse = refined_rung(poses), refined_rung(poses, "test/pose_coarse")
    protocol = (f"data.crop={patch.crop}, retrieval k={r.k} refine={r.refine} vote={r.get('vote', False)} "
                f"inplane_tta={list(r.get('inplane_tta') or [])} aspect_tol={r.get('aspect_tol')}"
                + (f" verify={r.verify} verify_k={r.get('verify_k')} verify_rolls={list(r.get('verify_rolls') or [])} "
                   f"verify_shift={r.get('verify_shift', 1)}"
                   if r.get("verify") else "") + ", "
                f"{lad.n} real test crops of {cfg.data.root} (visib >= {cfg.data.get('min_visib')}, "
                f"real_train_fraction={cfg.data.get('real_train_fraction')}), checkpoint {ckpt}"
                + (f"; the refined rung: pose_refine={pose_refine}, GT boxes" if coarse else ""))
    md = (f"# Ladder of {ckpt.parent.parent}\n\n{protocol}\n\n{lad.table()}\n\n"
          f"Photo/render colour ratio over the objects' pixels: R {lad.ratio[0]:.2f}, G {lad.ratio[1]:.2f}, "
          f"B {lad.ratio[2]:.2f}.\n")
    result = {"protocol": protocol, "n": lad.n, "ratio": lad.ratio.tolist(),
              "rows": [{"input": k, **v} for k, v in lad.rows.items()], "time_s": time.perf_counter() - t0}
    if coarse:
        md += (f"The refined rung's full poses before refinement: acc_10 {coarse['acc_10']:.3f}, acc_20 "
               f"{coarse['acc_20']:.3f}, acc_20_all {coarse['acc_20_all']:.3f}, mean error "
               f"{coarse['mean_angle_err']:.1f} deg (the ray through the box corrects them; the real crops' "
               "rung does not).\n")
        result["refined_before"] = coarse
    train, source = dm.real_train_crops, "real training crops"
    if (train is None or not len(train)) and dm.scenes is not None:
        # No real crop trained (e.g. lmo_synthetic): the scene crops are cut from their visible
        # boxes as real crops are, so their boxes say as much about occlusion (cached; rendered on a miss).
        arrays, _ = build_scenes(meshes, dm.objects.key(), dm.views, patch, dm.scenes, dm.cache_dir)
        train, source = SampleSet.from_arrays(arrays, scene=True), "scene crops"
    if train is not None and len(train):
        # What retrieval.aspect_tol should be on this data: geometry of the training crops alone.
        near = nearest_templates(train.obj, train.q, db.obj, db.q, k=1)[:, 0]
        tol = aspect_tolerance(train.box_aspect(), db.box_aspect()[near])
        result["aspect_tol_train_p99"], result["aspect_tol_source"] = tol, source
        md += (f"Box-shape gate: the {len(train)} {source}' boxes differ from their GT-nearest templates' "
               f"by {tol:.3f} in |log(w/h)| at the 99th percentile (a retrieval.aspect_tol for this data; "
               f"the run's: {r.get('aspect_tol')}).\n")
    out_dir.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out_dir / "ladder.md", md)
    write_json_atomic(out_dir / "ladder.json", result)
    save_png(worst_crops_figure(lad, test, db, dm.names), out_dir / "worst_real_crops.png")
    log.info("ladder\n" + md)
    log.info(f"diagnosis in {out_dir}")
    return result


def main(argv: list[str] | None = None) -> dict:
    own, overrides = parse_args(sys.argv[1:] if argv is None else argv)
    ckpt, cfg, out_dir = open_run(own, overrides, "diagnose")
    return diagnose(cfg, ckpt, out_dir, run_members(own["run_dir"]))


def cli(prog: str = "tripose-diagnose") -> None:
    """The ``tripose-diagnose`` console script; ``prog`` names it in messages."""
    run_cli(main, prog, OWN_KEYS, USAGE)


if __name__ == "__main__":
    cli("tripose.diagnose")
