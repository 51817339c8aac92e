"""A trained run's figures on its test set or other data, and the files ``tripose-evaluate``
writes (the entry point :mod:`tripose.evaluate` and a training run's ``test_poses`` call it)."""
from __future__ import annotations

import logging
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
from tripose.run.folders import cpu_bf16, load_ensemble
from tripose.run.outputs import bop_line, format_table, per_object_csv, summary_line
from tripose.run.runtime import keep_freed_memory, resolve_device

log = logging.getLogger("tripose.evaluate")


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
