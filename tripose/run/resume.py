"""Resuming a killed training run: ``python -m tripose.train resume=<run_dir>``.

A resumed run continues in its own folder from ``checkpoints/last.ckpt`` (saved at the end of
every epoch: weights, optimiser and scheduler state, epoch and step counters, the checkpoint
callback's best score) with the config it was started with, read back from its
``.hydra/config.yaml``. Because every epoch's batches are drawn from seeds derived from
(seed, epoch, rank) (:mod:`tripose.data.streams`), the resumed epochs see exactly the batches
the uninterrupted run would have seen: the final metrics are the same. What was trained after
the last epoch-end checkpoint (at most one epoch) is trained again.

The command line may repeat the original overrides (they must then agree with the saved
config) and may change only the keys in :data:`FREE_KEYS`, which do not shape the model or its
batches; anything else is refused, naming the key.
"""
from __future__ import annotations

from pathlib import Path

import yaml
from omegaconf import DictConfig, OmegaConf, open_dict

from tripose.run.folders import RunDirError, load_saved_config
from tripose.run.overrides import override_key

#: Keys a resumed run may change. Everything else must equal what the run was started with.
FREE_KEYS = (
    "resume", "ckpt_path", "test_best", "paths", "hydra", "logger", "callbacks.figures",
    "trainer.max_epochs", "trainer.enable_progress_bar", "trainer.log_every_n_steps",
)


def _free(key: str) -> bool:
    return any(key == f or key.startswith(f + ".") for f in FREE_KEYS)


def resume_config(
    cfg: DictConfig, overrides: list[str] = (), choices: dict[str, str] | None = None
) -> DictConfig:
    """The config to resume ``cfg.resume`` with, and its ``ckpt_path`` set to the run's ``last.ckpt``.

    Args:
        cfg: the composed config of the resuming command (``resume=<run_dir>``, resolved or not).
        overrides: that command's overrides (Hydra's ``overrides.task``), checked against the run's.
        choices: that command's config-group choices (Hydra's ``runtime.choices``), checked against
            the run's for the groups the command chose.

    Raises:
        RunDirError: the run folder, its saved config or its ``last.ckpt`` is missing.
        ValueError: an override changes a key that shapes the model or its batches.
    """
    run_dir = Path(cfg.resume)
    saved_path, hydra_path = run_dir / ".hydra" / "config.yaml", run_dir / ".hydra" / "hydra.yaml"
    if not run_dir.is_dir():
        raise RunDirError(f"resume={run_dir}: no such run directory")
    if not saved_path.is_file():
        raise RunDirError(f"resume={run_dir}: {saved_path} is missing; is this a tripose.train run directory?")
    ckpt = run_dir / "checkpoints" / "last.ckpt"
    if not ckpt.is_file():
        raise RunDirError(
            f"resume={run_dir}: {ckpt} does not exist: the run stopped before its first epoch ended, so there is "
            "nothing to resume; start it again"
        )
    if cfg.get("ckpt_path"):
        raise ValueError(f"resume= and ckpt_path= are exclusive (resume uses {ckpt})")
    saved = load_saved_config(saved_path)
    problems = []
    if choices and hydra_path.is_file():
        old_choices = (yaml.safe_load(hydra_path.read_text()) or {}).get("hydra", {}).get("runtime", {}).get("choices", {})
        for o in overrides:
            k = override_key(o)
            if k in choices and not _free(k) and old_choices.get(k) != choices[k]:
                problems.append(f"{k}={choices[k]} (the run used {old_choices.get(k)})")
    for o in overrides:
        k = override_key(o)
        if _free(k) or (choices and k in choices):
            continue
        now, then = OmegaConf.select(cfg, k, default=None), OmegaConf.select(saved, k, default=None)
        if _plain(now) != _plain(then):
            problems.append(f"{k}={_plain(now)} (the run used {_plain(then)})")
    if problems:
        raise ValueError(
            f"resume={run_dir}: a resumed run keeps the config it was started with; these overrides change it: "
            + "; ".join(problems) + f". Only {', '.join(FREE_KEYS[2:])} may change."
        )
    out = saved.copy()
    with open_dict(out):
        for o in overrides:  # the free keys the command set
            k = override_key(o)
            if _free(k) and OmegaConf.select(cfg, k, default=None) is not None and not k.startswith("hydra"):
                OmegaConf.update(out, k, OmegaConf.select(cfg, k), merge=False)
        out.paths = cfg.paths  # this machine's folders, not those of the machine that started it
        out.resume = str(run_dir)
        out.ckpt_path = str(ckpt)
    return out


def _plain(v):
    return OmegaConf.to_container(v, resolve=True) if isinstance(v, DictConfig) or OmegaConf.is_list(v) else v
