"""Evaluation entry point: a trained run on any data.

``python -m tripose.evaluate run_dir=<run> [ckpt=best|last|<file>] [ensemble=<run>,...] [out=<dir>] [export=bop] [overrides...]``

The run's config is composed again with the overrides on top (``data=linemod data.root=...``,
``data.real_train_fraction=0`` to test on every real crop of a new root, ``retrieval.k=5
retrieval.refine=true``), its templates and test set prepared (cached), the checkpoint's weights
loaded (``weights_only``; a run trained with ``members=K`` brings its members' best checkpoints,
and ``ensemble=`` other runs' too, their descriptors concatenated to the run's:
:class:`tripose.models.ensemble.DescriptorEnsemble`), and into ``out`` (default ``<run>/eval/<data.name>``) go:
``metrics.json`` (DESIGN.md's format), ``per_object.csv``, ``confusion.csv`` / ``confusion.png``
and ``angle_error_histogram.png``; with ``export=bop`` (a BOP source) also
``tripose_<dataset>-<split>.csv``, the BOP19 results of full 6D poses estimated from each test
instance's GT box as the detection (:class:`tripose.predictor.Predictor`).
"""
from __future__ import annotations

import logging
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import torch
from omegaconf import DictConfig

from tripose.analysis.plots import angle_error_histogram, confusion_matrix, save_png
from tripose.data.atomic import write_json_atomic, write_text_atomic
from tripose.data.tune_split import ROLES
from tripose.metrics.evaluation import edge_inputs, edge_templates, evaluate_descriptors, gate_inputs, template_shapes
from tripose.metrics.intervals import rate_intervals
from tripose.metrics.retrieval import AngularAccuracy
from tripose.retrieval.embed import embed_rolled
from tripose.run.bop_export import export_bop
from tripose.run.builders import build_datamodule, retrieval_settings
from tripose.run.config import ConfigError, has_real_frames, validate
from tripose.run.folders import cpu_bf16, load_ensemble, open_run, parse_members, parse_run_args, run_cli
from tripose.run.members import run_members
from tripose.run.outputs import bop_line, format_table, per_object_csv, summary_line
from tripose.run.runtime import keep_freed_memory, resolve_device

log = logging.getLogger(__name__)

#: Keys of this command (everything else is a config override).
OWN_KEYS = ("run_dir", "ckpt", "out", "export", "detections", "device", "ensemble", "subset")
USAGE = """usage: tripose-evaluate run_dir=<run> [ckpt=best|last|<file>] [ensemble=<run>[,<run>...]] [out=<dir>]
                        [export=bop [detections=<file>]] [subset=tune|report] [overrides...]
       (or python -m tripose.evaluate ...)

A trained run's metrics on its test set or on other data; with export=bop (a BOP source) also the
BOP19 results CSV of 6D poses from each test instance's GT box (or from the boxes of a BOP
default-detection JSON, detections=<file>), scored with BOP's MSSD, MSPD, ADD(-S).
Keys: run_dir (required), ckpt (default best), ensemble (other runs, e.g. other seeds, whose best
checkpoints' descriptors join the run's), out (default <run>/eval/<data.name>), export, detections,
device (auto: a GPU if torch sees one | cpu | cuda), subset (tune | report: the table, per_object.csv
and plots of that part of the real test crops; metrics.json always has test/, tune/ and report/);
anything else is a config override of the run's config (data=..., retrieval.k=5, ...).
Example: tripose-evaluate run_dir=outputs/lmo_colour/runs/<time> export=bop
         tripose-evaluate run_dir=<run> data=linemod data.root=/data/bop/lmo data.real_train_fraction=0"""


def parse_args(argv: list[str]) -> tuple[dict[str, str], list[str]]:
    """Splits ``key=value`` arguments into this command's keys and config overrides."""
    return parse_run_args(argv, OWN_KEYS, "tripose.evaluate", USAGE)


