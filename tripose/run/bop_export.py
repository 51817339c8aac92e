"""``tripose.evaluate ... export=bop``: full 6D poses in the real test frames, BOP19's results CSV,
and BOP's errors of those poses (:mod:`tripose.metrics.bop_errors`)."""
from __future__ import annotations

import logging
import time
from pathlib import Path

import numpy as np
from omegaconf import DictConfig
from tqdm.auto import tqdm

from tripose.data.atomic import write_json_atomic, write_text_atomic
from tripose.data.bop import BopObjects, bop_results_csv, results_filename
from tripose.data.detections import read_detections
from tripose.data.tune_split import ROLES
from tripose.metrics.bop_errors import PoseErrors
from tripose.predictor import MIN_K, Predictor
from tripose.retrieval.index import Index
from tripose.run.builders import retrieval_settings

log = logging.getLogger(__name__)


def predict_boxes(p: Predictor, rgb: np.ndarray, K: np.ndarray, boxes: list[list[float]], depth: np.ndarray | None,
                  refused: list[tuple[int, str]]) -> list[tuple[int, object]]:
    """(box index, prediction) of a frame's boxes, in one batch; when the Predictor refuses one
    (a detection mostly outside the image, or one whose size puts the object far beyond the
    training distances), each box alone, the refused ones left out and (box index, the
    Predictor's message) added to ``refused``: one bad detection costs its own estimate, not the
    frame's (``export=bop`` goes on without it; the folder predictor names it and stops)."""
    try:
        return list(enumerate(p.predict(rgb, K, bbox=boxes, depth=depth)))
    except ValueError:
        pass
    out = []
    for j, box in enumerate(boxes):
        try:
            out.append((j, p.predict(rgb, K, bbox=[box], depth=depth)[0]))
        except ValueError as e:
            refused.append((j, str(e)))
    return out


