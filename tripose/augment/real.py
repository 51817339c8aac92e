"""``noise=real``: random crops of real RGB-D scenes behind the object.

A folder (searched recursively) holds colour/depth pairs: a colour file whose name contains
``color`` or ``rgb`` and a depth file named the same with ``depth`` in its place (any image
extension). Depth encodings differ between sources, so ``depth`` maps a folder or a file,
relative to the root, to either metres per stored unit (e.g. ``0.001`` for millimetres) or a
named encoding (see :data:`DECODERS`); the most specific entry wins, ``default_scale`` covers the
rest. Zero (or the encoding's invalid value) means missing depth.

Crops are metric: a crop centred at a background pixel of depth ``z`` puts the object's cube
just in front of that surface, at distance ``z_obj``, and covers the cube's ``fx * cube / z_obj``
pixels, resized to the patch; depth is normalised in that cube (far or missing = 1).
"""
from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import cv2
import numpy as np
import torch

from tripose.augment.background import BackgroundNoise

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


class RealBackgrounds(BackgroundNoise):
    """Crops of real RGB-D backgrounds (see the module note).

    Args:
        root: folder of colour/depth pairs.
        depth: {relative folder or file: metres per unit | encoding name}.
        default_scale: metres per unit for depth files no ``depth`` entry covers (None: error).
        fx: focal length of the background images, pixels (Kinect-like ~525).
        cube: the patch cube side, metres.
        max_gap: the object's cube sits up to this far (metres) in front of the surface.
        seed: generator seed.
    """

    def __init__(
        self, root: str, depth: Mapping[str, float | str] | None = None, default_scale: float | None = 0.001,
        fx: float = 525.0, cube: float = 0.4, max_gap: float = 0.2, seed: int = 0,
    ) -> None:
        super().__init__(seed)
        folder = Path(root)
        if not folder.is_dir():
            raise ValueError(f"noise.root: background folder {folder} does not exist")
        pairs = find_pairs(folder)
        if not pairs:
            raise ValueError(f"noise.root: no colour/depth pairs (*color*/*rgb* with *depth*) under {folder}")
        self.cube, self.fx, self.max_gap = float(cube), float(fx), float(max_gap)
        self.rgb, self.depth, self.names = [], [], []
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
            self.rgb.append(cv2.cvtColor(rgb, cv2.COLOR_BGR2RGB).astype(np.float32) / 255)
            self.depth.append(z)
            self.names.append(c.relative_to(folder).as_posix())
        # Valid-depth pixels per image, to centre crops on real surfaces.
        self._valid = [np.flatnonzero(z > 0) for z in self.depth]

    def __len__(self) -> int:
        return len(self.rgb)

    def sample(self, batch: int, size: int) -> dict[str, torch.Tensor]:
        g = self.generator
        img = torch.randint(len(self.rgb), (batch,), generator=g)
        pick = torch.rand(batch, generator=g)
        centre = torch.zeros(batch, 2)
        surface = torch.zeros(batch)
        for i in range(batch):
            valid = self._valid[int(img[i])]
            flat = int(valid[min(int(pick[i] * len(valid)), len(valid) - 1)])
            h, w = self.depth[int(img[i])].shape
            centre[i] = torch.tensor([flat % w, flat // w], dtype=torch.float32)
            surface[i] = float(self.depth[int(img[i])].flat[flat])
        gap = torch.rand(batch, generator=g) * self.max_gap
        return {
            "image": img, "centre": centre, "z_obj": (surface - self.cube / 2 - gap).clamp(min=self.cube),
            "flip": torch.rand(batch, generator=g) < 0.5,
        }

    def draw(self, params, x):
        b, size = x.shape[0], x.shape[-1]
        rgb_out = np.zeros((b, 3, size, size), np.float32)
        depth_out = np.ones((b, 1, size, size), np.float32)
        for i in range(b):
            k = int(params["image"][i])
            u, v = params["centre"][i].tolist()
            z_obj = float(params["z_obj"][i])
            scale = self.fx * self.cube / z_obj / size  # source pixels per patch pixel
            sx = -scale if bool(params["flip"][i]) else scale
            c = (size - 1) / 2
            M = np.array([[sx, 0, u - sx * c], [0, scale, v - scale * c]], np.float32)  # patch -> source
            flags = cv2.WARP_INVERSE_MAP
            rgb = cv2.warpAffine(self.rgb[k], M, (size, size), flags=flags | cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
            z = cv2.warpAffine(self.depth[k], M, (size, size), flags=flags | cv2.INTER_NEAREST, borderMode=cv2.BORDER_REFLECT)
            d = (z - (z_obj - self.cube / 2)) / self.cube
            rgb_out[i] = rgb.transpose(2, 0, 1)
            depth_out[i, 0] = np.where(z > 0, np.clip(d, 0, 1), 1.0)
        return torch.from_numpy(rgb_out), torch.from_numpy(depth_out)
