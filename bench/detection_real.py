"""One detection end to end on real LM-O frames: the colour-only Predictor (box crops) on the GT
boxes of ``$TRIPOSE_DATA/lmo`` (or ``../shared/data/lmo``), model already loaded.

Issue 17's target: <= 6.5 ms median per detection (100x faster than OpenCV LINE-2D's ~650 ms per
query over the same templates). The set-up is the LM-O colour preset's: ``model=wide``, 64 px
box crops, 8 objects x 623 templates = 4,984, bf16 autocast as the CPU trainer runs; the network
is untrained and the templates are random patches (the time does not depend on the weights or on
what the templates show). Two figures: each detection alone (one ``predict`` call per box) and a
frame's detections in one call, per detection. The target row matches plainly (one network,
1-NN); the further rows match as each LM-O preset does, read from its config (``members`` and
the ``retrieval`` group, :data:`PRESETS`), so they follow the presets: the gradient verification
(``retrieval.verify=edges``, its start-up timed twice: cutting the templates' features, then
reading them from the cache), the box-shape gate, and for ``lmo_colour_long`` two networks side by
side and the in-plane variants (three network passes per crop). The network runs in the
machine's training precision (bf16 autocast where the CPU has bf16 units, else fp32).

``python -m bench.detection_real``
"""
from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from hydra import compose, initialize_config_dir

from bench.fake import fake_set
from tripose.conf import CONF_DIR
from tripose.data.bop import BopObjects
from tripose.data.patches import InputFormat
from tripose.models.convnet import ConvNet
from tripose.models.ensemble import DescriptorEnsemble
from tripose.predictor import Predictor
from tripose.run.config import cpu_has_bf16
from tripose.run.runtime import keep_freed_memory

ROOT = Path(__file__).resolve().parents[1]
TARGET_MS = 6.5
#: The presets whose matching gets its own rows, as their configs set it.
PRESETS = ("lmo_colour", "lmo_synthetic", "lmo_colour_long")
#: The ``retrieval`` keys the Predictor takes.
MATCHING = ("k", "refine", "vote", "aspect_tol", "inplane_tta", "verify", "verify_k", "verify_rolls", "verify_shift")


def preset_matching(name: str) -> tuple[int, dict]:
    """(networks, Predictor keyword arguments) of ``+experiment=<name>``'s matching."""
    with initialize_config_dir(str(CONF_DIR), version_base=None):
        cfg = compose("train", overrides=[f"+experiment={name}", "data.root=/nonexistent"])
    r = cfg.retrieval
    how = {key: tuple(r[key]) if key in ("inplane_tta", "verify_rolls") else r[key] for key in MATCHING if key in r}
    return int(cfg.get("members", 1)), how


def describe(members: int, how: dict) -> str:
    """The matching in words, e.g. ``one network, k=10, gate 0.26, gradient verification of 50 templates x 5
    rolls x 9 offsets``."""
    parts = ["one network" if members == 1 else f"{members} networks", f"k={how.get('k', 1)}"]
    parts += [key for key in ("refine", "vote") if how.get(key)]
    if how.get("inplane_tta"):
        parts.append(f"{len(how['inplane_tta'])} in-plane variants")
    if how.get("aspect_tol") is not None:
        parts.append(f"gate {how['aspect_tol']:g}")
    if how.get("verify"):
        offsets = (2 * int(how.get("verify_shift", 1)) + 1) ** 2
        parts.append(f"gradient verification of {how.get('verify_k', 50)} templates x "
                     f"{len(how.get('verify_rolls', ())) + 1} rolls x {offsets} offsets")
    return ", ".join(parts)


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
    # One network matched 1-NN (k=5 answers), then each preset's own matching.
    presets = {name: preset_matching(name) for name in PRESETS}
    runs = [("", 1, {"k": 5})] + [(f"{name}_", *m) for name, m in presets.items()]
    bf16 = cpu_has_bf16()
    out["precision"] = "bf16" if bf16 else "fp32"
    out["matching"] = {name: describe(*m) for name, m in presets.items()}
    cache = tempfile.TemporaryDirectory()  # the verification's template features, cut once
    for tag, members, how in runs:
        nets = [ConvNet(in_channels=3, descriptor_dim=32, patch_size=size, widths=(32, 64, 128)) for _ in range(members)]
        net = nets[0] if members == 1 else DescriptorEnsemble(nets)
        first_features = how.get("verify") is not None and "verify_load_s" not in out
        t0 = time.perf_counter()
        p = Predictor(net, fmt, db, src.names, size, bf16=bf16, crop="box", device="cpu", cache_dir=cache.name, **how)
        out[f"{tag}load_s"] = time.perf_counter() - t0
        if first_features:  # the templates' features cut once, then read back by a second start
            out["verify_load_s"] = out[f"{tag}load_s"]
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
    ] + [row for name in PRESETS if f"{name}_one_median_ms" in r for row in (
        f"| `{name}`'s matching ({r['matching'][name]}), one detection per call | {r[f'{name}_one_median_ms']:.2f} | "
        f"{r[f'{name}_one_p90_ms']:.2f} | - | - |",
        f"| `{name}`'s matching, a frame's detections in one call, per detection | "
        f"{r[f'{name}_frame_batched_median_ms']:.2f} | {r[f'{name}_frame_batched_p90_ms']:.2f} | - | - |",
    )] + ([
        "",
        f"Predictor start-up with the verification (the templates' gradient features at every roll): "
        f"{r['verify_load_s']:.1f} s the first time, {r['verify_cached_load_s']:.1f} s from the cache "
        f"(`paths.cache_dir`), against {r['load_s']:.1f} s without.",
    ] if "verify_load_s" in r else []))


if __name__ == "__main__":
    print(report(main()))
