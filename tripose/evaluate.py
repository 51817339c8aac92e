"""Evaluation entry point: a trained run on any data.

``python -m tripose.evaluate run_dir=<run> [ckpt=best|last|<file>] [out=<dir>] [export=bop] [overrides...]``

The run's config is composed again with the overrides on top (``data=linemod data.root=...``,
``data.real_train_fraction=0`` to test on every real crop of a new root, ``retrieval.k=5
retrieval.refine=true``), its templates and test set prepared (cached), the checkpoint's weights
loaded (``weights_only``), and into ``out`` (default ``<run>/eval/<data.name>``) go:
``metrics.json`` (DESIGN.md's format), ``per_object.csv``, ``confusion.csv`` / ``confusion.png``
and ``angle_error_histogram.png``; with ``export=bop`` (a BOP source) also
``tripose_<dataset>-<split>.csv``, the BOP19 results of full 6D poses estimated from each test
instance's GT box as the detection (:class:`tripose.predictor.Predictor`).
"""
from __future__ import annotations

import csv
import io
import logging
import sys
import time
from pathlib import Path

import numpy as np
from omegaconf import DictConfig
from tqdm.auto import tqdm

from tripose.analysis.plots import angle_error_histogram, confusion_matrix, save_png
from tripose.data.atomic import write_json_atomic, write_text_atomic
from tripose.data.datamodule import EvalBatches
from tripose.metrics.evaluation import evaluate_descriptors
from tripose.metrics.retrieval import THRESHOLDS_DEG, AngularAccuracy
from tripose.retrieval.embed import embed
from tripose.retrieval.index import Index
from tripose.run.builders import build_datamodule, retrieval_settings
from tripose.run.config import validate
from tripose.run.folders import cpu_bf16, load_network, open_run, parse_run_args, run_cli
from tripose.run.outputs import format_table
from tripose.run.runtime import keep_freed_memory, resolve_device

log = logging.getLogger(__name__)

#: Keys of this command (everything else is a config override).
OWN_KEYS = ("run_dir", "ckpt", "out", "export", "detections", "device")
USAGE = """usage: tripose-evaluate run_dir=<run> [ckpt=best|last|<file>] [out=<dir>] [export=bop [detections=<file>]]
                        [overrides...]
       (or python -m tripose.evaluate ...)

A trained run's metrics on its test set or on other data; with export=bop (a BOP source) also the
BOP19 results CSV of 6D poses from each test instance's GT box (or from the boxes of a BOP
default-detection JSON, detections=<file>), scored with BOP's MSSD, MSPD, ADD(-S).
Keys: run_dir (required), ckpt (default best), out (default <run>/eval/<data.name>), export, detections,
device (auto: a GPU if torch sees one | cpu | cuda);
anything else is a config override of the run's config (data=..., retrieval.k=5, ...).
Example: tripose-evaluate run_dir=outputs/lmo_colour/runs/<time> export=bop
         tripose-evaluate run_dir=<run> data=linemod data.root=/data/bop/lmo data.real_train_fraction=0"""


def parse_args(argv: list[str]) -> tuple[dict[str, str], list[str]]:
    """Splits ``key=value`` arguments into this command's keys and config overrides."""
    return parse_run_args(argv, OWN_KEYS, "tripose.evaluate", USAGE)


def per_object_csv(metrics: dict[str, float], names: list[str], prefix: str = "test") -> str:
    cols = ["n", "classification", *[f"acc_{t}" for t in THRESHOLDS_DEG], "mean_angle_err"]
    if f"{prefix}/acc_20_sym" in metrics:
        cols += ["acc_20_sym", "mean_angle_err_sym"]
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["object", *cols])
    for label, p in [(n, f"{prefix}/obj_{n}") for n in names] + [("all", prefix)]:
        if f"{p}/n" in metrics:
            w.writerow([label, *(f"{metrics.get(f'{p}/{c}', float('nan')):.6g}" for c in cols)])
    return buf.getvalue()


