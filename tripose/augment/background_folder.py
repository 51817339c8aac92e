"""Reads a folder of real RGB-D backgrounds (``noise=real``, :mod:`tripose.augment.real`).

A folder (searched recursively) holds colour/depth pairs: a colour file whose name contains
``color`` or ``rgb`` and a depth file named the same with ``depth`` in its place (any image
extension). Depth encodings differ between sources, so ``depth`` maps a folder or a file,
relative to the root, to either metres per stored unit (e.g. ``0.001`` for millimetres) or a
named encoding (see :data:`DECODERS`); the most specific entry wins, ``default_scale`` covers the
rest. Zero (or the encoding's invalid value) means missing depth.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

_IMAGE_EXTS = (".png", ".jpg", ".jpeg", ".ppm", ".pgm", ".tif", ".tiff", ".bmp")


def _nyu_disparity(raw: np.ndarray) -> np.ndarray:
    # NYU v2 raw Kinect disparity, stored little-endian against the PGM spec (OpenCV reads it
    # big-endian); 2047 is invalid. Conversion of the NYU toolbox.
    d = raw.byteswap().astype(np.float64)
    z = 351.3 / np.maximum(1092.5 - d, 1e-6)
    return np.where((d >= 2047) | (d <= 0) | (z <= 0) | (z > 20), 0.0, z)


def _sun_bitshift(raw: np.ndarray) -> np.ndarray:
    # SUN RGB-D stores millimetres rotated by 3 bits.
    v = raw.astype(np.uint32)
    return (((v >> 3) | (v << 13)) & 0xFFFF).astype(np.float64) / 1000.0


#: Named depth encodings: raw uint16 image -> metres (0 = missing).
DECODERS = {"nyu_disparity": _nyu_disparity, "sun_bitshift": _sun_bitshift}


def _depth_rule(rel: Path, depth: Mapping[str, float | str], default_scale: float | None) -> float | str:
    """The most specific ``depth`` entry for a depth file at ``rel`` (relative to the root)."""
    for cand in [rel, *rel.parents]:
        key = cand.as_posix()
        if key in depth:
            return depth[key]
    if default_scale is None:
        raise ValueError(f"noise.depth has no entry for {rel.as_posix()} and noise.default_scale is not set")
    return default_scale


def decode_depth(path: Path, rule: float | str) -> np.ndarray:
    """Reads a depth image and returns metres, (H, W) float32, 0 where missing."""
    raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if raw is None:
        raise ValueError(f"cannot read depth image {path}")
    if raw.ndim != 2:
        raise ValueError(f"depth image {path} has {raw.shape[2]} channels; expected one")
    if isinstance(rule, str):
        if rule not in DECODERS:
            raise ValueError(f"noise.depth: unknown encoding {rule!r} for {path}; choose a scale or one of {sorted(DECODERS)}")
        z = DECODERS[rule](raw)
    else:
        z = raw.astype(np.float64) * float(rule)
    return np.where(np.isfinite(z) & (z > 0), z, 0).astype(np.float32)


def find_pairs(root: Path) -> list[tuple[Path, Path]]:
    """(colour, depth) file pairs under ``root``, sorted; raises when a colour file has no depth."""
    pairs = []
    for c in sorted(p for p in root.rglob("*") if p.suffix.lower() in _IMAGE_EXTS):
        stem = c.stem
        key = "color" if "color" in stem.lower() else "rgb" if "rgb" in stem.lower() else None
        if key is None or "depth" in stem.lower():
            continue
        i = stem.lower().index(key)
        dstem = stem[:i] + "depth" + stem[i + len(key):]
        ds = [c.with_name(dstem + e) for e in _IMAGE_EXTS if c.with_name(dstem + e).exists()]
        if not ds:
            raise ValueError(f"background {c} has no depth image ({dstem}.*) beside it")
        pairs.append((c, ds[0]))
    return pairs


@dataclass
class BackgroundImages:
    """Real RGB-D backgrounds in memory.

    Attributes:
        rgb: per image, (H, W, 3) float32 colour in [0, 1].
        depth: per image, (H, W) float32 metres, 0 where missing.
        names: per image, its colour file relative to the folder.
    """

    rgb: list[np.ndarray]
    depth: list[np.ndarray]
    names: list[str]


def load_backgrounds(root: str | Path, depth: Mapping[str, float | str] | None = None,
                     default_scale: float | None = 0.001) -> BackgroundImages:
    """Every colour/depth pair under ``root``, decoded (see the module note); errors name the file."""
    folder = Path(root)
    if not folder.is_dir():
        raise ValueError(f"noise.root: background folder {folder} does not exist")
    pairs = find_pairs(folder)
    if not pairs:
        raise ValueError(f"noise.root: no colour/depth pairs (*color*/*rgb* with *depth*) under {folder}")
    out = BackgroundImages([], [], [])
    rules = dict(depth or {})
    for c, d in pairs:
        rgb = cv2.imread(str(c), cv2.IMREAD_COLOR)
        if rgb is None:
            raise ValueError(f"cannot read background colour image {c}")
        z = decode_depth(d, _depth_rule(d.relative_to(folder), rules, default_scale))
        if z.shape != rgb.shape[:2]:
            raise ValueError(f"background {c} is {rgb.shape[1]}x{rgb.shape[0]} but its depth {d} is {z.shape[1]}x{z.shape[0]}")
        if not (z > 0).any():
            raise ValueError(f"background depth {d} has no valid pixel")
        out.rgb.append(cv2.cvtColor(rgb, cv2.COLOR_BGR2RGB).astype(np.float32) / 255)
        out.depth.append(z)
        out.names.append(c.relative_to(folder).as_posix())
    return out
