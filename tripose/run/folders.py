"""A trained run directory: its config, its checkpoints, and its network rebuilt from them.

A run directory (``outputs/.../<run>``) holds ``.hydra/overrides.yaml`` (the command line that
made it), ``checkpoints/{last,epoch_NNN}.ckpt`` and ``metrics.json``. The config is composed
again from the overrides, with new ones on top (``data=linemod data.root=...`` to evaluate on
other data), rather than read back from ``.hydra/config.yaml``: keys added since the run then
get their defaults. Checkpoints are read with ``weights_only=True`` (tensors and plain values,
never pickled code); the configs are trusted input, since ``_target_`` entries name code to run.
"""
from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path

import torch
import yaml
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf, open_dict
from torch import nn

from tripose.conf import CONF_DIR
from tripose.run.overrides import check_overrides, expand_home, merge_overrides, override_key


class RunDirError(ValueError):
    """A run directory that is missing, incomplete or does not fit the config."""


def parse_run_args(argv: list[str], own_keys: Sequence[str], prog: str, usage: str = "") -> tuple[dict[str, str], list[str]]:
    """Splits the ``key=value`` arguments of a command on a trained run (``tripose.evaluate``,
    ``tripose.diagnose``) into its own keys and config overrides; ``run_dir`` is required.

    ``-h``/``--help`` prints ``usage`` and exits 0; a bad argument exits with a message naming it.
    """
    if usage and any(a in ("-h", "--help") for a in argv):
        print(usage)
        raise SystemExit(0)
    tail = f"\n{usage}" if usage else ""
    own, overrides = {}, []
    for a in argv:
        if "=" not in a:
            raise SystemExit(f"{prog}: arguments are key=value, got {a!r} (e.g. run_dir=outputs/demo){tail}")
        k, v = a.split("=", 1)
        if k in own_keys:
            own[k] = v
        else:
            overrides.append(a)
    if "run_dir" not in own:
        raise SystemExit(f"{prog}: run_dir=<trained run directory> is required{tail}")
    return own, overrides


def open_run(own: dict[str, str], overrides: list[str], subdir: str) -> tuple[Path, DictConfig, Path]:
    """The checkpoint (``ckpt=``, default best), the composed config and the output folder
    (``out=``, default ``<run>/<subdir>/<data.name>``, also set as ``paths.output_dir``) of a
    command on a trained run."""
    run_dir = Path(own["run_dir"])
    ckpt = find_checkpoint(run_dir, own.get("ckpt", "best"))
    cfg = compose_run(run_dir, overrides)
    # The output folder depends on the composed data name; nothing read later derives from it.
    out_dir = Path(own.get("out") or run_dir / subdir / str(cfg.data.name))
    with open_dict(cfg):
        cfg.paths.output_dir = str(out_dir)
    return ckpt, cfg, out_dir


def run_cli(main, prog: str, own_keys: Sequence[str], usage: str = "") -> None:
    """Runs a run command's ``main()`` as ``python -m``: a mistyped override gets the nearest key
    (the run's own overrides make its data group's keys valid), and any error exits with one line
    naming it, no traceback (``--verbose`` keeps it: :mod:`tripose.run.errors`)."""
    import logging

    from tripose.run.errors import one_line_errors, take_verbose_flag

    take_verbose_flag()  # before the arguments are split: --verbose is no key=value
    expand_home(sys.argv)  # run_dir=~/runs/x: the shell leaves that ~ to us
    if not logging.getLogger().handlers:  # what the command reports, on stdout (Hydra does this for a training)
        logging.basicConfig(level=logging.INFO, format="%(message)s", stream=sys.stdout)
    with one_line_errors(prog):
        own, overrides = parse_run_args(sys.argv[1:], own_keys, prog, usage)
        if overrides:
            check_overrides(overrides, base=read_overrides(own["run_dir"]), also=tuple(own_keys))
        main()


def read_overrides(run_dir: str | Path) -> list[str]:
    """The command-line overrides a run was started with."""
    p = Path(run_dir) / ".hydra" / "overrides.yaml"
    if not Path(run_dir).is_dir():
        raise RunDirError(f"run_dir {run_dir} does not exist")
    if not p.is_file():
        raise RunDirError(f"{run_dir} is not a tripose run directory: {p} is missing (it is written by tripose.train)")
    try:
        out = yaml.safe_load(p.read_text()) or []
    except yaml.YAMLError as e:
        raise RunDirError(f"{p} is not valid YAML: {e}") from None
    if not isinstance(out, list) or not all(isinstance(o, str) for o in out):
        raise RunDirError(f"{p} should be a list of override strings")
    return out


#: Top-level keys that describe this machine and this invocation, not the trained model: always
#: taken from the current composition, never from the run's saved config.
_LOCAL_KEYS = ("paths", "hydra", "callbacks", "logger", "task_name")


