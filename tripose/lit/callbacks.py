"""Callbacks: what TensorBoard shows besides the scalars.

The metrics themselves are computed by :class:`tripose.lit.module.TriposeModule` (torchmetrics
classes, logged as scalars); these callbacks draw what is better seen than read: the angular-error
histogram every ``every_n_epochs``, the 3-D descriptors as a scatter coloured by object (the
paper's figure), longer descriptors in TensorBoard's embedding projector and test queries above
their matched templates at test time (:class:`RetrievalFigures`), and the training triplets as
the network gets them (:class:`TrainingTriplets`). :class:`WeightEMA` keeps the moving average
of the weights that validation, the checkpoints and the test use (``ema_decay``).
"""
from __future__ import annotations

import lightning as L
import torch
from lightning.pytorch.callbacks import EMAWeightAveraging
from lightning.pytorch.loggers import TensorBoardLogger
from lightning.pytorch.trainer.states import TrainerFn

from tripose.analysis.patch_grids import pair_grid, triplet_grid
from tripose.analysis.plots import angle_error_histogram, descriptor_scatter
from tripose.data.datamodule import TripletBatches
from tripose.metrics.retrieval import AngularAccuracy


def tensorboard_writer(trainer: L.Trainer):
    """The run's TensorBoard SummaryWriter, or None without a TensorBoard logger."""
    for lg in trainer.loggers:
        if isinstance(lg, TensorBoardLogger):
            return lg.experiment
    return None


def log_run_hparams(trainer: L.Trainer, config: dict, metrics: dict[str, float]) -> None:
    """The composed config (flattened keys, ``data/root``, ...) with the final overall test figures
    as TensorBoard hparams: the HParams tab then compares the jobs of a sweep side by side."""
    final = {k: float(v) for k, v in metrics.items()
             if k.startswith("test/") and k.count("/") == 1 and isinstance(v, (int, float))}  # no intervals
    for lg in trainer.loggers:
        if isinstance(lg, TensorBoardLogger):
            lg.log_hyperparams(config, final)


class RetrievalFigures(L.Callback):
    """Logs figures of the module's ``last_eval`` after validation and test (rank 0 only).

    Args:
        every_n_epochs: validation epochs between figures (the test always gets them).
        max_points: queries drawn in the scatter / projector at most (a seeded subset).
    """

    def __init__(self, every_n_epochs: int = 5, max_points: int = 2000, pairs: int = 16) -> None:
        if every_n_epochs < 1 or max_points < 1 or pairs < 0:
            raise ValueError(f"callbacks.figures: every_n_epochs and max_points must be >= 1 and pairs >= 0, "
                             f"got {every_n_epochs}, {max_points}, {pairs}")
        self.every_n_epochs, self.max_points, self.pairs = every_n_epochs, max_points, pairs

    def _log(self, trainer: L.Trainer, module, test: bool) -> None:
        ev = getattr(module, "last_eval", None)
        writer = tensorboard_writer(trainer)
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
        sets = getattr(trainer.datamodule, "sets", None) if trainer.datamodule is not None else None
        if test and self.pairs and sets and "test" in sets and "index" in qs and "template" in ev:
            # A seeded sample of queries (rows 1) above the templates they matched (rows 2).
            n = min(self.pairs, len(qs["index"]))
            pick = torch.randperm(len(qs["index"]), generator=torch.Generator().manual_seed(0))[:n]
            q_rgb = sets["test"].rgb[qs["index"][pick]].float() / 255
            t_rgb = sets["db"].rgb[ev["template"][pick]].float() / 255
            writer.add_image(f"{prefix}/queries_and_matches", pair_grid(q_rgb, t_rgb), step, dataformats="HWC")

    def on_validation_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if trainer.sanity_checking or (trainer.current_epoch + 1) % self.every_n_epochs:
            return
        self._log(trainer, pl_module, test=False)

    def on_test_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self._log(trainer, pl_module, test=True)


class TrainingTriplets(L.Callback):
    """Logs a grid of training triplets (anchor, puller, pusher rows; colour | depth | normals per
    cell) every ``every_n_epochs``: the first batch of the epoch, as the network got it.

    The batch is the training's own (its raw patches are kept, no extra draw), so logging changes
    no random stream: a run with and without it trains identically.

    Args:
        every_n_epochs: epochs between grids (the first epoch always gets one).
        count: triplets in a grid.
    """

    def __init__(self, every_n_epochs: int = 10, count: int = 8) -> None:
        if every_n_epochs < 1 or count < 1:
            raise ValueError(f"callbacks.triplets: every_n_epochs and count must be >= 1, got {every_n_epochs}, {count}")
        self.every_n_epochs, self.count = every_n_epochs, count

    @staticmethod
    def _dataset(trainer: L.Trainer) -> TripletBatches | None:
        """The training batches, when they are tripose's (another dataset keeps no raw patches)."""
        ds = getattr(trainer.train_dataloader, "dataset", None)
        return ds if isinstance(ds, TripletBatches) else None

    def on_train_epoch_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        ds = self._dataset(trainer)
        due = trainer.current_epoch % self.every_n_epochs == 0
        if ds is not None and trainer.is_global_zero and due:
            ds.want_raw = True

    def on_train_batch_end(self, trainer: L.Trainer, pl_module: L.LightningModule, outputs, batch, batch_idx: int) -> None:
        ds = self._dataset(trainer)
        raw = ds.last_raw if ds is not None else None
        if raw is None:
            return
        ds.last_raw = None
        writer = tensorboard_writer(trainer)
        if writer is not None:
            n = min(self.count, len(raw["rgb_anchor"]))
            cube = float(getattr(getattr(ds, "fmt", None), "cube", 0.4))
            grid = triplet_grid(raw, n, cube)
            writer.add_image("train/triplets", grid, trainer.global_step, dataformats="HWC")


class WeightEMA(EMAWeightAveraging):
    """Lightning's exponential moving average of the weights (updated after every step; validation
    swaps it in, checkpoints hold it as ``state_dict`` and the raw weights as
    ``current_model_state``), with one change: loading a checkpoint outside ``fit`` keeps its
    ``state_dict``. Lightning's callback would put the raw weights back whenever it has an average
    (as after ``fit``), so ``trainer.test(ckpt_path="best")`` would test the raw weights, not the
    average that was validated and chosen."""

    def on_load_checkpoint(self, trainer: L.Trainer, pl_module: L.LightningModule, checkpoint: dict) -> None:
        if trainer.state.fn == TrainerFn.FITTING:  # resume: the average and the raw weights, as saved
            super().on_load_checkpoint(trainer, pl_module, checkpoint)
