"""Config checks run before anything renders, and the resolvers the configs use."""
from __future__ import annotations

import math
import os

from omegaconf import DictConfig, OmegaConf

from tripose.data.crop import check_crop
from tripose.data.patches import RGB_NORMS, check_channels
from tripose.models.descriptor import conv_out_side


class ConfigError(ValueError):
    """A config value is invalid; the message names the key."""


def _in_channels(channels) -> int:
    return check_channels(list(channels))


OmegaConf.register_new_resolver("tripose.in_channels", _in_channels, replace=True)


def cpu_has_bf16() -> bool:
    """Whether oneDNN runs bfloat16 on this CPU's own units (AVX-512 or AMX); elsewhere it emulates
    it, about 10x slower than fp32."""
    import torch

    return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())


def cpu_precision() -> str:
    """``trainer.precision`` for the CPU trainer: ``bf16-mixed`` where :func:`cpu_has_bf16`, else
    ``32-true``. Without the units bfloat16 is emulated: on an AVX2-only EPYC the wide network's
    step took 3.08 s in bf16 against 0.31 s in fp32."""
    return "bf16-mixed" if cpu_has_bf16() else "32-true"


OmegaConf.register_new_resolver("tripose.cpu_precision", cpu_precision, replace=True)


def _run_dir_or(resume: str | None, default: str) -> str:
    """``hydra.run.dir``: a resumed run's own folder (``resume=``, :mod:`tripose.run.resume`), else a new one."""
    return str(resume) if resume else default


def _hydra_subdir(resume: str | None) -> str:
    """``hydra.output_subdir``: a resumed run's Hydra files go beside the original ones, which
    stay the record of how the run was started (``tripose.evaluate`` reads them)."""
    return ".hydra/resumed" if resume else ".hydra"


