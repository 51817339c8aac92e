"""One detection end to end on real LM-O frames: the colour-only Predictor (box crops) on the GT
boxes of ``$TRIPOSE_DATA/lmo`` (or ``../shared/data/lmo``), model already loaded.

Issue 17's target: <= 6.5 ms median per detection (100x faster than OpenCV LINE-2D's ~650 ms per
query over the same templates). The set-up is the LM-O colour preset's: ``model=wide``, 64 px
box crops, 8 objects x 623 templates = 4,984, bf16 autocast as the CPU trainer runs; the network
is untrained and the templates are random patches (the time does not depend on the weights or on
what the templates show). Two figures: each detection alone (one ``predict`` call per box) and a
frame's detections in one call, per detection; both again as ``+experiment=lmo_colour`` matches:
two networks side by side (an ensemble of two seeds, ``members=2``), ``k=10 refine vote``, the
in-plane variants (each crop also rolled by +-7.5 deg: three network passes) and the box-shape
gate (``retrieval.aspect_tol=0.26``, which searches 256 neighbours to keep 10); and as
``+experiment=lmo_synthetic`` matches: one network, the gate at 0.32, and the gradient
verification of the nearest 50 templates at five rolls and nine offsets (``retrieval.verify=edges``),
its start-up timed twice: cutting the templates' features, then reading them from the cache. The network
runs in the machine's training precision (bf16 autocast where the CPU has bf16 units, else fp32).

``python -m bench.detection_real``
"""
from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from bench.fake import fake_set
from tripose.data.bop import BopObjects
from tripose.data.patches import InputFormat
from tripose.models.convnet import ConvNet
from tripose.models.ensemble import DescriptorEnsemble
from tripose.predictor import Predictor
from tripose.run.config import cpu_precision
from tripose.run.runtime import keep_freed_memory

ROOT = Path(__file__).resolve().parents[1]
TARGET_MS = 6.5


def lmo_root() -> Path | None:
    for p in (Path(os.environ["TRIPOSE_DATA"]) / "lmo" if "TRIPOSE_DATA" in os.environ else None, ROOT.parent / "shared" / "data" / "lmo"):
        if p is not None and (p / "models").is_dir():
            return p
    return None


def main(max_frames: int = 100) -> dict:
    root = lmo_root()
    if root is None:
        return {"skipped": "no LM-O root ($TRIPOSE_DATA/lmo or ../shared/data/lmo)"}
    keep_freed_memory()
    torch.manual_seed(0)
    src = BopObjects(root, min_visib=0.7)
    frames: dict[tuple[int, int], list[list[float]]] = {}
    for s, f, k, *_ in src._kept():
        frames.setdefault((s, f), []).append(src.instance_box(s, f, k))
    frames = dict(sorted(frames.items())[:max_frames])
    n_obj, size = len(src.obj_ids), 64
    db = fake_set(n_obj * 623, n_obj, size, 0)
    db.centre = torch.tensor([0.0, 0.0, 1.0]).repeat(len(db), 1)
    db.focal = torch.full((len(db),), size * 572.4 / (1.2 * 70))
    fmt = InputFormat(("rgb",), "fixed", 0.25)
    images = {key: src.read_frame(*key) for key in frames}  # I/O is not the Predictor's time
    out = {"frames": len(frames), "templates": len(db)}
    # One network matched 1-NN (k=5 answers), and the preset: two seeds' networks side by side
    # (members=2), k=10 refine vote, the in-plane variants, the box-shape gate.
    plain = {"k": 5}
    preset = {"k": 10, "refine": True, "vote": True, "aspect_tol": 0.26, "inplane_tta": (-7.5, 7.5)}
    synthetic = {"k": 10, "aspect_tol": 0.32, "verify": "edges", "verify_k": 50, "verify_rolls": (-10, -5, 5, 10)}
    bf16 = cpu_precision().startswith("bf16")
    out["precision"] = "bf16" if bf16 else "fp32"
    cache = tempfile.TemporaryDirectory()  # the verification's template features, cut once
    for tag, members, how in (("", 1, plain), ("ensemble2_", 2, preset), ("verify_", 1, synthetic)):
        nets = [ConvNet(in_channels=3, descriptor_dim=32, patch_size=size, widths=(32, 64, 128)) for _ in range(members)]
        net = nets[0] if members == 1 else DescriptorEnsemble(nets)
        t0 = time.perf_counter()
        p = Predictor(net, fmt, db, src.names, size, bf16=bf16, crop="box", device="cpu", cache_dir=cache.name, **how)
        out[f"{tag}load_s"] = time.perf_counter() - t0
        if tag == "verify_":  # a second start reads them from the cache
            t0 = time.perf_counter()
            Predictor(net, fmt, db, src.names, size, bf16=bf16, crop="box", device="cpu", cache_dir=cache.name, **how)
            out["verify_cached_load_s"] = time.perf_counter() - t0
        ms, per = _time_detections(p, frames, images)
        out.update({f"{tag}one_median_ms": float(np.median(ms)), f"{tag}one_p90_ms": float(np.percentile(ms, 90)),
                    f"{tag}frame_batched_median_ms": float(np.median(per)),
                    f"{tag}frame_batched_p90_ms": float(np.percentile(per, 90))})
        out["detections"] = len(ms)
    cache.cleanup()
    return out


