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
from omegaconf import DictConfig

from tripose.analysis.patch_grids import triplet_grid
from tripose.data.atomic import atomic_path
from tripose.run.config import validate
from tripose.run.errors import RunFolderGuard, hydra_multirun, hydra_raises, one_line_errors, take_verbose_flag


def write_png_atomic(path: Path, rgb: np.ndarray) -> None:
    """Writes an RGB image atomically."""
    with atomic_path(path, ".png") as tmp:
        if not cv2.imwrite(str(tmp), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)):
            raise OSError(f"could not write {path}")


def run(cfg: DictConfig, batches: int = 3, count: int = 8) -> list[Path]:
    """Writes ``batches`` preview grids of ``count`` triplets; returns their paths."""
    from tripose.run.builders import build_datamodule

    validate(cfg)
    dm = build_datamodule(cfg)
    dm.setup()
    loader = dm.train_dataloader()
    ds = loader.dataset
    out = Path(cfg.paths.output_dir) / "preview"
    paths = []
    for i in range(batches):
        _, raw = ds.make_batch(return_raw=True)
        path = out / f"batch_{i}.png"
        write_png_atomic(path, triplet_grid(raw, min(count, ds.batch), cfg.patch.cube))
        paths.append(path)
    print("preview: " + ", ".join(str(p) for p in paths))
    return paths


@hydra.main(version_base="1.3", config_path="conf", config_name="train")
def main(cfg: DictConfig) -> None:
    # As tripose.train's: one line inside the task, and a failed preview's folder does not stay.
    guard = RunFolderGuard(cfg.paths.output_dir, new=not cfg.get("resume"))
    with one_line_errors("tripose.preview", on_failure=guard.settle, keep_exceptions=hydra_multirun()):
        run(cfg, cfg.get("preview_batches", 3), cfg.get("preview_count", 8))


def cli() -> None:
    """The ``tripose-preview`` console script (and ``python -m tripose.preview``); ``--verbose``
    keeps tracebacks."""
    import sys

    from tripose.run.overrides import exit_on_bad_overrides, expand_home

    take_verbose_flag()
    expand_home(sys.argv)  # data.root=~/cad: the shell leaves that ~ to us
    with one_line_errors("tripose.preview"):
        exit_on_bad_overrides(sys.argv[1:], "tripose.preview")
        with hydra_raises("tripose.preview"):
            main()


if __name__ == "__main__":
    cli()