def user_cache_dir() -> str:
    """``paths.cache_dir``'s default: the user's cache folder (``$XDG_CACHE_HOME/tripose``, else
    ``~/.cache/tripose``), so that every command finds the same renders from any working folder,
    and none writes into a read-only one."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "tripose")


# Registered on import by every entry point that composes conf/train.yaml under @hydra.main.
OmegaConf.register_new_resolver("tripose.user_cache", user_cache_dir, replace=True)
OmegaConf.register_new_resolver("tripose.run_dir_or", _run_dir_or, replace=True)
OmegaConf.register_new_resolver("tripose.hydra_subdir", _hydra_subdir, replace=True)


#: ``render_workers=auto`` starts one render process per core, up to this many: each holds its
#: own torch, pyrender and GL context (about 450 MB resident here).
MAX_AUTO_RENDER_WORKERS = 4


def render_workers(value: object) -> int:
    """The ``render_workers`` key as a process count: an integer >= 1, or ``auto`` (one per
    core this process may run on, at most :data:`MAX_AUTO_RENDER_WORKERS`; 1 on one core).

    Raises:
        ConfigError: naming the key.
    """
    if value == "auto":
        return max(1, min(MAX_AUTO_RENDER_WORKERS, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
                          else os.cpu_count() or 1))
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ConfigError(f"render_workers must be an integer >= 1 or auto, got {value!r}")
    return value


_REQUIRED = object()


def _select(cfg: DictConfig, key: str, default: object = _REQUIRED) -> object:
    value = OmegaConf.select(cfg, key, default=_REQUIRED)
    if value is _REQUIRED:
        if default is _REQUIRED:
            raise ConfigError(f"the config has no {key}")
        return default
    return value


def _integer(cfg: DictConfig, key: str, lo: int | None = None, *, null: bool = False,
             default: object = _REQUIRED) -> int | None:
    """The integer at ``key`` (``default`` where the key is absent), checked before it is compared:
    a float, a string or a bool is refused (a config made in Python is not type-checked on the
    command line, and ``"2" < 1`` is a TypeError that names nothing).

    Args:
        lo: the least value allowed (``{key} must be >= {lo}, got {value}``).
        null: whether None (null) passes, returned as it is.

    Raises:
        ConfigError: naming the key.
    """
    value = _select(cfg, key, default)
    if value is None and null:
        return None
    if isinstance(value, bool) or not isinstance(value, int):
        want = "an integer" + (f" >= {lo}" if lo is not None else "") + (" or null" if null else "")
        raise ConfigError(f"{key} must be {want}, got {value!r}")
    if lo is not None and value < lo:
        raise ConfigError(f"{key} must be >= {lo}, got {value}")
    return value


def _number(cfg: DictConfig, key: str, *, null: bool = False, default: object = _REQUIRED) -> float | None:
    """The number (an integer or a float, not a bool) at ``key``, for the range check that
    follows; None passes where ``null``.

    Raises:
        ConfigError: naming the key, e.g. ``patch.cube must be a number, got 'big'``.
    """
    value = _select(cfg, key, default)
    if value is None and null:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{key} must be a number{' or null' if null else ''}, got {value!r}")
    return value


#: numpy's (and so Lightning's seed_everything's) seed range; members train with seed + i.
SEED_RANGE = (0, 2**32 - 1)


def validate(cfg: DictConfig) -> None:
    """Checks the values that would otherwise fail late (after rendering) or silently; numbers
    are checked to be numbers first (:func:`_integer`, :func:`_number`), so that a config made in
    Python with a string or a float where an integer belongs fails here, naming the key.

    Raises:
        ConfigError: naming the offending key.
    """
    try:
        check_channels(list(cfg.patch.channels))
    except ValueError as e:
        raise ConfigError(str(e)) from None
    poses = cfg.get("test_poses", False)
    if not isinstance(poses, bool):
        raise ConfigError(f"test_poses must be true or false, got {poses!r}")
    if poses and not str((cfg.data.get("objects") or {}).get("_target_", "")).endswith("BopObjects"):
        raise ConfigError(f"test_poses=true scores full 6D poses on a BOP source's real test frames (data=linemod or "
                          f"data=bop), not data={cfg.data.get('name')}: set test_poses=false")
    if cfg.patch.get("rgb_norm", "patch") not in RGB_NORMS:
        raise ConfigError(f"patch.rgb_norm must be one of {list(RGB_NORMS)}, got {cfg.patch.rgb_norm!r}")
    if not 0 <= _number(cfg, "augment.inplane_deg") <= 180:
        raise ConfigError(f"augment.inplane_deg must be in [0, 180] degrees, got {cfg.augment.inplane_deg}")
    size = _integer(cfg, "patch.size")
    if conv_out_side(size) < 1:
        raise ConfigError(f"patch.size={size} is too small for the network (needs an integer >= 20)")
    if not _number(cfg, "patch.cube") > 0:
        raise ConfigError(f"patch.cube must be > 0 metres, got {cfg.patch.cube}")
    try:
        check_crop(cfg.data.get("crop", "auto"), allow_auto=True)
    except ValueError as e:
        raise ConfigError(str(e)) from None
    if not _number(cfg, "patch.box_scale", default=1.2) >= 1:
        raise ConfigError(f"patch.box_scale must be >= 1 (the window holds the box), got {cfg.patch.box_scale}")
    _integer(cfg, "patch.render_scale", lo=1)
    _integer(cfg, "model.descriptor_dim", lo=1)
    kind = cfg.loss.kind
    _number(cfg, "loss.margin")
    _number(cfg, "loss.margin_scale")
    if kind not in ("static", "dynamic"):
        raise ConfigError(f"loss.kind must be 'static' or 'dynamic', got {kind!r}")
    if kind == "dynamic" and not cfg.loss.margin > math.pi:
        raise ConfigError(f"loss.margin is the dynamic margin's different-object constant n and must be > pi, got {cfg.loss.margin}")
    if kind == "static" and not cfg.loss.margin > 0:
        raise ConfigError(f"loss.margin must be > 0, got {cfg.loss.margin}")
    if not cfg.loss.margin_scale > 0:
        raise ConfigError(f"loss.margin_scale must be > 0, got {cfg.loss.margin_scale}")
    if "num_objects" in cfg.data:
        _integer(cfg, "data.num_objects", lo=1)
    # One batch row is a whole triplet (anchor, puller, pusher: tripose.data.triplets), so a batch
    # of 1 trains; 0 does not.
    for key in ("batch_size", "steps_per_epoch", "val_per_object", "test_per_object"):
        _integer(cfg, f"data.{key}", lo=1)
    frac = _number(cfg, "data.real_train_fraction", default=0.5)
    if not 0 <= frac <= 1:
        raise ConfigError(f"data.real_train_fraction must be in [0, 1], got {frac}")
    protocol = cfg.data.get("protocol", "paper")
    if protocol not in ("paper", "bop"):
        raise ConfigError(f"data.protocol must be 'paper' (half of the real test crops train) or 'bop' "
                          f"(no test image trains), got {protocol!r}")
    if protocol == "bop" and frac > 0:
        raise ConfigError(f"data.protocol=bop trains on no test image, but data.real_train_fraction={frac}: "
                          "set it to 0, or data.protocol=paper for the paper's split")
    validate_real_protocol(cfg)
    if cfg.data.get("train_split") and cfg.data.get("train_split") == cfg.data.get("split"):
        raise ConfigError(f"data.train_split={cfg.data.train_split} is the test split itself (data.split)")
    for key in ("p_real_background", "p_real_swap"):
        p = _number(cfg, f"data.{key}", default=0.0)
        if not 0 <= p <= 1:
            raise ConfigError(f"data.{key} must be in [0, 1], got {p}")
    p_real = _number(cfg, "data.p_real", null=True, default=None)
    if p_real is not None and not 0 <= p_real <= 1:
        raise ConfigError(f"data.p_real must be in [0, 1] or null, got {p_real}")
    if not 0 <= _number(cfg, "data.p_same_object") <= 1:
        raise ConfigError(f"data.p_same_object must be in [0, 1], got {cfg.data.p_same_object}")
    validate_scenes(cfg)
    validate_views(cfg)
    v = cfg.views
    _integer(cfg, "views.db_level")
    _integer(cfg, "views.train_level")
    for key in ("inplane_step", "inplane_max", "distance"):
        _number(cfg, f"views.{key}")
    if v.db_level < 0 or v.train_level < 0:
        raise ConfigError("views.db_level and views.train_level must be >= 0")
    if not v.inplane_step > 0 or v.inplane_max < 0:
        raise ConfigError("views.inplane_step must be > 0 and views.inplane_max >= 0")
    if not v.distance > cfg.patch.cube / 2:
        raise ConfigError(f"views.distance={v.distance} must exceed half of patch.cube={cfg.patch.cube}")
    _integer(cfg, "trainer.max_epochs", lo=1, null=True)
    seed = _integer(cfg, "seed")
    if not SEED_RANGE[0] <= seed <= SEED_RANGE[1]:
        raise ConfigError(f"seed must be an integer in [{SEED_RANGE[0]}, {SEED_RANGE[1]}] (numpy's seeds), got {seed}")
    if "lr" in (cfg.get("optimizer") or {}):
        lr = _number(cfg, "optimizer.lr")
        if not lr >= 0:  # 0 freezes the weights (a test of early stopping does); below 0 climbs the loss
            raise ConfigError(f"optimizer.lr must be >= 0, got {lr}")
    if "weight_decay" in (cfg.get("optimizer") or {}) and not _number(cfg, "optimizer.weight_decay") >= 0:
        raise ConfigError(f"optimizer.weight_decay must be >= 0, got {cfg.optimizer.weight_decay}")
    render_workers(cfg.get("render_workers", 1))
    members = cfg.get("members", 1)
    if isinstance(members, bool) or not isinstance(members, int) or members < 1:
        raise ConfigError(f"members must be an integer >= 1 (networks trained, one per seed), got {members!r}")
    if members > 1 and "ddp" in str(cfg.trainer.get("strategy", "")):
        raise ConfigError(f"members={members} trains its networks one after another in one process, not under "
                          f"trainer.strategy={cfg.trainer.strategy}: train each seed as its own run and join them "
                          "with tripose-evaluate ensemble=<run>,...")
    decay = cfg.get("ema_decay")
    if decay is not None and (isinstance(decay, bool) or not isinstance(decay, (int, float)) or not 0 < decay < 1):
        raise ConfigError(f"ema_decay must be in (0, 1) or null (off), got {decay!r}")
    patience = cfg.get("early_stop_patience")
    if patience is not None and (isinstance(patience, bool) or not isinstance(patience, int) or patience < 1):
        raise ConfigError(f"early_stop_patience must be an integer >= 1 or null (off), got {patience!r}")
    if patience is not None and not (cfg.get("callbacks") or {}).get("model_checkpoint", {}).get("monitor"):
        raise ConfigError("early_stop_patience watches callbacks.model_checkpoint.monitor, which is not set")
    if cfg.get("retrieval") is not None:  # its other keys: validate_retrieval, shared with tripose.evaluate
        _integer(cfg, "retrieval.k", lo=1)
    validate_retrieval(cfg)


def has_real_frames(cfg: DictConfig) -> bool:
    """Whether ``cfg.data`` reads real posed frames (a BOP or BigBIRD source), whose crops are
    the test set."""
    target = str((cfg.data.get("objects") or {}).get("_target_", ""))
    return target.endswith(("BopObjects", "BigBirdObjects"))


def validate_real_protocol(cfg: DictConfig) -> None:
    """Checks the keys of the real test crops: ``data.real_split``, ``data.box_jitter``, and the
    box-shape gate's need of a detection box."""
    from tripose.data.box_jitter import MAX_BOX_JITTER
    from tripose.data.tune_split import REAL_SPLITS

    d = cfg.data
    how = d.get("real_split", "poses")
    if how not in REAL_SPLITS:
        raise ConfigError(f"data.real_split must be one of {list(REAL_SPLITS)} (poses: the paper's split by pose; "
                          f"frames: training crops from frames without test crops), got {how!r}")
    if how == "frames":
        if not has_real_frames(cfg):
            raise ConfigError(f"data.real_split=frames splits real frames, but data={d.get('name')} has none "
                              "(data=linemod, data=bop or data=bigbird)")
        if d.get("protocol", "paper") == "bop":
            raise ConfigError("data.real_split=frames trains on half of the test frames, which data.protocol=bop "
                              "forbids: use data.protocol=paper")
    jitter = d.get("box_jitter", 0.0)
    if isinstance(jitter, bool) or not isinstance(jitter, (int, float)) or not 0 <= jitter < MAX_BOX_JITTER:
        raise ConfigError(f"data.box_jitter must be a number in [0, {MAX_BOX_JITTER}) (the detector-like box "
                          f"error), got {jitter!r}")
    r = cfg.get("retrieval") or {}
    if has_real_frames(cfg) and r.get("aspect_tol") is not None:
        from tripose.data.crop import resolve_crop

        channels = list(cfg.patch.channels)
        if resolve_crop(str(d.get("crop", "auto")), any(c != "rgb" for c in channels)) == "centre":
            # Centre crops carry no detection box, so the gate would read the GT silhouette's:
            # an oracle no user has.
            raise ConfigError(f"retrieval.aspect_tol={r.aspect_tol} gates on the detection box's shape, but "
                              f"data.crop={d.get('crop', 'auto')} cuts real crops around the GT centre and has no "
                              "box (the gate would read the GT silhouette): use data.crop=box, or "
                              "retrieval.aspect_tol=null")