def _time_detections(p: Predictor, frames: dict, images: dict) -> tuple[np.ndarray, np.ndarray]:
    """Milliseconds per detection: each box in its own call, and a frame's boxes in one call."""
    one, batched = [], []
    for key, boxes in frames.items():
        rgb, _, K, _ = images[key]
        p.predict(rgb, K, bbox=boxes[0])  # warm (first call of a shape)
        for b in boxes:
            t0 = time.perf_counter()
            p.predict(rgb, K, bbox=b)
            one.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        p.predict(rgb, K, bbox=boxes)
        batched.append((time.perf_counter() - t0) / len(boxes))
    return 1e3 * np.asarray(one), 1e3 * np.asarray(batched)


def report(r: dict) -> str:
    if "skipped" in r:
        return f"skipped: {r['skipped']}"
    verdict = "met" if r["one_median_ms"] <= TARGET_MS else "NOT met"
    return "\n".join([
        f"{r['detections']} GT boxes (visib >= 0.7) in {r['frames']} real LM-O frames, {r['templates']:,} templates, "
        f"model=wide, box crops, {r.get('precision', 'bf16')}:",
        "",
        "| measure | median ms | p90 ms | target | verdict |", "|---|---|---|---|---|",
        f"| one detection per call (crop, network, search, translation) | {r['one_median_ms']:.2f} | {r['one_p90_ms']:.2f} "
        f"| <= {TARGET_MS} ms median | {verdict} |",
        f"| a frame's detections in one call, per detection | {r['frame_batched_median_ms']:.2f} | "
        f"{r['frame_batched_p90_ms']:.2f} | - | - |",
    ] + ([
        f"| the preset's matching (two networks, k=10 refine vote, +-7.5 deg variants, box-shape gate), one detection per call | "
        f"{r['ensemble2_one_median_ms']:.2f} | "
        f"{r['ensemble2_one_p90_ms']:.2f} | - | - |",
        f"| the preset's matching, a frame's detections in one call, per detection | {r['ensemble2_frame_batched_median_ms']:.2f} | "
        f"{r['ensemble2_frame_batched_p90_ms']:.2f} | - | - |",
    ] if "ensemble2_one_median_ms" in r else []) + ([
        f"| `lmo_synthetic`'s matching (one network, gate 0.32, gradient verification of 50 templates x 5 rolls x 9 offsets), one "
        f"detection per call | {r['verify_one_median_ms']:.2f} | {r['verify_one_p90_ms']:.2f} | - | - |",
        f"| `lmo_synthetic`'s matching, a frame's detections in one call, per detection | "
        f"{r['verify_frame_batched_median_ms']:.2f} | {r['verify_frame_batched_p90_ms']:.2f} | - | - |",
        "",
        f"Predictor start-up with the verification (the templates' gradient features at 5 rolls): "
        f"{r['verify_load_s']:.1f} s the first time, {r['verify_cached_load_s']:.1f} s from the cache "
        f"(`paths.cache_dir`), against {r['load_s']:.1f} s without.",
    ] if "verify_one_median_ms" in r else []))


if __name__ == "__main__":
    print(report(main()))
