"""Training entry point: ``python -m tripose.train [+experiment=NAME] [overrides]``."""
from __future__ import annotations

import logging
import math
import time
from pathlib import Path

import hydra
import lightning as L
import numpy as np
import torch
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from tripose.augment.inplane import InplaneJitter
from tripose.augment.occlusion import Occlusion
from tripose.config import ConfigError, validate
from tripose.data.bop import BopObjects
from tripose.data.crop import resolve_crop
from tripose.data.datamodule import TriposeDataModule
from tripose.data.patches import InputFormat
from tripose.data.sets import EvalSpec, PatchSpec, ViewSpec
from tripose.io import atomic_path, write_json_atomic
from tripose.lit.callbacks import log_run_hparams
from tripose.lit.module import TriposeModule
from tripose.render.lighting import LightSpec
from tripose.resume import resume_config
from tripose.run_dir import RunDirError
from tripose.runtime import keep_freed_memory

log = logging.getLogger(__name__)


def build_datamodule(cfg: DictConfig) -> TriposeDataModule:
    """The datamodule described by ``cfg.data``, ``cfg.views``, ``cfg.patch`` and ``cfg.noise``."""
    d = cfg.data
    fmt = InputFormat(tuple(cfg.patch.channels), cfg.patch.rgb_norm, cfg.patch.cube)
    objects = instantiate(d.objects)
    real_train = None
    if d.get("train_split"):  # BOP's protocol: real training frames from their own split
        if not isinstance(objects, BopObjects):
            raise ConfigError(f"data.train_split needs a BOP source (data=bop or data=linemod), not data={d.name}")
        real_train = instantiate(d.objects, split=d.train_split, obj_ids=list(objects.obj_ids), scenes=None,
                                 targets=None, min_visib=d.get("train_min_visib", d.min_visib))
    return TriposeDataModule(
        objects=objects,
        views=ViewSpec(**cfg.views),
        patch=patch_spec(cfg, fmt),
        val=EvalSpec(per_object=d.val_per_object, seed=d.test_seed + 500, distance_jitter=d.distance_jitter),
        test=EvalSpec(per_object=d.test_per_object, seed=d.test_seed, distance_jitter=d.distance_jitter),
        fmt=fmt,
        background=instantiate(cfg.noise),
        inplane=InplaneJitter(cfg.augment.inplane_deg),
        color=instantiate(cfg.augment.color) if cfg.augment.get("color") else None,
        batch_size=d.batch_size,
        steps_per_epoch=d.steps_per_epoch,
        p_same_object=d.p_same_object,
        near_k=d.near_k,
        p_near=d.p_near,
        cache_dir=cfg.paths.cache_dir,
        seed=cfg.seed,
        real_train_fraction=d.get("real_train_fraction", 0.5),
        p_real=d.get("p_real"),
        p_real_background=d.get("p_real_background", 0.0),
        render_workers=cfg.get("render_workers", 1),
        input_dtype=input_dtype(cfg.trainer.get("precision")),
        lighting=light_spec(cfg),
        occlusion=occlusion(cfg),
        real_train_source=real_train,
    )


def occlusion(cfg: DictConfig) -> Occlusion | None:
    """``augment.occlusion`` when its ``p`` is above 0, else None."""
    occ = cfg.augment.get("occlusion")
    return instantiate(occ) if occ is not None and occ.get("p", 0) > 0 else None


def light_spec(cfg: DictConfig) -> LightSpec | None:
    """The ``lighting`` group as a :class:`LightSpec` (None when no set is lit); errors name the key."""
    lg = cfg.get("lighting")
    if lg is None or not lg.get("sets"):
        return None
    kw = {k: (tuple(v) if k in ("sets", "intensity", "ambient", "metallic", "roughness") else v) for k, v in lg.items()}
    try:
        return LightSpec(**kw)
    except TypeError as e:
        raise ConfigError(f"lighting: {e}") from None


def patch_spec(cfg: DictConfig, fmt: InputFormat) -> PatchSpec:
    """The patch geometry of ``cfg.patch`` with the crop mode of ``data.crop`` (``auto``: box
    crops for colour-only channel sets, :func:`tripose.data.crop.resolve_crop`)."""
    p = cfg.patch
    return PatchSpec(size=p.size, cube=p.cube, render_scale=p.render_scale,
                     crop=resolve_crop(str(cfg.data.get("crop", "auto")), fmt.needs_depth),
                     box_scale=float(p.get("box_scale", 1.2)))


def input_dtype(precision) -> torch.dtype:
    """The training batches' dtype for ``trainer.precision``: bfloat16 for the bf16 modes (the
    network would cast its input to it anyway), else float32."""
    return torch.bfloat16 if str(precision).startswith("bf16") else torch.float32


def write_descriptors(path: Path, ev: dict, names: list[str]) -> None:
    """The test queries' descriptors, objects, rotations and predictions (``tripose.report``
    draws the paper's 3-D descriptor scatter from them); written atomically."""
    qs = ev["queries"]
    with atomic_path(path, ".npz") as tmp:
        np.savez(tmp, f=qs["f"].numpy(), obj=qs["obj"].numpy(), q=qs["q"].numpy(), pred_obj=ev["pred_obj"].numpy(),
                 names=np.asarray(names, dtype=str))