#: ``_target_`` paths that moved since a run may have saved them (the augment/ split of stop 20),
#: mapped to today's. A run's saved config keeps working after a refactor.
MOVED_TARGETS = {
    "tripose.augment.background.NoBackground": "tripose.augment.packed.NoBackground",
    "tripose.augment.background.WhiteNoise": "tripose.augment.noises.WhiteNoise",
    "tripose.augment.background.FractalNoise": "tripose.augment.noises.FractalNoise",
    "tripose.augment.background.SmoothColour": "tripose.augment.noises.SmoothColour",
    "tripose.augment.background.Shapes": "tripose.augment.shapes.Shapes",
    "tripose.augment.real.RealBackgrounds": "tripose.augment.real.RealBackgrounds.from_folder",
}


def load_saved_config(path: Path) -> DictConfig:
    """A run's saved ``.hydra/config.yaml``, with :data:`MOVED_TARGETS` brought up to date."""
    plain = OmegaConf.to_container(OmegaConf.load(path), resolve=False)  # interpolations kept as written

    def walk(node):
        if isinstance(node, dict):
            return {k: MOVED_TARGETS.get(v, v) if k == "_target_" and isinstance(v, str) else walk(v) for k, v in node.items()}
        if isinstance(node, list):
            return [walk(v) for v in node]
        return node

    return OmegaConf.create(walk(plain))


def _drop(cfg: DictConfig, keys: set[str]) -> None:
    """Removes dotted ``keys`` (and subtrees) from ``cfg`` in place, where present."""
    for k in keys:
        parent, _, leaf = k.rpartition(".")
        node = OmegaConf.select(cfg, parent) if parent else cfg
        if isinstance(node, DictConfig) and leaf in node:
            del node[leaf]


def compose_run(run_dir: str | Path, overrides: list[str] = (), output_dir: str | Path | None = None) -> DictConfig:
    """The run's training config with ``overrides`` on top, resolved, Hydra's runtime values pinned.

    The run's saved ``.hydra/config.yaml`` wins over today's defaults (a preset or a default
    may have changed since the run was trained: the network must see patches as it did then),
    except for the keys that ``overrides`` set (a group choice such as ``data=linemod`` replaces
    the saved ``data`` subtree) and this machine's ``paths``/logging keys. Keys that did not
    exist when the run was made get today's defaults, but for ``data.crop``: the run's own (its
    network learnt those patches), ``centre`` for runs from before the key.

    Args:
        run_dir: the trained run.
        overrides: extra ``key=value`` / ``group=option`` overrides.
        output_dir: value for ``paths.output_dir`` (default: the run directory).
    """
    run_dir = Path(run_dir)
    overrides = list(overrides)
    merged = merge_overrides(read_overrides(run_dir), overrides)
    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            cfg = compose(config_name="train", overrides=merged, return_hydra_config=True)
    finally:
        GlobalHydra.instance().clear()
    OmegaConf.set_struct(cfg, False)
    saved_path = run_dir / ".hydra" / "config.yaml"
    if saved_path.is_file():
        saved = load_saved_config(saved_path)
        # How the run cut its patches belongs to the network, like its patch settings, even when
        # other data replaces the saved data subtree; runs from before data.crop cut centre crops.
        crop = saved.data.get("crop", "centre") if "data" in saved else None
        _drop(saved, {override_key(o) for o in overrides} | set(_LOCAL_KEYS))
        cfg = OmegaConf.merge(cfg, saved)
        if crop is not None and "data.crop" not in {override_key(o) for o in overrides}:
            cfg.data.crop = crop
    with open_dict(cfg):
        cfg.paths.root_dir = str(Path.cwd())  # as Hydra's runtime.cwd for a training
        cfg.paths.output_dir = str(output_dir or run_dir)
        if "hydra" in cfg:
            del cfg["hydra"]
    import tripose.run.config  # noqa: F401  (registers the resolvers)

    OmegaConf.resolve(cfg)
    return cfg


def cpu_bf16(cfg: DictConfig) -> bool:
    """Whether the run trained under CPU bfloat16 autocast (``trainer.precision: bf16-mixed`` on
    the CPU): evaluation then embeds the same way, to reproduce its figures."""
    return str(cfg.trainer.get("precision", "")).startswith("bf16") and cfg.trainer.get("accelerator") == "cpu"


def find_checkpoint(run_dir: str | Path, which: str = "best") -> Path:
    """``best`` (the monitored metric's best, as the checkpoint callback recorded it), ``last``,
    or a path to a ``.ckpt`` file. A run that did not finish (its ``FAILED`` marker) warns,
    naming the reason and the checkpoint's epoch (:func:`tripose.run.errors.warn_if_failed`)."""
    from tripose.run.errors import warn_if_failed

    path = _find_checkpoint(run_dir, which)
    warn_if_failed(run_dir, path)
    return path


