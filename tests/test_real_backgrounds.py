"""noise=real: pair discovery, depth decoding, metric crops, and bad folders."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from tripose.augment.background_folder import decode_depth, find_pairs
from tripose.augment.packed import pack, unpack
from tripose.augment.real import RealBackgrounds

from .conftest import SHARED_DATA


def _scene(folder: Path, name: str = "a", z_mm: int = 1500, size=(80, 60)) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    w, h = size
    rgb = np.zeros((h, w, 3), np.uint8)
    rgb[:, : w // 2] = (0, 0, 255)  # BGR: left half red
    cv2.imwrite(str(folder / f"{name}_color.png"), rgb)
    depth = np.full((h, w), z_mm, np.uint16)
    depth[:5] = 0  # a missing band
    cv2.imwrite(str(folder / f"{name}_depth.png"), depth)


def _batch(b=8, s=32):
    mask = torch.zeros(b, 1, s, s, dtype=torch.bool)
    mask[..., 12:20, 12:20] = True
    return pack(torch.zeros(b, 3, s, s), torch.where(mask, 0.5, 1.0), mask)


def test_metric_crops_and_replay(tmp_path):
    _scene(tmp_path / "room")
    noise = RealBackgrounds.from_folder(str(tmp_path), depth={"room": 0.001}, fx=100.0, cube=0.4, max_gap=0.0, seed=0)
    assert len(noise) == 1
    x = _batch()
    out = noise(x)
    rgb, depth, mask = unpack(out)
    # The surface at 1.5 m sits right behind the cube (gap 0): normalised depth 1.0 - ~0.0.
    bg = depth[~mask]
    assert float(bg.median()) == pytest.approx(1.0, abs=0.02)
    # Colour comes from the image: red or black, never anything else.
    r, gch = rgb[:, 0][~mask[:, 0]], rgb[:, 1][~mask[:, 0]]
    assert float(gch.max()) < 1e-3 and float(r.max()) > 0.9
    assert torch.equal(noise(x, params=noise._params), out)  # a replay gives the original draw back
    assert torch.all(rgb[mask.expand_as(rgb)] == 0)


def test_surface_in_the_cube_and_missing_depth(tmp_path):
    _scene(tmp_path, z_mm=1000)
    noise = RealBackgrounds.from_folder(str(tmp_path), default_scale=0.001, fx=100.0, cube=0.4, max_gap=0.2, seed=1)
    p = noise.forward_parameters((64, 5, 32, 32))
    assert torch.all(p["z_obj"] <= 1.0 - 0.2 + 1e-6) and torch.all(p["z_obj"] >= 1.0 - 0.4 - 1e-6)
    _, depth, mask = unpack(noise(_batch(64), params=p))
    assert 0.5 <= float(depth[~mask].median()) <= 1.0


def test_bad_folders(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        RealBackgrounds.from_folder(str(tmp_path / "nope"))
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="no colour/depth pairs"):
        RealBackgrounds.from_folder(str(tmp_path / "empty"))
    _scene(tmp_path / "lonely")
    (tmp_path / "lonely" / "a_depth.png").unlink()
    with pytest.raises(ValueError, match="a_color.png has no depth"):
        RealBackgrounds.from_folder(str(tmp_path / "lonely"))
    _scene(tmp_path / "noscale")
    with pytest.raises(ValueError, match="noise.depth has no entry"):
        RealBackgrounds.from_folder(str(tmp_path / "noscale"), default_scale=None)
    with pytest.raises(ValueError, match="unknown encoding"):
        RealBackgrounds.from_folder(str(tmp_path / "noscale"), depth={"a_depth.png": "kinect_v9"})


@pytest.mark.skipif(not (SHARED_DATA / "backgrounds").is_dir(), reason="../shared/data/backgrounds absent")
def test_shared_backgrounds_decode_to_plausible_metres():
    from tests.conftest import compose

    cfg = compose(["noise=real"])
    root = Path(cfg.noise.root)
    pairs = find_pairs(root)
    assert len(pairs) == 6
    noise = RealBackgrounds.from_folder(str(root), depth=dict(cfg.noise.depth), seed=0)
    for name, z in zip(noise.names, noise.depth):
        valid = z[z > 0]
        assert valid.size > 0.3 * z.size, name
        assert 0.4 < float(np.median(valid)) < 8.0, (name, float(np.median(valid)))
    rgb, depth, mask = unpack(noise(_batch(16, 64)))
    assert float(rgb[~mask.expand_as(rgb)].std()) > 0.05
    assert decode_depth(root / "kinect_room" / "depth_1.pgm", 0.001).max() < 12
