"""Builds what a run is made of from its composed config: the datamodule, the LightningModule and
the trainer. Every entry point (train, evaluate, predict, preview, diagnose) and
``Predictor.from_run`` build through here, so a config key is mapped to code in one place."""
from __future__ import annotations

from dataclasses import replace

import lightning as L
import torch
from hydra.utils import instantiate
from lightning.pytorch.callbacks import EarlyStopping
from omegaconf import DictConfig, ListConfig

from tripose.augment.inplane import InplaneJitter
from tripose.augment.occlusion import Occlusion
from tripose.data.bop import BopObjects
from tripose.data.crop import resolve_crop
from tripose.data.datamodule import TriposeDataModule
from tripose.data.patches import InputFormat
from tripose.data.samples import EvalSpec, PatchSpec, ViewSpec
from tripose.data.scene_layout import SceneSpec
from tripose.data.triplets import SamplingSpec
from tripose.lit.callbacks import WeightEMA
from tripose.lit.module import TriposeModule
from tripose.render.lighting import LightSpec
from tripose.retrieval.match import RetrievalSettings
from tripose.run.config import ConfigError, render_workers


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
    scenes = scene_spec(cfg)
    sampling = SamplingSpec.from_mapping(d)
    if scenes is not None:  # the share of scene-crop anchors is the scenes group's own key
        sampling = replace(sampling, p_scene=float(cfg.scenes.p))
    return TriposeDataModule(
        objects=objects,
        views=ViewSpec(**cfg.views, up_axis=str(d.get("up_axis", "z"))),  # the datasets' frames are z-up
        patch=patch_spec(cfg, fmt),
        val=EvalSpec(per_object=d.val_per_object, seed=d.test_seed + 500, distance_jitter=d.distance_jitter),
        test=EvalSpec(per_object=d.test_per_object, seed=d.test_seed, distance_jitter=d.distance_jitter),
        fmt=fmt,
        background=instantiate(cfg.noise),
        inplane=InplaneJitter(cfg.augment.inplane_deg),
        color=instantiate(cfg.augment.color) if cfg.augment.get("color") else None,
        sampling=sampling,
        cache_dir=cfg.paths.cache_dir,
        seed=cfg.seed,
        render_workers=render_workers(cfg.get("render_workers", 1)),
        input_dtype=input_dtype(cfg.trainer.get("precision")),
        lighting=light_spec(cfg),
        occlusion=occlusion(cfg),
        real_train_source=real_train,
        scenes=scenes,
    )


def scene_spec(cfg: DictConfig) -> SceneSpec | None:
    """The ``scenes`` group as a :class:`SceneSpec` (None when it renders none); errors name the key."""
    sc = cfg.get("scenes")
    if sc is None or not sc.get("per_object"):
        return None
    kw = {k: (tuple(v) if k in ("neighbours", "distractors", "gap") else v) for k, v in sc.items() if k not in ("lights", "p")}
    try:
        lights = LightSpec(**{k: (tuple(v) if isinstance(v, ListConfig) else v) for k, v in sc.get("lights", {}).items()})
        return SceneSpec(**kw, lights=lights)
    except (TypeError, ValueError) as e:
        raise ConfigError(f"scenes: {e}") from None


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


def build_module(cfg: DictConfig, dm: TriposeDataModule) -> TriposeModule:
    """The LightningModule of ``cfg.model``, ``cfg.loss``, ``cfg.optimizer``, ``cfg.scheduler`` and
    ``cfg.retrieval``, for the objects of ``dm``."""
    return TriposeModule(
        net=instantiate(cfg.model), loss=instantiate(cfg.loss), optimizer=instantiate(cfg.optimizer),
        scheduler=instantiate(cfg.scheduler) if cfg.get("scheduler") else None,
        names=dm.names, symmetries=dm.symmetries, retrieval=retrieval_settings(cfg), test_subsets=dm.test_subsets,
    )


def retrieval_settings(cfg: DictConfig) -> RetrievalSettings:
    """The ``retrieval`` group as :class:`~tripose.retrieval.match.RetrievalSettings`."""
    r = cfg.retrieval
    tol = r.get("aspect_tol")
    return RetrievalSettings(backend=str(r.backend), kind=str(r.kind), k=int(r.k), refine=bool(r.refine),
                             vote=bool(r.get("vote", False)), inplane_tta=tuple(float(a) for a in r.get("inplane_tta") or ()),
                             aspect_tol=None if tol is None else float(tol), verify=r.get("verify"),
                             verify_k=int(r.get("verify_k", 50)), verify_shift=int(r.get("verify_shift", 1)),
                             verify_rolls=tuple(float(a) for a in r.get("verify_rolls", (-10, -5, 5, 10)) or ()))


def build_trainer(cfg: DictConfig) -> L.Trainer:
    """The Lightning trainer of ``cfg.trainer`` with ``cfg.callbacks`` and ``cfg.logger``."""
    callbacks = [instantiate(c) for c in cfg.callbacks.values()]
    decay = cfg.get("ema_decay")
    if decay is not None:
        # Validation, the checkpoints (state_dict) and so the test all see the averaged weights;
        # the raw ones travel in the checkpoint too, for resume=.
        callbacks.append(WeightEMA(decay=float(decay)))
    patience = cfg.get("early_stop_patience")
    if patience is not None:
        # The metric the best checkpoint is kept by, in its direction: a stopped run tests the
        # best of the epochs it ran, the checkpoint a longer run had kept up to that epoch.
        ckpt = cfg.callbacks.model_checkpoint
        callbacks.append(EarlyStopping(monitor=ckpt.monitor, mode=ckpt.get("mode", "min"), patience=int(patience),
                                       check_on_train_epoch_end=False))
    # The datamodule shards the evaluation queries per rank itself (and every rank needs all the
    # templates), so Lightning must not put DistributedSamplers in front of its loaders.
    return instantiate(cfg.trainer, callbacks=callbacks, logger=instantiate(cfg.logger), use_distributed_sampler=False)
