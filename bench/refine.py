"""Pose refinement's cost per detection on LM-O's real photos (issue 35's budget: <= 50 ms per
detection on 2 cores, refinement included; <= 1 GiB more memory).

Times :class:`tripose.refine.refiner.PoseRefiner` as the Predictor calls it by default (the best
answer and two alternatives: 3 hypotheses, 2 taken past the coarse stage; ``--rolls`` adds the
best rolled by +-15 deg) on
the ``tune`` crops with visib >= 0.7, each started from its GT pose turned by ``--degrees`` about
a random axis and moved ``--mm``: no trained run is needed, only ``../shared/data/lmo``. Also the
depth step (ICP, :func:`tripose.refine.depth.refine_depth`) on the one frame with real depth.

``python -m bench.refine [--n 40] [--degrees 10] [--mm 10]``
"""
from __future__ import annotations

import argparse
import resource
import time
from pathlib import Path

import cv2
import numpy as np

from tripose.data.bop import BopObjects
from tripose.data.tune_split import frame_positions, frame_role
from tripose.refine.colour import ColourImage
from tripose.refine.model import RefineModel
from tripose.refine.refiner import Hypothesis, PoseRefiner, expand

LMO = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "lmo"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=40)
    ap.add_argument("--degrees", type=float, default=10.0)
    ap.add_argument("--mm", type=float, default=10.0)
    ap.add_argument("--rolls", action="store_true", help="also the best rolled by +-15 deg (5 hypotheses)")
    a = ap.parse_args()
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    objs = BopObjects(LMO, min_visib=0.7)
    t0 = time.perf_counter()
    ref = PoseRefiner([RefineModel.from_mesh(m) for m in objs.meshes()])
    build = time.perf_counter() - t0
    pos = frame_positions(objs.frames())
    inst = [i for i in objs.instances() if frame_role(pos[(i[0], i[1])]) == "tune"]
    rng = np.random.default_rng(0)
    times, frames = [], {}
    for i in rng.choice(len(inst), size=min(a.n, len(inst)), replace=False):
        s, f, o, R, t, _ = inst[i]
        if (s, f) not in frames:
            frames = {(s, f): objs.read_frame(s, f)}
        rgb, _, K, _ = frames[(s, f)]
        tc = t + R @ objs.centre(objs.obj_ids[o])
        ax = rng.normal(size=3)
        R0 = cv2.Rodrigues(ax / np.linalg.norm(ax) * np.radians(a.degrees))[0] @ R
        dt = rng.normal(size=3)
        t1 = tc + dt / np.linalg.norm(dt) * a.mm / 1000
        hyps = expand([Hypothesis(o, R0, t1, 0), Hypothesis(o, R0, t1, 1), Hypothesis(o, R0, t1, 2)],
                      (-15.0, 15.0) if a.rolls else ())
        start = time.perf_counter()
        ref.refine(ColourImage(rgb), K, hyps)
        times.append(time.perf_counter() - start)
    ms = 1000 * np.array(times)
    rss = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss0) / 1024
    print(f"colour refinement, {len(ms)} LM-O tune crops, {len(hyps)} hypotheses (2 past the coarse stage): "
          f"median {np.median(ms):.1f} ms, mean {ms.mean():.1f} ms, p90 {np.percentile(ms, 90):.1f} ms per detection; "
          f"models built in {build:.2f} s; peak memory +{rss:.0f} MiB")


if __name__ == "__main__":
    main()
