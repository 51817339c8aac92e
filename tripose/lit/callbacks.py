"""Callbacks: figures of each evaluation in TensorBoard.

The metrics themselves are computed by :class:`tripose.lit.module.TriposeModule` (torchmetrics
classes, logged as scalars); this callback draws what is better seen than read: the angular-error
histogram every ``every_n_epochs``, the 3-D descriptors as a scatter coloured by object (the
paper's figure), and longer descriptors in TensorBoard's embedding projector at test time.
"""
from __future__ import annotations

import lightning as L
import torch
from lightning.pytorch.loggers import TensorBoardLogger

from tripose.metrics.retrieval import AngularAccuracy
from tripose.plots import angle_error_histogram, descriptor_scatter


class RetrievalFigures(L.Callback):
    """Logs figures of the module's ``last_eval`` after validation and test (rank 0 only).

    Args:
        every_n_epochs: validation epochs between figures (the test always gets them).
        max_points: queries drawn in the scatter / projector at most (a seeded subset).
    """

    def __init__(self, every_n_epochs: int = 5, max_points: int = 2000) -> None:
        if every_n_epochs < 1 or max_points < 1:
            raise ValueError(f"callbacks.figures: every_n_epochs and max_points must be >= 1, got {every_n_epochs}, {max_points}")
        self.every_n_epochs, self.max_points = every_n_epochs, max_points

    def _writer(self, trainer: L.Trainer):
        for lg in trainer.loggers:
            if isinstance(lg, TensorBoardLogger):
                return lg.experiment
        return None

    def _log(self, trainer: L.Trainer, module, test: bool) -> None:
        ev = getattr(module, "last_eval", None)
        writer = self._writer(trainer)
        if not ev or writer is None or not trainer.is_global_zero:
            return
        prefix, qs, step = ev["prefix"], ev["queries"], trainer.global_step
        acc = AngularAccuracy()
        acc.update(ev["pred_obj"], ev["pred_q"], qs["obj"], qs["q"])
        edges, counts = acc.histogram()
        writer.add_figure(f"{prefix}/angle_error_histogram",
                          angle_error_histogram(edges, counts, f"{prefix}, epoch {trainer.current_epoch}"), step)
        f, obj = qs["f"], qs["obj"]
        if len(f) > self.max_points:
            keep = torch.randperm(len(f), generator=torch.Generator().manual_seed(0))[: self.max_points]
            f, obj = f[keep], obj[keep]
        names = list(getattr(module, "names", []) or [])
        if f.shape[1] == 3:
            writer.add_figure(f"{prefix}/descriptors", descriptor_scatter(f, obj, names or None, f"{prefix} descriptors"), step)
        elif test:
            labels = [names[o] if o < len(names) else str(o) for o in obj.tolist()]
            writer.add_embedding(f, metadata=labels, tag=f"{prefix}_descriptors", global_step=step)

    def on_validation_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if trainer.sanity_checking or (trainer.current_epoch + 1) % self.every_n_epochs:
            return
        self._log(trainer, pl_module, test=False)

    def on_test_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self._log(trainer, pl_module, test=True)