def format_table(metrics: dict[str, float], names: list[str], prefix: str = "test") -> str:
    """Per-object and overall classification / angular accuracy table."""
    cols = ["classification", "acc_10", "acc_20", "acc_40", "mean_angle_err", "n"]
    if f"{prefix}/acc_20_sym" in metrics:  # symmetric objects: errors up to their symmetries too
        cols[-1:-1] = ["acc_20_sym", "mean_angle_err_sym"]
    head = f"{'object':<12}" + "".join(f"{c:>20}" for c in cols)
    rows = [head, "-" * len(head)]
    for label, p in [(n, f"{prefix}/obj_{n}") for n in names] + [("all", prefix)]:
        vals = []
        for c in cols:
            v = metrics.get(f"{p}/{c}", math.nan)
            vals.append(f"{int(v):>20d}" if c == "n" and not math.isnan(v) else f"{v:>20.3f}")
        rows.append(f"{label:<12}" + "".join(vals))
    return "\n".join(rows)


def _command_line() -> tuple[list[str], dict[str, str] | None]:
    """This invocation's overrides and config-group choices, under ``@hydra.main`` (else none)."""
    from hydra.core.hydra_config import HydraConfig

    if not HydraConfig.initialized():
        return [], None
    hc = HydraConfig.get()
    return list(hc.overrides.task), dict(hc.runtime.choices)


def run(cfg: DictConfig) -> dict[str, float]:
    """Trains, tests, writes ``metrics.json`` into the run directory, returns the metrics.

    With ``resume=<run_dir>``, continues that run from its ``last.ckpt`` with its saved config.
    """
    if cfg.get("resume"):
        cfg = resume_config(cfg, *_command_line())
        if Path(cfg.paths.output_dir).resolve() != Path(cfg.resume).resolve():
            raise RunDirError(f"resume={cfg.resume} continues in that folder: hydra.run.dir must not point elsewhere "
                              f"(got {cfg.paths.output_dir})")
        log.info(f"resuming {cfg.resume} from {cfg.ckpt_path}")
    validate(cfg)
    keep_freed_memory()  # steps reuse freed blocks instead of faulting in fresh pages (~30% faster)
    L.seed_everything(cfg.seed, workers=True)
    out_dir = Path(cfg.paths.output_dir)
    t0 = time.perf_counter()
    dm = build_datamodule(cfg)
    dm.setup()
    t_prep = time.perf_counter() - t0
    module = TriposeModule(
        net=instantiate(cfg.model), loss=instantiate(cfg.loss), optimizer=instantiate(cfg.optimizer),
        scheduler=instantiate(cfg.scheduler) if cfg.get("scheduler") else None,
        names=dm.names, symmetries=dm.symmetries, retrieval_backend=cfg.retrieval.backend,
        retrieval_kind=cfg.retrieval.kind, k=cfg.retrieval.k, refine=cfg.retrieval.refine,
        vote=bool(cfg.retrieval.get("vote", False)),
    )
    callbacks = [instantiate(c) for c in cfg.callbacks.values()]
    # The datamodule shards the evaluation queries per rank itself (and every rank needs all the
    # templates), so Lightning must not put DistributedSamplers in front of its loaders.
    trainer: L.Trainer = instantiate(
        cfg.trainer, callbacks=callbacks, logger=instantiate(cfg.logger), use_distributed_sampler=False
    )
    t1 = time.perf_counter()
    # weights_only: a checkpoint holds tensors and plain values; unpickling code from one is refused.
    trainer.fit(module, datamodule=dm, ckpt_path=cfg.ckpt_path, weights_only=True)
    t_fit = time.perf_counter() - t1
    best = trainer.checkpoint_callback.best_model_path if trainer.checkpoint_callback else ""
    # Tensors only from the checkpoint: hyperparameters are plain values (nn.Modules are ignored).
    trainer.test(module, datamodule=dm, ckpt_path="best" if cfg.test_best and best else None, weights_only=True)
    metrics = {k: float(v) for k, v in module.last_metrics.items()}
    metrics.update({
        "time/prepare_s": t_prep, "time/fit_s": t_fit, "train/epochs": float(trainer.current_epoch),
        "train/steps": float(trainer.global_step),
    })
    if trainer.is_global_zero:  # every rank holds the same gathered figures; one writes them
        write_json_atomic(out_dir / "metrics.json", metrics)
        log_run_hparams(trainer, OmegaConf.to_container(cfg, resolve=True), metrics)
        if module.last_eval:
            write_descriptors(out_dir / "test_descriptors.npz", module.last_eval, dm.names)
        log.info("test figures\n" + format_table(metrics, dm.names))
        log.info(f"metrics: {out_dir / 'metrics.json'}")
    return metrics


@hydra.main(version_base="1.3", config_path="conf", config_name="train")
def main(cfg: DictConfig) -> float | None:
    metrics = run(cfg)
    return metrics.get("test/acc_20_all")


def cli() -> None:
    """The ``tripose-train`` console script (and ``python -m tripose.train``)."""
    import sys

    from tripose.overrides import exit_on_bad_overrides

    exit_on_bad_overrides(sys.argv[1:], "tripose.train")  # a mistyped key: the nearest one, before Hydra starts
    main()


if __name__ == "__main__":
    cli()
