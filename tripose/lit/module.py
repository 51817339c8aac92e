"""LightningModule: triplet training and per-epoch 1-NN evaluation against the templates."""
from __future__ import annotations

import logging
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace

import lightning as L
import torch
from torch import nn

from tripose.losses.triplet import TripletPairLoss
from tripose.metrics.evaluation import edge_inputs, edge_templates, evaluate_descriptors
from tripose.retrieval.match import RetrievalSettings

log = logging.getLogger(__name__)

# Evaluation figures are computed on every rank from the gathered queries, so they need no
# sync_dist reduction; Lightning's advice to add one does not apply.
warnings.filterwarnings("ignore", message=r"It is recommended to use `self.log\('(val|test)/")


class TriposeModule(L.LightningModule):
    """Trains a descriptor network with the triplet + pair loss; evaluates by 1-NN retrieval.

    Args:
        net: the descriptor network, (B, C, S, S) -> (B, D).
        loss: the triplet + pair loss.
        optimizer: a partial optimiser taking the parameters (``_partial_: true`` in Hydra).
        scheduler: an optional partial LR scheduler taking the optimiser, stepped every epoch.
        names: object names, for per-object metric keys.
        symmetries: optional per-object (n_o, 4) symmetry quaternions; adds the ``*_sym`` metrics.
        retrieval: how queries are matched (:class:`tripose.retrieval.match.RetrievalSettings`;
            the default is the paper's 1-NN).
        test_subsets: per name, a (Q,) bool mask over the test set whose figures the test also
            gives under that prefix (a real test set's ``tune`` and ``report`` crops).

    After each evaluation, ``last_metrics`` holds the metrics and ``last_eval`` the descriptors,
    objects, rotations and predictions, for callbacks (figures) and entry points.
    """

    def __init__(
        self,
        net: nn.Module,
        loss: TripletPairLoss,
        optimizer: Callable[..., torch.optim.Optimizer],
        scheduler: Callable[..., torch.optim.lr_scheduler.LRScheduler] | None = None,
        names: Sequence[str] = (),
        symmetries: Sequence[torch.Tensor] | None = None,
        retrieval: RetrievalSettings = RetrievalSettings(),
        test_subsets: Mapping[str, torch.Tensor] | None = None,
    ) -> None:
        super().__init__()
        # Not logged here: the run logs its whole config with the final test figures at the end
        # (tripose.lit.callbacks.log_run_hparams), one HParams session per run.
        self.save_hyperparameters(ignore=["net", "loss", "optimizer", "scheduler", "symmetries", "retrieval", "test_subsets"],
                                  logger=False)
        self.symmetries, self.retrieval = symmetries, retrieval
        self.test_subsets = dict(test_subsets or {})
        self.last_eval: dict[str, torch.Tensor] = {}
        self.net, self.loss_fn, self.optimizer_factory, self.scheduler_factory = net, loss, optimizer, scheduler
        self.names = list(names)
        self._eval: dict[int, list[dict[str, torch.Tensor]]] = {}
        self.last_metrics: dict[str, float] = {}

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)

    def training_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> torch.Tensor:
        f = self.net(batch["x"]).float()  # distances in fp32 even under bf16 autocast
        fa, fp, fk = f.chunk(3)
        out = self.loss_fn(fa, fp, fk, batch["q_anchor"], batch["q_pusher"], batch["obj_anchor"], batch["obj_pusher"])
        b = len(fa)
        self.log("train/loss", out["loss"], prog_bar=True, batch_size=b)
        for k in ("triplet", "pair", "d_ij", "d_ik", "active"):
            self.log(f"train/{k}", out[k], batch_size=b)
        return out["loss"]

    def configure_optimizers(self):
        opt = self.optimizer_factory(self.parameters())
        if self.scheduler_factory is None:
            return opt
        return {"optimizer": opt, "lr_scheduler": {"scheduler": self.scheduler_factory(opt), "interval": "epoch"}}

    # --- evaluation: loader 0 = templates, loader 1 = queries --------------------------------
    def _eval_step(self, batch: dict[str, torch.Tensor], dataloader_idx: int) -> None:
        out = {"f": self.net(batch["x"]).float().cpu(), "obj": batch["obj"].cpu(), "q": batch["q"].cpu()}
        # The colour and masks only where the test's verification needs them (memory).
        keys = ("index", "aspect", "rgb", "mask") if self.retrieval.verify is not None else ("index", "aspect")
        for k in keys:
            if k in batch:
                out[k] = batch[k].cpu()
        self._eval.setdefault(dataloader_idx, []).append(out)

    def validation_step(self, batch: dict[str, torch.Tensor], batch_idx: int, dataloader_idx: int = 0) -> None:
        self._eval_step(batch, dataloader_idx)

    def test_step(self, batch: dict[str, torch.Tensor], batch_idx: int, dataloader_idx: int = 0) -> None:
        self._eval_step(batch, dataloader_idx)

    def _eval_end(self, prefix: str) -> None:
        cat = {i: {k: torch.cat([b[k] for b in bs]) for k in bs[0]} for i, bs in self._eval.items()}
        self._eval = {}
        if 0 not in cat or 1 not in cat:
            return
        db, qs = cat[0], cat[1]
        qs = self._gather_queries(qs)  # every rank evaluates the whole set: the same figures everywhere
        # The box-shape gate, like the in-plane variants, is for test queries: validation picks the
        # epoch on what the descriptors alone match.
        aspect = (qs["aspect"], db["aspect"]) if prefix == "test" and "aspect" in qs and "aspect" in db else None
        settings, edges = self.retrieval, {}
        if prefix == "test":  # the gradient verification, like the gate, is for test queries
            edges = edge_inputs(edge_templates(db.get("rgb"), db.get("mask"), settings), qs.get("rgb"))
        elif settings.verify is not None:  # validation matches the descriptors alone
            settings = replace(settings, verify=None)
        subsets = self.test_subsets if prefix == "test" else None
        ev = evaluate_descriptors(db["f"], db["obj"], db["q"], qs["f"], qs["obj"], qs["q"], settings,
                                  self.names or None, prefix, self.symmetries, aspect=aspect, subsets=subsets, **edges)
        m, res = ev.metrics, ev.matches
        self.last_metrics = m
        self.last_eval = {"prefix": prefix, "db": db, "queries": qs, "pred_obj": res.obj, "pred_q": res.q,
                          "distance": res.distance, "template": res.best}
        main = {k: v for k, v in m.items() if k.count("/") == 1 and not k.endswith("/n")}
        # Every rank holds the same gathered figures, so there is nothing left to reduce.
        self.log_dict(main, prog_bar=False, add_dataloader_idx=False, sync_dist=False)
        if prefix == "val" and not self.trainer.sanity_checking:
            keys = ("classification", "acc_10", "acc_20", "acc_40", "mean_angle_err")
            log.info(f"epoch {self.current_epoch}: " + "  ".join(f"{k}={m[f'val/{k}']:.3f}" for k in keys if f"val/{k}" in m))

    def _gather_queries(self, qs: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """Under several processes, every rank's query shard in set order (by ``index``), so
        that the figures and saved descriptors cover the whole set; in one process, ``qs``."""
        world = self.trainer.world_size if self._trainer is not None else 1
        if world == 1 or not torch.distributed.is_available() or not torch.distributed.is_initialized():
            return qs
        parts: list[dict[str, torch.Tensor] | None] = [None] * world
        torch.distributed.all_gather_object(parts, qs)
        full = {k: torch.cat([p[k] for p in parts]) for k in qs}
        order = torch.argsort(full["index"])
        return {k: v[order] for k, v in full.items()}

    def on_validation_epoch_end(self) -> None:
        self._eval_end("val")

    def on_test_epoch_end(self) -> None:
        self._eval_end("test")