def evaluate(cfg: DictConfig, ckpt: Path, out_dir: Path, export: str | None = None,
             detections: str | None = None, device: str = "auto", members: Sequence[Path] = (),
             subset: str | None = None) -> dict[str, float]:
    """Embeds templates and test samples with the checkpoint's network, matches, writes the outputs.

    With ``export="bop"`` (a BOP source), also the BOP19 results CSV of full 6D poses; with
    ``members`` (other runs), their best checkpoints join the network as an ensemble. A real test
    set's figures come for all its crops (``test/``) and for its ``tune`` and ``report`` frames
    (:mod:`tripose.data.tune_split`); ``subset`` picks which of them the table, ``per_object.csv``
    and the plots show.
    """
    if export not in (None, "bop"):
        raise ValueError(f"export must be 'bop' or absent, got {export!r}")
    if detections and export != "bop":
        raise ValueError("detections=<file> gives the boxes of export=bop: add export=bop")
    if subset not in (None, *ROLES):
        raise ConfigError(f"subset must be one of {list(ROLES)} (or absent: every test crop), got {subset!r}")
    if subset is not None and not has_real_frames(cfg):
        raise ConfigError(f"subset={subset}: the tune and report crops are parts of a real test set, but the run's "
                          f"test set (data={cfg.data.name}) is rendered; evaluate on real frames (data=linemod "
                          "data.root=...) or leave subset out")
    dev = resolve_device(device)
    validate(cfg)
    keep_freed_memory()
    t0 = time.perf_counter()
    dm = build_datamodule(cfg)
    dm.setup("test")
    net = load_ensemble(cfg, ckpt, members).to(dev)
    bf16 = cpu_bf16(cfg)
    db, test = dm.sets["db"], dm.sets["test"]
    f_db, f_q = dm.embed(net, "db", bf16), dm.embed(net, "test", bf16)
    settings = retrieval_settings(cfg)
    rolled = embed_rolled(net, dm.fmt, test.rgb, test.depth, test.mask, settings.inplane_tta, bf16, dm.eval_batch_size)
    ev = evaluate_descriptors(f_db, db.obj, db.q, f_q, test.obj, test.q, settings, dm.names, "test", dm.symmetries,
                              f_rolled=rolled, subsets=dm.test_subsets,
                              **gate_inputs(template_shapes(db, settings), test.box_aspect()),
                              **edge_inputs(edge_templates(db.rgb, db.object_mask(), settings, dm.cache_dir), test.rgb))
    metrics, res, index = dict(ev.metrics), ev.matches, ev.index
    if export == "bop":
        metrics.update(export_bop(cfg, dm, net, bf16, index, out_dir, detections))
    metrics.update({"time/evaluate_s": time.perf_counter() - t0, "eval/templates": float(len(db)),
                    "eval/networks": float(1 + len(members))})
    metrics.update(rate_intervals(metrics))
    write_json_atomic(out_dir / "metrics.json", metrics)
    shown = subset or "test"
    sel = dm.test_subsets[subset] if subset else torch.ones(len(test), dtype=torch.bool)
    write_text_atomic(out_dir / "per_object.csv", per_object_csv(metrics, dm.names, shown))
    m, fig = confusion_matrix(res.obj[sel], test.obj[sel], dm.names)
    save_png(fig, out_dir / "confusion.png")
    write_text_atomic(out_dir / "confusion.csv", "\n".join(",".join(map(str, row)) for row in m) + "\n")
    acc = AngularAccuracy()
    acc.update(res.obj[sel], res.q[sel], test.obj[sel], test.q[sel])
    title = f"{cfg.data.name}{f' ({subset} crops)' if subset else ''}: {int(sel.sum())} queries"
    save_png(angle_error_histogram(*acc.histogram(), title), out_dir / "angle_error_histogram.png")
    log.info(f"{shown} figures\n" + format_table(metrics, dm.names, shown))
    for prefix in ("test", *ROLES):
        if f"{prefix}/n" in metrics and prefix != "test":
            log.info(f"{prefix} crops: {summary_line(metrics, prefix)}")
        if f"{prefix}/bop/ar_mssd" in metrics:
            log.info(f"{prefix}: {bop_line(metrics, f'{prefix}/bop')}")
    joined = f" with {len(members)} more network(s) ({', '.join(map(str, members))})" if members else ""
    log.info(f"evaluated {ckpt}{joined} on {len(test)} queries against {len(db)} templates; outputs in {out_dir}")
    return metrics


def main(argv: list[str] | None = None) -> dict[str, float]:
    own, overrides = parse_args(sys.argv[1:] if argv is None else argv)
    ckpt, cfg, out_dir = open_run(own, overrides, "eval")
    members = [*run_members(own["run_dir"]), *parse_members(own.get("ensemble"))]
    return evaluate(cfg, ckpt, out_dir, own.get("export"), own.get("detections"), own.get("device", "auto"), members,
                    own.get("subset"))


def cli(prog: str = "tripose-evaluate") -> None:
    """The ``tripose-evaluate`` console script; ``prog`` names it in messages."""
    run_cli(main, prog, OWN_KEYS, USAGE)


if __name__ == "__main__":
    cli("tripose.evaluate")