def _find_checkpoint(run_dir: str | Path, which: str) -> Path:
    if not Path(run_dir).is_dir():
        raise RunDirError(f"run_dir {run_dir} does not exist")
    ckpts = Path(run_dir) / "checkpoints"
    if which not in ("best", "last"):
        p = Path(which)
        if not p.is_file():
            raise RunDirError(f"checkpoint {p} does not exist")
        return p
    last = ckpts / "last.ckpt"
    if which == "best":
        epochs = sorted(ckpts.glob("epoch_*.ckpt"))
        if last.is_file():  # the callback's record names the best file (maybe under another root)
            state = _load(last).get("callbacks", {})
            for k, v in state.items():
                # The monitored callback's record (the every-epoch last.ckpt callback has no monitor).
                if k.startswith("ModelCheckpoint") and isinstance(v, dict) and v.get("monitor") and v.get("best_model_path"):
                    cand = ckpts / Path(v["best_model_path"]).name
                    if cand.is_file():
                        return cand
        if len(epochs) == 1:
            return epochs[0]
    if last.is_file():
        return last
    raise RunDirError(f"{run_dir} has no checkpoint: {ckpts} holds no last.ckpt or epoch_*.ckpt")


def _load(path: Path) -> dict:
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # truncated, not a checkpoint, or holding pickled code
        raise RunDirError(f"cannot read checkpoint {path}: {type(e).__name__}: {e}") from None


def load_network(cfg: DictConfig, ckpt: str | Path) -> nn.Module:
    """The descriptor network of ``cfg.model`` with the checkpoint's weights, in eval mode.

    Raises:
        RunDirError: the checkpoint is unreadable, or its tensors do not fit ``cfg.model``
            (another channel set or descriptor length); the message names the mismatch.
    """
    ckpt = Path(ckpt)
    state = _load(ckpt)
    weights = state.get("state_dict") if isinstance(state, dict) else None
    if not isinstance(weights, dict):
        raise RunDirError(f"{ckpt} has no state_dict: not a Lightning checkpoint of tripose")
    net_w = {k[len("net."):]: v for k, v in weights.items() if k.startswith("net.")}
    if not net_w:
        raise RunDirError(f"{ckpt} holds no descriptor network weights (no 'net.' keys)")
    net = instantiate(cfg.model)
    want = net.state_dict()
    for k, v in want.items():
        if k not in net_w:
            raise RunDirError(f"{ckpt} was saved from another model (missing {k}); check model=...")
        got, need = tuple(net_w[k].shape), tuple(v.shape)
        if got != need:
            # Name the one setting that explains the mismatch, only where it does.
            if k == next(iter(want)) and len(got) > 1 and got[:1] + got[2:] == need[:1] + need[2:]:
                hint = f"the checkpoint takes {got[1]} input planes, patch.channels={list(cfg.patch.channels)} make {need[1]}"
            elif k in list(want)[-2:] and got[1:] == need[1:]:
                hint = f"descriptor length: checkpoint {got[0]}, model.descriptor_dim={cfg.model.descriptor_dim}"
            else:
                hint = (f"another network or patch size: check model=... (the config's is "
                        f"{str(cfg.model._target_).rsplit('.', 1)[-1]}) and patch.size={cfg.patch.size}")
            raise RunDirError(f"{ckpt} does not fit the config: {k} is {got}, the model needs {need} ({hint})")
    net.load_state_dict({k: net_w[k] for k in want})
    return net.eval()


#: What makes a network's input: members of an ensemble must agree on all of it.
INPUT_KEYS = ("patch.size", "patch.cube", "patch.render_scale", "patch.channels", "patch.rgb_norm",
              "patch.box_scale", "data.crop")


def parse_members(value: str | None) -> list[Path]:
    """``ensemble=<run>[,<run>...]`` (brackets optional) -> the member run directories."""
    if not value:
        return []
    return [Path(v.strip()) for v in value.strip().strip("[]").split(",") if v.strip()]


def load_ensemble(cfg: DictConfig, ckpt: str | Path, members: Sequence[str | Path] = ()) -> nn.Module:
    """The run's network (:func:`load_network`), or with ``members`` (other trained runs, each from
    its best checkpoint) a :class:`~tripose.models.ensemble.DescriptorEnsemble` of them all, the
    run's own network first.

    Raises:
        RunDirError: a member is not a run, or cuts its patches otherwise than ``cfg`` (one of
            :data:`INPUT_KEYS` differs; the message names the member and the key).
    """
    from tripose.models.ensemble import DescriptorEnsemble

    net = load_network(cfg, ckpt)
    if not members:
        return net
    nets = [net]
    for run in members:
        other = compose_run(run)
        for key in INPUT_KEYS:
            mine, theirs = OmegaConf.select(cfg, key), OmegaConf.select(other, key)
            if mine != theirs:
                raise RunDirError(f"ensemble member {run} sees other patches than the run: {key} is {theirs} "
                                  f"there, {mine} here")
        nets.append(load_network(other, find_checkpoint(run, "best")))
    return DescriptorEnsemble(nets).eval()


def network_configs(cfg: DictConfig, members: Sequence[str | Path] = ()) -> list[dict]:
    """The ``model`` configs of the networks :func:`load_ensemble` builds, in its order (the run's
    own first), as plain dicts: what a model file needs to build them again."""
    return [OmegaConf.to_container(c.model, resolve=True) for c in (cfg, *(compose_run(r) for r in members))]
