"""See what the network sees: ``python -m tripose.preview [overrides]``.

Writes PNG grids of training triplets with the configured noise and augmentation into
``<run dir>/preview/batch_<i>.png``: rows are anchor, puller and pusher; each cell shows colour,
depth (dark = near) and normals (x, y, z mapped to RGB) side by side.
"""
from __future__ import annotations

from pathlib import Path

import cv2
import hydra
import numpy as np
import torch
from omegaconf import DictConfig

from tripose.config import validate
from tripose.data.normals import normals_from_depth
from tripose.io import atomic_path


def _cell(rgb: torch.Tensor, depth: torch.Tensor, cube: float) -> np.ndarray:
    """(3, S, S) colour and (1, S, S) depth -> (S, 3S, 3) uint8: colour | depth | normals."""
    n = normals_from_depth(depth[None], cube)[0]
    parts = [rgb, depth.expand(3, -1, -1), torch.where(n.abs().sum(0) > 0, (n + 1) / 2, 0)]
    img = torch.cat([p.clamp(0, 1) for p in parts], dim=2)
    return (img.permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)


def triplet_grid(batch: dict[str, torch.Tensor], raw: dict[str, torch.Tensor], count: int, cube: float, pad: int = 2) -> np.ndarray:
    """A (3 rows x count) grid image of a batch's raw patches; (H, W, 3) uint8 RGB."""
    rows = []
    for role in ("anchor", "puller", "pusher"):
        cells = [_cell(raw[f"rgb_{role}"][i], raw[f"depth_{role}"][i], cube) for i in range(count)]
        cells = [np.pad(c, ((pad, pad), (pad, pad), (0, 0)), constant_values=255) for c in cells]
        rows.append(np.concatenate(cells, axis=1))
    return np.concatenate(rows, axis=0)


def write_png_atomic(path: Path, rgb: np.ndarray) -> None:
    """Writes an RGB image atomically."""
    with atomic_path(path, ".png") as tmp:
        if not cv2.imwrite(str(tmp), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)):
            raise OSError(f"could not write {path}")


def run(cfg: DictConfig, batches: int = 3, count: int = 8) -> list[Path]:
    """Writes ``batches`` preview grids of ``count`` triplets; returns their paths."""
    from tripose.train import build_datamodule

    validate(cfg)
    dm = build_datamodule(cfg)
    dm.setup()
    loader = dm.train_dataloader()
    ds = loader.dataset
    out = Path(cfg.paths.output_dir) / "preview"
    paths = []
    for i in range(batches):
        batch, raw = ds.make_batch(return_raw=True)
        path = out / f"batch_{i}.png"
        write_png_atomic(path, triplet_grid(batch, raw, min(count, ds.batch), cfg.patch.cube))
        paths.append(path)
    print("preview: " + ", ".join(str(p) for p in paths))
    return paths


@hydra.main(version_base="1.3", config_path="conf", config_name="train")
def main(cfg: DictConfig) -> None:
    run(cfg, cfg.get("preview_batches", 3), cfg.get("preview_count", 8))


def cli() -> None:
    """The ``tripose-preview`` console script (and ``python -m tripose.preview``)."""
    main()


if __name__ == "__main__":
    cli()