def validate_views(cfg: DictConfig) -> None:
    """Checks the view range (``views.hemisphere``, ``data.up_axis``) and ``data.units_check``."""
    from tripose.geometry.sampling import check_view_range

    up = cfg.data.get("up_axis", "z")
    try:
        check_view_range(cfg.views.get("hemisphere", "upper"), up)
    except ValueError as e:
        raise ConfigError(str(e)) from None
    if up != "z" and (cfg.get("scenes") or {}).get("per_object", 0):
        # The scene layouts stand every object on the table by its +z (tripose.data.scene_layout).
        raise ConfigError(f"scenes=cluttered stands objects on a table by their +z, but data.up_axis={up}: "
                          "use scenes=none, or a model file that is z-up")
    check = cfg.data.get("units_check", True)
    if not isinstance(check, bool):
        raise ConfigError(f"data.units_check must be true or false, got {check!r}")


def validate_scenes(cfg: DictConfig) -> None:
    """Checks the ``scenes`` group (rendered cluttered scene crops) against ``data.p_real``."""
    sc = cfg.get("scenes") or {}
    per_object, p = sc.get("per_object", 0), sc.get("p", 0.0)
    if not isinstance(per_object, int) or per_object < 0:
        raise ConfigError(f"scenes.per_object must be an integer >= 0, got {per_object!r}")
    if not per_object:
        return
    p_real = cfg.data.get("p_real") or 0.0
    if not 0 < p <= 1 - p_real:
        raise ConfigError(f"scenes.p (the share of anchors that are scene crops) must be in (0, 1 - data.p_real] = "
                          f"(0, {1 - p_real:g}], got {p}")


