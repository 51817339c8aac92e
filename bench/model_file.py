"""A model file's load time and throughput on LM-O's real frames (issue 36).

``python -m bench.model_file --model <file.tripose> [--images ../shared/data/lmo/test] [--frames 40]``

The model file comes from ``tripose-export run_dir=<run> out=<file>`` of a trained run (none is
trained here). Measured:

- the load: a fresh ``python`` that imports tripose and calls ``Predictor.load`` (3 runs, median),
  and the file's size;
- detections per second over the first ``--frames`` frames of the split, each frame's GT boxes
  (visib >= 0.7) as its detections, through :func:`tripose.run.predict_folder.predict_folder`
  as ``tripose-predict images=... detections=...`` runs it: with the file's refinement and with
  ``refine=none``. Reading the images and writing the results are not counted.
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from tripose.data.bop import BopObjects
from tripose.data.detections import read_detections
from tripose.data.image_folder import ImageFolder
from tripose.predictor import Predictor
from tripose.run.predict_folder import predict_folder

LMO = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "lmo" / "test"

LOAD = "import time; t0 = time.perf_counter(); from tripose import Predictor; Predictor.load({!r}); print(time.perf_counter() - t0)"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--model", required=True)
    ap.add_argument("--images", default=str(LMO))
    ap.add_argument("--frames", type=int, default=40)
    a = ap.parse_args()
    size = Path(a.model).stat().st_size / 2 ** 20
    loads = [float(subprocess.check_output([sys.executable, "-c", LOAD.format(a.model)], text=True).split()[-1]) for _ in range(3)]
    objs = BopObjects(Path(a.images).parent, split=Path(a.images).name, min_visib=0.7)
    frames = set(sorted(objs.frames())[: a.frames])
    dets = [{"scene_id": s, "image_id": f, "category_id": objs.obj_ids[o], "bbox": [float(v) for v in objs.instance_box(s, f, k)],
             "score": 1.0} for s, f, k, o, _, _, _ in objs._kept() if (s, f) in frames]
    folder = ImageFolder(a.images)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "dets.json"
        path.write_text(json.dumps(dets))
        rows = []
        for refine in (None, "none"):
            p = Predictor.load(a.model, device="cpu", pose_refine=refine)
            r = predict_folder(p, folder, read_detections(path, obj_ids=p.obj_ids), path, Path(tmp) / "out", progress=False)
            rows.append((p.refine_mode(None), r))
    print(f"model file {a.model}: {size:.1f} MiB; load in a fresh process (import tripose + Predictor.load) "
          f"median {statistics.median(loads):.2f} s of {[round(x, 2) for x in loads]}")
    for mode, r in rows:
        print(f"refine={mode}: {r.detections} detections in {r.images} frames, {r.per_second:.1f} detections/s "
              f"({1000 / max(r.per_second, 1e-9):.1f} ms per detection)")


if __name__ == "__main__":
    main()
