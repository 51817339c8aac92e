"""Patch extraction and normals: patches/s.

``extract`` cuts the 40 cm cube around an object out of a 640x480 RGB-D frame (the real-crop
path, with the off-axis homography); ``normals_from_depth`` computes the normals of a batch of
64x64 depth patches (OpenCV's LINEMOD method), as training with the ``normals`` channel does
for every anchor.

``python -m bench.patches``
"""
from __future__ import annotations

import numpy as np
import torch

from bench.timing import median_time
from tripose.data.normals import normals_from_depth
from tripose.data.patches import extract
from tripose.data.view import View
from tripose.geometry.camera import LINEMOD_K, ray_to_axis_rotation


def main(repeats: int = 20) -> dict:
    rng = np.random.default_rng(0)
    h, w = 480, 640
    view = View(rgb=rng.integers(0, 255, (h, w, 3), dtype=np.uint8),
                depth=rng.uniform(0.6, 1.2, (h, w)).astype(np.float32), mask=np.ones((h, w), bool),
                K=LINEMOD_K, R=np.eye(3), t=np.zeros(3))
    centre = np.array([0.08, -0.05, 0.9])
    Rc = ray_to_axis_rotation(centre)
    t_on = median_time(lambda: extract(view, centre, 0.4, 64), repeats)
    t_off = median_time(lambda: extract(view, centre, 0.4, 64, rotate=Rc), repeats)
    depth = torch.rand(300, 1, 64, 64) * 0.5 + 0.25
    t_n = median_time(lambda: normals_from_depth(depth, 0.4), 5)
    return {"extract_per_s": 1 / t_on, "extract_off_axis_per_s": 1 / t_off, "normals_per_s": 300 / t_n}


def report(r: dict) -> str:
    return "\n".join([
        "| operation | patches/s |", "|---|---|",
        f"| cut a 64x64 patch (40 cm cube) from a 640x480 RGB-D frame | {r['extract_per_s']:,.0f} |",
        f"| the same with the off-axis correction (homography, depth re-measured) | {r['extract_off_axis_per_s']:,.0f} |",
        f"| normals of 64x64 depth patches (batch of 300) | {r['normals_per_s']:,.0f} |",
    ])


if __name__ == "__main__":
    print(report(main()))
