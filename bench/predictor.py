"""Predictor throughput: patches/s matched batched, and the latency of one detection in an image.

Issue 5's target: >= 2,000 patches/s batched. The network is untrained (speed does not depend
on the weights); the templates are 6 objects x 623 views as in the toy default. The bf16 column
and the detections' bf16 autocast need a CPU with bf16 units (:func:`tripose.run.config.cpu_has_bf16`);
elsewhere oneDNN emulates bf16, so the detections run in fp32 and the column says "not timed".

``python -m bench.predictor``
"""
from __future__ import annotations

import numpy as np
import torch

from bench.fake import fake_set
from bench.timing import median_time
from tripose.data.patches import InputFormat
from tripose.geometry.camera import LINEMOD_K
from tripose.models.descriptor import DescriptorNet
from tripose.predictor import Predictor
from tripose.run.config import cpu_has_bf16
from tripose.run.runtime import keep_freed_memory


def main(batch: int = 1024, repeats: int = 10) -> dict:
    keep_freed_memory()
    torch.manual_seed(0)
    db = fake_set(6 * 623, 6, 64, 0)
    fmt = InputFormat(("rgb", "depth"), "fixed", 0.4)
    native = cpu_has_bf16()
    out = {"bf16": native}
    for bf16 in (False, True) if native else (False,):
        p = Predictor(DescriptorNet(4, 32, 64), fmt, db, [f"o{i}" for i in range(6)], 64, k=5, bf16=bf16)
        x = torch.randn(batch, 4, 64, 64)
        t = median_time(lambda: p.match_inputs(x), repeats)
        out[f"batched_patches_per_s{'_bf16' if bf16 else ''}"] = batch / t
        t1 = median_time(lambda: p.match_inputs(x[:1]), repeats * 5)
        out[f"single_patch_ms{'_bf16' if bf16 else ''}"] = 1e3 * t1
    # One detection in a 640x480 image: crop (homography), 2-4 cut-match rounds, pose.
    rgb = np.random.default_rng(0).integers(0, 255, (480, 640, 3), dtype=np.uint8)
    depth = np.full((480, 640), 0.6, np.float32)
    out["image_detection_ms"] = 1e3 * median_time(lambda: p.predict(rgb, LINEMOD_K, bbox=[280, 200, 80, 80], depth=depth), repeats)
    # The same detection colour-only with box crops (data.crop=box): one cut on the box, one match.
    box_db = fake_set(6 * 623, 6, 64, 0)
    box_db.centre = torch.tensor([0.0, 0.0, 1.0]).repeat(len(box_db), 1)
    box_db.focal = torch.full((len(box_db),), 64 * 572.4 / (1.2 * 70))
    pb = Predictor(DescriptorNet(3, 32, 64), InputFormat(("rgb",), "fixed", 0.25), box_db, [f"o{i}" for i in range(6)], 64,
                   k=5, bf16=native, crop="box")
    out["image_detection_box_ms"] = 1e3 * median_time(lambda: pb.predict(rgb, LINEMOD_K, bbox=[280, 200, 80, 80]), repeats)
    return out


def report(r: dict) -> str:
    bf16 = r.get("bf16", True)  # results written before the flag were all timed with bf16 units
    batched = f"{r['batched_patches_per_s_bf16']:,.0f}" if bf16 else "not timed (no bf16 units)"
    single = f"{r['single_patch_ms_bf16']:.2f}" if bf16 else "-"

    def detection(value: float) -> str:  # in the column of the precision it was timed in
        return f"| | {value:.1f} |" if bf16 else f"| {value:.1f} | |"

    return "\n".join([
        "| measure | fp32 | bf16 autocast |", "|---|---|---|",
        f"| batched (1024 patches): patches/s, descriptor + 1-NN over 3,738 templates | {r['batched_patches_per_s']:,.0f} | {batched} |",
        f"| one patch: latency (ms) | {r['single_patch_ms']:.2f} | {single} |",
        f"| one detection in a 640x480 RGB-D image (crop, rounds, pose): ms {detection(r['image_detection_ms'])}",
        f"| one detection in a 640x480 colour image, box crops (one cut, one match): ms {detection(r['image_detection_box_ms'])}",
    ])


if __name__ == "__main__":
    print(report(main()))
