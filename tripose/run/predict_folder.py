"""Poses for a folder of images and a file of detections, written as BOP results.

``tripose-predict model=<file> images=<dir> detections=<json> out=<dir> [draw=<dir>]`` calls
:func:`predict_folder`: each image's detections go through the network in one batch
(:meth:`tripose.predictor.Predictor.predict` with the image's boxes), and every answer goes into

- ``<out>/tripose_<dataset>-<split>.csv``: BOP19 results (``scene_id,im_id,obj_id,score,R,t,time``;
  the object the Predictor recognised, the detector's score, t in mm to the dataset model's
  origin, the image's time), what bop_toolkit scores;
- ``<out>/predictions.jsonl``: one JSON line per detection, its entry in the detections file,
  the detector's fields and the Predictor's whole answer (refinement score, alternatives, coarse pose);
- with ``draw``, ``<draw>/<scene>_<image>.png``: the image with every detection's outline, axes,
  object name and score.

Both result files are written when every detection has its answer, atomically: a bad entry or an
interrupted run leaves none of them behind (the drawings made so far stay, each whole).
"""
from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from tripose.data.atomic import write_text_atomic
from tripose.data.bop import bop_results_csv, results_filename
from tripose.data.detections import Detection
from tripose.data.image_folder import Frame, ImageFolder
from tripose.predictor import Prediction, Predictor
from tripose.run.bop_export import predict_boxes
from tripose.run.outputs import rounded


@dataclass
class FolderResult:
    """What :func:`predict_folder` wrote and how fast.

    Attributes:
        csv, jsonl: the result files; drawings: the pictures written (none without ``draw``).
        images, detections: how many were answered; seconds: the Predictor's time over them
            (reading the images and writing excluded); per_second: detections per second of it.
    """

    csv: Path
    jsonl: Path
    drawings: list[Path]
    images: int
    detections: int
    seconds: float

    @property
    def per_second(self) -> float:
        return self.detections / self.seconds if self.seconds > 0 else 0.0


def results_name(folder: ImageFolder) -> str:
    """The BOP results file name: ``tripose_<dataset>-<split>.csv``, the dataset and split from a
    BOP split's folders (``lmo/test``), else the folder's name and ``test``."""
    root = folder.root.resolve()
    if folder.layout == "bop split":
        return results_filename("tripose", root.parent.name, root.name)
    if folder.layout == "bop scene":
        return results_filename("tripose", root.parent.parent.name, root.parent.name)
    return results_filename("tripose", root.name, "test")


def _entry(path: Path, d: Detection) -> str:
    return f"{path}: entry {d.entry} (scene {d.scene_id}, image {d.im_id}, bbox {list(d.bbox)})"


def _predict_frame(p: Predictor, rgb: np.ndarray, K: np.ndarray, depth: np.ndarray | None, dets: list[Detection],
                   path: Path) -> list[Prediction]:
    """The frame's answers in one batch (:func:`tripose.run.bop_export.predict_boxes`); a detection
    the Predictor refuses is named (file and entry) and stops the run."""
    refused: list[tuple[int, str]] = []
    preds = predict_boxes(p, rgb, K, [list(d.bbox) for d in dets], depth, refused)
    if refused:
        j, e = refused[0]
        raise ValueError(f"{_entry(path, dets[j])}: {e}")
    return [pr for _, pr in preds]


def predict_folder(p: Predictor, folder: ImageFolder, detections: dict[tuple[int, int], list[Detection]],
                   detections_path: str | Path, out_dir: str | Path, draw_dir: str | Path | None = None,
                   warn: Callable[[str], None] = lambda m: None, progress: bool = True) -> FolderResult:
    """Answers every detection of ``detections`` (:func:`tripose.data.detections.read_detections`
    of ``detections_path``) in its image of ``folder``, and writes the results (see the module).

    Raises:
        ValueError: naming the detections file and entry: a detection of an image the folder
            lacks, a box the Predictor refuses (mostly outside its image); or naming the image:
            one that cannot be read. Nothing is written to ``out_dir`` then.
    """
    path = Path(detections_path)
    if draw_dir is not None and p.meshes is None:
        raise ValueError(f"draw={draw_dir}: the model holds no meshes, so no pose can be drawn: run without draw=")
    work: list[tuple[Frame, list[Detection]]] = []
    for (scene, image), dets in sorted(detections.items()):
        frame = folder.frame(scene, image)
        if frame is None:
            raise ValueError(f"{_entry(path, dets[0])}: no such image in {folder.root} ({folder.layout}: "
                             + ("scene folders NNNNNN/rgb/" if folder.layout == "bop split" else "image ids from the file names")
                             + ")")
        work.append((frame, dets))
    rows, lines, drawings = [], [], []
    seconds, count = 0.0, 0
    bar = tqdm(work, desc="tripose-predict", unit="image", disable=not progress)
    for frame, dets in bar:
        try:
            rgb, depth = folder.read(frame, warn)
        except (FileNotFoundError, ValueError) as e:
            raise ValueError(f"{_entry(path, dets[0])}: {e}") from None
        t0 = time.perf_counter()
        preds = _predict_frame(p, rgb, frame.K, depth, dets, path)
        dt = time.perf_counter() - t0
        seconds, count = seconds + dt, count + len(dets)
        bar.set_postfix_str(f"{count / max(seconds, 1e-9):.1f} detections/s")
        for d, pr in zip(dets, preds):
            R = np.asarray(pr.R, np.float64)
            t_mm = (np.asarray(pr.t) - R @ p.origins[pr.obj]) * 1000.0  # the mesh's centre -> the model's origin
            rows.append({"scene_id": d.scene_id, "im_id": d.im_id, "obj_id": p.obj_ids[pr.obj], "score": d.score,
                         "R": R, "t_mm": t_mm, "time": dt})
            lines.append(json.dumps(rounded({"scene_id": d.scene_id, "image_id": d.im_id, "entry": d.entry,
                                             "detector": {"category_id": d.obj_id, "score": d.score, "bbox": list(d.bbox)},
                                             "obj_id": p.obj_ids[pr.obj], **pr.to_dict()})))
        if draw_dir is not None:
            drawings.append(_draw(p, rgb, frame, dets, preds, Path(draw_dir)))
    out = Path(out_dir)
    csv = out / results_name(folder)
    jsonl = out / "predictions.jsonl"
    write_text_atomic(csv, bop_results_csv(rows))
    write_text_atomic(jsonl, "\n".join(lines) + "\n")
    return FolderResult(csv, jsonl, drawings, len(work), count, seconds)


def _draw(p: Predictor, rgb: np.ndarray, frame: Frame, dets: list[Detection], preds: list[Prediction], folder: Path) -> Path:
    from tripose.analysis.overlay import draw_predictions, save_image

    labels = [f"{pr.name} {d.score:.2f}" for d, pr in zip(dets, preds)]
    img = draw_predictions(rgb, frame.K, p.meshes, [pr.to_dict() for pr in preds], labels)
    name = f"{frame.image_id:06d}.png" if frame.scene_id is None else f"{frame.scene_id:06d}_{frame.image_id:06d}.png"
    return save_image(img, folder / name)