def validate_retrieval(cfg: DictConfig) -> None:
    """Checks ``retrieval`` (shared by training and ``tripose.evaluate``)."""
    from tripose.retrieval.index import KINDS

    r = cfg.get("retrieval")
    if r is None:
        raise ConfigError("the config has no retrieval group (retrieval.backend, kind, k, refine)")
    if r.backend not in ("auto", "faiss", "torch"):
        raise ConfigError(f"retrieval.backend must be auto, faiss or torch, got {r.backend!r}")
    if r.kind not in KINDS:
        raise ConfigError(f"retrieval.kind must be one of {list(KINDS)}, got {r.kind!r}")
    if int(r.k) < 1:
        raise ConfigError(f"retrieval.k must be >= 1, got {r.k}")
    if r.refine and int(r.k) < 2:
        raise ConfigError("retrieval.refine averages the top-k rotations and needs retrieval.k >= 2")
    if r.get("vote", False) and int(r.k) < 2:
        raise ConfigError("retrieval.vote lets the top-k vote for the object and needs retrieval.k >= 2")
    tta = list(r.get("inplane_tta") or [])
    if not all(isinstance(a, (int, float)) and not isinstance(a, bool) and -180 < a < 180 and a != 0 for a in tta):
        raise ConfigError(f"retrieval.inplane_tta must list non-zero rolls in degrees within (-180, 180), got {tta}")
    tol = r.get("aspect_tol")
    if tol is not None and (isinstance(tol, bool) or not isinstance(tol, (int, float)) or not tol > 0):
        raise ConfigError(f"retrieval.aspect_tol must be null or a positive |log(w/h)| difference (e.g. 0.26), got {tol!r}")
    verify = r.get("verify")
    if verify not in (None, "edges"):
        raise ConfigError(f"retrieval.verify must be null or edges, got {verify!r}")
    vk = r.get("verify_k", 50)
    if isinstance(vk, bool) or not isinstance(vk, int) or vk < 1:
        raise ConfigError(f"retrieval.verify_k must be an integer >= 1 (candidates re-ranked), got {vk!r}")
    rolls = list(r.get("verify_rolls") or [])
    if not all(isinstance(a, (int, float)) and not isinstance(a, bool) and -180 < a < 180 for a in rolls):
        raise ConfigError(f"retrieval.verify_rolls must list rolls in degrees within (-180, 180), got {rolls}")
    shift = r.get("verify_shift", 1)
    if isinstance(shift, bool) or not isinstance(shift, int) or not 0 <= shift <= 4:
        raise ConfigError(f"retrieval.verify_shift must be an integer 0..4 (pixels a template may move), got {shift!r}")
    pose_refine = r.get("pose_refine", "auto")
    if pose_refine not in ("auto", "colour", "depth", "none"):
        raise ConfigError(f"retrieval.pose_refine must be auto, colour, depth or none (how each pose is refined against "
                          f"the image), got {pose_refine!r}")
    if verify is not None:
        # The verification picks the object and the pose itself, rolls included: the descriptor's
        # own refinements would be overwritten or would compete with it.
        clash = [f"retrieval.{key}" for key, on in (("refine", r.refine), ("vote", r.get("vote", False)),
                                                     ("inplane_tta", bool(tta))) if on]
        if clash:
            raise ConfigError(f"retrieval.verify={verify} picks the object and pose itself; set "
                              f"{', '.join(clash)} off (refine=false, vote=false, inplane_tta=[])")