def evaluate(cfg: DictConfig, ckpt: Path, out_dir: Path, export: str | None = None,
             detections: str | None = None, device: str = "auto") -> dict[str, float]:
    """Embeds templates and test samples with the checkpoint's network, matches, writes the outputs.

    With ``export="bop"`` (a BOP source), also the BOP19 results CSV of full 6D poses.
    """
    if export not in (None, "bop"):
        raise ValueError(f"export must be 'bop' or absent, got {export!r}")
    if detections and export != "bop":
        raise ValueError("detections=<file> gives the boxes of export=bop: add export=bop")
    dev = resolve_device(device)
    validate(cfg)
    keep_freed_memory()
    t0 = time.perf_counter()
    dm = build_datamodule(cfg)
    dm.setup("test")
    net = load_network(cfg, ckpt).to(dev)
    bf16 = cpu_bf16(cfg)
    db, test = dm.sets["db"], dm.sets["test"]
    f_db, f_q = (embed(net, (b["x"] for b in EvalBatches(s, dm.fmt, dm.eval_batch_size)), bf16) for s in (db, test))
    ev = evaluate_descriptors(f_db, db.obj, db.q, f_q, test.obj, test.q, retrieval_settings(cfg), dm.names, "test",
                              dm.symmetries)
    metrics, res, index = dict(ev.metrics), ev.matches, ev.index
    if export == "bop":
        metrics.update(export_bop(cfg, dm, net, bf16, index, out_dir, detections))
    metrics.update({"time/evaluate_s": time.perf_counter() - t0, "eval/templates": float(len(db))})
    write_json_atomic(out_dir / "metrics.json", metrics)
    write_text_atomic(out_dir / "per_object.csv", per_object_csv(metrics, dm.names))
    m, fig = confusion_matrix(res.obj, test.obj, dm.names)
    save_png(fig, out_dir / "confusion.png")
    write_text_atomic(out_dir / "confusion.csv", "\n".join(",".join(map(str, row)) for row in m) + "\n")
    acc = AngularAccuracy()
    acc.update(res.obj, res.q, test.obj, test.q)
    save_png(angle_error_histogram(*acc.histogram(), f"{cfg.data.name}: {len(test)} queries"), out_dir / "angle_error_histogram.png")
    log.info("test figures\n" + format_table(metrics, dm.names))
    if "test/bop/ar_mssd" in metrics:
        keys = ("n", "ar_mssd", "ar_mspd", "ar_mssd_mspd", "add_s_0.1d")
        log.info("BOP errors over {:.0f} targets: AR_MSSD {:.3f}, AR_MSPD {:.3f}, mean {:.3f} (no VSD: colour only), "
              "ADD(-S) < 0.1d {:.3f}".format(*(metrics[f"test/bop/{k}"] for k in keys)))
    log.info(f"evaluated {ckpt} on {len(test)} queries against {len(db)} templates; outputs in {out_dir}")
    return metrics