def export_bop(cfg: DictConfig, dm, net, bf16: bool, index: Index | None, out_dir: Path,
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

    Scoring follows bop_toolkit's BOP19 rules (:class:`tripose.metrics.bop_errors.PoseErrors`) for
    the CSV written and the targets written beside it (``targets.json``): per frame and object,
    the test instances are the targets, and every estimate of that object, a misrecognised
    crop's included, competes for them by its score.

    The poses are refined as ``retrieval.pose_refine`` says (:mod:`tripose.refine`); retrieval's
    own poses (a Prediction's ``coarse``) are scored beside them.

    Returns:
        ``export/bop_rows`` and the ``test/bop/...`` recalls (MSSD, MSPD, ADD(-S)) with their 95%
        intervals (a bootstrap over frames), also over the ``tune/bop`` and ``report/bop`` frames;
        the same of retrieval's poses as ``<prefix>/bop_coarse/...``; with GT boxes,
        ``<prefix>/pose[_coarse]/acc_{5,10,20,40}_all``, ``classification``, ``median_angle_err`` and
        ``mean_angle_err`` (:func:`_accuracies`);
        ``export/ms_per_detection`` and ``export/refine_ms_per_detection``. Writes ``gallery.png``.
    """
    objects, info, test = dm.objects, dm.real_test_info, dm.sets["test"]
    if info is None or not isinstance(objects, BopObjects):
        raise ValueError(f"export=bop needs a BOP data source (data=linemod), not data={cfg.data.name}")
    settings = retrieval_settings(cfg)  # the verification's keys with their defaults
    p = Predictor(net, dm.fmt, dm.sets["db"], dm.names, int(cfg.patch.size), max(MIN_K, int(cfg.retrieval.k)),
                  bool(cfg.retrieval.refine), bf16, index=index,  # the templates embedded above (None: here)
                  crop=dm.patch.crop, box_scale=dm.patch.box_scale, vote=bool(cfg.retrieval.get("vote", False)),
                  device=str(next(net.parameters()).device), aspect_tol=cfg.retrieval.get("aspect_tol"),
                  inplane_tta=tuple(cfg.retrieval.get("inplane_tta") or ()), verify=settings.verify,
                  verify_k=settings.verify_k, verify_rolls=settings.verify_rolls, verify_shift=settings.verify_shift,
                  cache_dir=dm.cache_dir, meshes=objects.meshes(), pose_refine=str(cfg.retrieval.get("pose_refine", "auto")))
    points = {o: objects.eval_points(o) for o in objects.obj_ids}
    infos = {o: objects.models_info[o] for o in objects.obj_ids}
    # The refined poses' errors, and retrieval's own (before refinement) beside them.
    errors, coarse_errors = PoseErrors(points, infos), PoseErrors(points, infos)
    syms = dict(zip(objects.obj_ids, objects.symmetries()))
    crops: list[dict] = []  # per GT box: its errors before and after, for the accuracies and the gallery
    detections_n, seconds = 0, 0.0
    targets: dict[tuple[int, int], list[int]] = {}
    for i in range(len(test)):
        targets.setdefault((int(info["scene"][i]), int(info["frame"][i])), []).append(int(info["inst"][i]))
    dets = read_detections(detections, objects.obj_ids, objects.frames()) if detections else None
    frames = sorted(set(targets) | set(dets or {}))
    rows, target_rows = [], []
    refused: list[str] = []  # the Predictor's refusals of single boxes (a detector's box off the image)
    for scene, frame in tqdm(frames, desc="export=bop: frames", leave=False):
        insts = targets.get((scene, frame), [])
        if dets is None:
            boxes, scores = [objects.instance_box(scene, frame, k) for k in insts], None
        else:
            found = dets.get((scene, frame), [])
            boxes, scores = [list(d.bbox) for d in found], [d.score for d in found]
        rgb, depth, K, _ = objects.read_frame(scene, frame)
        t0 = time.perf_counter()
        mine: list[tuple[int, str]] = []
        preds = predict_boxes(p, rgb, K, boxes, depth, mine) if boxes else []
        refused += [f"bbox {list(boxes[j])}: {e}" for j, e in mine]
        dt = time.perf_counter() - t0
        detections_n, seconds = detections_n + len(boxes), seconds + dt
        estimates, coarse = [], []
        gts = objects.frame_instances(scene, frame)
        for j, pr in preds:
            obj_id = objects.obj_ids[pr.obj]
            R = np.asarray(pr.R, np.float64)
            t_mm = (np.asarray(pr.t) - R @ objects.centre(obj_id)) * 1000.0  # box centre -> model origin
            score = 1.0 / (1.0 + pr.distance) if scores is None else scores[j]
            rows.append({"scene_id": scene, "im_id": frame, "obj_id": obj_id, "score": score, "R": R, "t_mm": t_mm, "time": dt})
            estimates.append((obj_id, R, t_mm, score))
            c = pr.coarse or {"obj": pr.obj, "R": pr.R, "t": pr.t}
            c_id, c_R = objects.obj_ids[int(c["obj"])], np.asarray(c["R"], np.float64)
            coarse.append((c_id, c_R, (np.asarray(c["t"]) - c_R @ objects.centre(c_id)) * 1000.0, score))
            if dets is None:  # a GT box: its instance is known, for the per-crop accuracies
                g_id, R_g, t_g, _ = gts[insts[j]]
                crops.append({"scene": scene, "frame": frame, "box": boxes[j], "obj_id": g_id, "R_gt": R_g, "t_gt": t_g,
                              "R": R, "t_mm": t_mm, "err": _angle(R, R_g, syms[g_id]) if obj_id == g_id else np.inf,
                              "err_coarse": _angle(c_R, R_g, syms[g_id]) if c_id == g_id else np.inf})
        # The frame's targets: per object, its test instances (the targets file's inst_count
        # where there is one). A crop recognised as another object is that object's estimate
        # here, as it is in the CSV, and competes with its true crop's, as in bop_toolkit.
        counts: dict[int, int] = {}
        for k in insts:
            counts[gts[k][0]] = counts.get(gts[k][0], 0) + 1
        counts = {o: objects.target_count(scene, frame, o) or c for o, c in counts.items()}
        target_rows += [{"scene_id": scene, "im_id": frame, "obj_id": o, "inst_count": c} for o, c in sorted(counts.items())]
        errors.add_frame((scene, frame), gts, counts, estimates, K, rgb.shape[1])
        coarse_errors.add_frame((scene, frame), gts, counts, coarse, K, rgb.shape[1])
    path = out_dir / results_filename("tripose", Path(str(cfg.data.root)).name, str(cfg.data.split))
    write_text_atomic(path, bop_results_csv(rows))
    # The targets scored, in BOP's targets format: bop_toolkit given this file and the CSV
    # scores what tripose scores.
    write_json_atomic(out_dir / "targets.json", target_rows)
    log.info(f"BOP results ({len(rows)} estimates): {path}")
    if refused:
        log.warning(f"export=bop: {len(refused)} boxes refused by the Predictor (no estimate for them), the first: "
                    f"{refused[0]}")
    scored = {**errors.scores("test/bop"), **coarse_errors.scores("test/bop_coarse"), **_accuracies(crops, "test")}
    roles = info.get("role")
    if roles is not None:  # the same matching, counted over the tune and report frames apart
        for role in ROLES:
            mine = {(int(s), int(f)) for s, f, r in zip(info["scene"], info["frame"], roles) if r == role}
            scored.update(errors.scores(f"{role}/bop", mine))
            scored.update(coarse_errors.scores(f"{role}/bop_coarse", mine))
            scored.update(_accuracies([c for c in crops if (c["scene"], c["frame"]) in mine], role))
    if crops:
        write_gallery(objects, p.meshes, crops, out_dir / "gallery.png")
    per = 1000 * seconds / max(detections_n, 1)
    log.info(f"export=bop: {per:.1f} ms per detection ({detections_n} detections, refine={p.refine_mode(None)} without depth)")
    return {"export/bop_rows": float(len(rows)), "export/ms_per_detection": per,
            "export/refine_ms_per_detection": 1000 * p.refine_seconds / max(detections_n, 1), **scored}


def _angle(R: np.ndarray, R_g: np.ndarray, syms: np.ndarray) -> float:
    """Rotation error in degrees, the least over the object's (n, 3, 3) discrete symmetries.

    The GT is made orthonormal first: LM-O's ``cam_R_m2c`` are stored to 8 digits and their rows'
    norms run to 1.002, which puts the trace of R^T R_g above 3 (read as 0 deg) for estimates
    within a few degrees, and takes about a degree off errors near 10."""
    u, _, vt = np.linalg.svd(R_g)
    R_g = u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt
    c = np.array([np.trace(R.T @ R_g @ S) for S in syms])
    return float(np.degrees(np.arccos(np.clip((c.max() - 1) / 2, -1.0, 1.0))))


def _accuracies(crops: list[dict], prefix: str) -> dict[str, float]:
    """The full poses' rotation accuracies over the GT boxes, after refinement (``<prefix>/pose``)
    and before it (``<prefix>/pose_coarse``): acc_5/10/20/40 over every crop (a wrong object counts
    as a miss), the share recognised (``classification``), and the median and mean error of the
    correctly recognised."""
    out: dict[str, float] = {}
    if not crops:
        return out
    for key, name in (("err", "pose"), ("err_coarse", "pose_coarse")):
        e = np.array([c[key] for c in crops])
        for a in (5, 10, 20, 40):
            out[f"{prefix}/{name}/acc_{a}_all"] = float(np.mean(e < a))
        found = e[np.isfinite(e)]
        out[f"{prefix}/{name}/classification"] = len(found) / len(e)
        out[f"{prefix}/{name}/median_angle_err"] = float(np.median(found)) if len(found) else float("nan")
        out[f"{prefix}/{name}/mean_angle_err"] = float(np.mean(found)) if len(found) else float("nan")
        out[f"{prefix}/{name}/n"] = float(len(e))
    return out


def write_gallery(objects: BopObjects, meshes: list, crops: list[dict], path: Path, per_row: int = 4) -> Path:
    """The best, median and worst crops by rotation error (``per_row`` each), with the GT (green)
    and the estimated (magenta) model contours over them (:func:`tripose.analysis.overlay.pose_gallery`);
    ``meshes`` by object index, as the Predictor holds them."""
    from tripose.analysis.overlay import pose_gallery

    order = sorted(range(len(crops)), key=lambda i: (crops[i]["err"], i))
    mid = max(0, len(order) // 2 - per_row // 2)
    picks = list(dict.fromkeys(order[:per_row] + order[mid: mid + per_row] + order[-per_row:]))
    entries = []
    for i in picks:
        c = crops[i]
        rgb, _, K, _ = objects.read_frame(c["scene"], c["frame"])
        o, centre = c["obj_id"], objects.centre(c["obj_id"])
        mesh = meshes[objects.obj_ids.index(o)]
        # Poses of the centred mesh: BOP's t is the model origin's, in mm.
        t_gt = c["t_gt"] / 1000.0 + c["R_gt"] @ centre
        t_e = c["t_mm"] / 1000.0 + c["R"] @ centre
        err = "wrong object" if not np.isfinite(c["err"]) else f"{c['err']:.1f} deg"
        entries.append({"rgb": rgb, "K": K, "vertices": np.asarray(mesh.vertices), "faces": np.asarray(mesh.faces),
                        "box": c["box"], "R_gt": c["R_gt"], "t_gt": t_gt, "R_pred": c["R"], "t_pred": t_e,
                        "caption": f"{objects.names[objects.obj_ids.index(o)]} f{c['frame']}: {err}"})
    return pose_gallery(entries, path, title="best / median / worst")