def export_bop(cfg: DictConfig, dm, net, bf16: bool, index: Index, out_dir: Path,
               detections: str | None = None) -> dict[str, float]:
    """Estimates full 6D poses in the real test frames, as the Predictor does for a user's image;
    writes the BOP19 results CSV and scores the poses with BOP's errors
    (:mod:`tripose.metrics.bop_errors`) against the real test instances.

    The boxes are each test instance's own GT box (standing in for a detector; nothing else of
    the ground truth is used for the estimate), or with ``detections`` a BOP default-detection
    file's boxes (:mod:`tripose.data.detections`): one estimate per detection, with the
    detector's score, matched to the test instances by BOP's greedy rule. The object of each
    estimate is the one tripose recognises. Translations refer to the BOP model's origin (the
    meshes were centred on their box centre for rendering); ``time`` is the Predictor's per image.

    Returns:
        ``export/bop_rows`` and the ``test/bop/...`` recalls (MSSD, MSPD, ADD(-S)).
    """
    from tripose.data.bop import BopObjects, bop_results_csv, results_filename
    from tripose.data.detections import read_detections
    from tripose.metrics.bop_errors import PoseErrors
    from tripose.predictor import Predictor

    objects, info, test = dm.objects, dm.real_test_info, dm.sets["test"]
    if info is None or not isinstance(objects, BopObjects):
        raise ValueError(f"export=bop needs a BOP data source (data=linemod), not data={cfg.data.name}")
    p = Predictor(net, dm.fmt, dm.sets["db"], dm.names, int(cfg.patch.size), max(2, int(cfg.retrieval.k)),
                  bool(cfg.retrieval.refine), bf16, index=index,  # the templates embedded above
                  crop=dm.patch.crop, box_scale=dm.patch.box_scale, vote=bool(cfg.retrieval.get("vote", False)),
                  device=str(next(net.parameters()).device))
    errors = PoseErrors({o: objects.eval_points(o) for o in objects.obj_ids},
                        {o: objects.models_info[o] for o in objects.obj_ids})
    targets: dict[tuple[int, int], list[int]] = {}
    for i in range(len(test)):
        targets.setdefault((int(info["scene"][i]), int(info["frame"][i])), []).append(int(info["inst"][i]))
    dets = read_detections(detections, objects.obj_ids, objects.frames()) if detections else None
    frames = sorted(set(targets) | set(dets or {}))
    rows = []
    for scene, frame in tqdm(frames, desc="export=bop: frames", leave=False):
        insts = targets.get((scene, frame), [])
        if dets is None:
            boxes, scores = [objects.instance_box(scene, frame, k) for k in insts], None
        else:
            found = dets.get((scene, frame), [])
            boxes, scores = [list(d.bbox) for d in found], [d.score for d in found]
        rgb, depth, K, _ = objects.read_frame(scene, frame)
        t0 = time.perf_counter()
        preds = p.predict(rgb, K, bbox=boxes, depth=depth) if boxes else []
        dt = time.perf_counter() - t0
        estimates = []
        for j, pr in enumerate(preds):
            obj_id = objects.obj_ids[pr.obj]
            R = np.asarray(pr.R, np.float64)
            t_mm = (np.asarray(pr.t) - R @ objects.centre(obj_id)) * 1000.0  # box centre -> model origin
            score = 1.0 / (1.0 + pr.distance) if scores is None else scores[j]
            rows.append({"scene_id": scene, "im_id": frame, "obj_id": obj_id, "score": score, "R": R, "t_mm": t_mm, "time": dt})
            estimates.append((obj_id, R, t_mm, score))
        gts = [objects.gt_pose(scene, frame, k) for k in insts]
        if dets is None:  # each target's own estimate
            for (gt_id, R_g, t_g), (obj_id, R, t_mm, _) in zip(gts, estimates):
                errors.add(gt_id, R_g, t_g, K, rgb.shape[1], obj_id, R, t_mm)
        else:
            errors.add_frame(gts, estimates, K, rgb.shape[1])
    path = out_dir / results_filename("tripose", Path(str(cfg.data.root)).name, str(cfg.data.split))
    write_text_atomic(path, bop_results_csv(rows))
    log.info(f"BOP results ({len(rows)} estimates): {path}")
    return {"export/bop_rows": float(len(rows)), **errors.scores("test/bop")}


def main(argv: list[str] | None = None) -> dict[str, float]:
    own, overrides = parse_args(sys.argv[1:] if argv is None else argv)
    ckpt, cfg, out_dir = open_run(own, overrides, "eval")
    return evaluate(cfg, ckpt, out_dir, own.get("export"), own.get("detections"), own.get("device", "auto"))


def cli(prog: str = "tripose-evaluate") -> None:
    """The ``tripose-evaluate`` console script; ``prog`` names it in messages."""
    run_cli(main, prog, OWN_KEYS, USAGE)


if __name__ == "__main__":
    cli("tripose.evaluate")
