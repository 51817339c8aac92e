"""Training entry point: ``python -m tripose.train [+experiment=NAME] [overrides]``."""
from __future__ import annotations

import logging
import time
from pathlib import Path

import hydra
import lightning as L
from omegaconf import DictConfig, OmegaConf

from tripose.data.atomic import write_json_atomic
from tripose.data.tune_split import ROLES
from tripose.lit.callbacks import log_run_hparams
from tripose.metrics.intervals import rate_intervals
from tripose.run.builders import build_datamodule, build_module, build_trainer
from tripose.run.config import validate
from tripose.run.errors import RunFolderGuard, clear_failed, hydra_multirun, hydra_raises, one_line_errors, take_verbose_flag
from tripose.run.folders import RunDirError, find_checkpoint
from tripose.run.members import ensemble_figures, run_members, train_members
from tripose.run.outputs import format_table, summary_line, write_descriptors
from tripose.run.resume import resume_config
from tripose.run.runtime import keep_freed_memory, release_freed_memory

log = logging.getLogger(__name__)


def _command_line() -> tuple[list[str], dict[str, str] | None]:
    """This invocation's overrides and config-group choices, under ``@hydra.main`` (else none)."""
    from hydra.core.hydra_config import HydraConfig

    if not HydraConfig.initialized():
        return [], None
    hc = HydraConfig.get()
    return list(hc.overrides.task), dict(hc.runtime.choices)


def run(cfg: DictConfig) -> dict[str, float | list[float]]:
    """Trains, tests, writes ``metrics.json`` into the run directory, returns the metrics (the
    rates' 95% intervals as ``<key>_ci95: [lo, hi]``).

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
    release_freed_memory()  # the preparation's temporaries, before the steps start reusing blocks
    t_prep = time.perf_counter() - t0
    module = build_module(cfg, dm)
    trainer = build_trainer(cfg)
    t1 = time.perf_counter()
    # weights_only: a checkpoint holds tensors and plain values; unpickling code from one is refused.
    trainer.fit(module, datamodule=dm, ckpt_path=cfg.ckpt_path, weights_only=True)
    t_fit = time.perf_counter() - t1
    if trainer.is_global_zero:
        clear_failed(out_dir)  # a resumed run's training has now finished; a failure after this marks it again
    best = trainer.checkpoint_callback.best_model_path if trainer.checkpoint_callback else ""
    # Tensors only from the checkpoint: hyperparameters are plain values (nn.Modules are ignored).
    use_best = bool(cfg.test_best and best)
    trainer.test(module, datamodule=dm, ckpt_path="best" if use_best else None, weights_only=True)
    metrics = {k: float(v) for k, v in module.last_metrics.items()}
    several = int(cfg.get("members", 1)) > 1
    if several or cfg.retrieval.get("inplane_tta"):
        # The other networks, then the figures of all of them together (this one's stay as
        # single/); or this one matched with its in-plane variants, as tripose.evaluate does.
        t2 = time.perf_counter()
        members = train_members(cfg, run) if several else []
        tested = Path(best) if use_best else find_checkpoint(out_dir, "last")  # the weights just tested
        single = {f"single/{k}": v for k, v in metrics.items()} if several else {}
        metrics = {**ensemble_figures(cfg, dm, tested, members), **single}
        if several:
            metrics["time/members_s"] = time.perf_counter() - t2
    if cfg.get("test_poses") and trainer.is_global_zero:
        # Full 6D poses from the real test frames' GT boxes, refined (retrieval.pose_refine) and
        # not, scored with BOP's errors: what tripose-evaluate export=bop gives, into <run>/poses.
        from tripose.run.evaluation import evaluate

        t3 = time.perf_counter()
        tested = Path(best) if use_best else find_checkpoint(out_dir, "last")
        members = [Path(m) for m in (run_members(out_dir) if several else [])]
        poses = evaluate(cfg, tested, out_dir / "poses", export="bop", members=members)
        metrics.update({k: v for k, v in poses.items() if "/bop" in k or "/pose" in k or k.startswith("export/")})
        metrics["time/poses_s"] = time.perf_counter() - t3
    metrics.update({
        "time/prepare_s": t_prep, "time/fit_s": t_fit, "train/epochs": float(trainer.current_epoch),
        "train/steps": float(trainer.global_step),
    })
    metrics.update(rate_intervals(metrics))  # each rate's 95% interval and what it counts
    if trainer.is_global_zero:  # every rank holds the same gathered figures; one writes them
        write_json_atomic(out_dir / "metrics.json", metrics)
        log_run_hparams(trainer, OmegaConf.to_container(cfg, resolve=True), metrics)
        if module.last_eval:
            write_descriptors(out_dir / "test_descriptors.npz", module.last_eval, dm.names)
        log.info("test figures\n" + format_table(metrics, dm.names))
        for role in ROLES:  # a real test set's fixed halves: settings are chosen on tune, report is quoted
            if f"{role}/n" in metrics:
                log.info(f"{role} crops: {summary_line(metrics, role)}")
        log.info(f"metrics: {out_dir / 'metrics.json'}")
    return metrics


@hydra.main(version_base="1.3", config_path="conf", config_name="train")
def main(cfg: DictConfig) -> float | None:
    # Inside the task: Hydra prints a traceback for what the task raises, but lets an exit pass.
    # A failed new run's folder goes if it holds no checkpoint, else it is marked FAILED.
    guard = RunFolderGuard(cfg.paths.output_dir, new=not cfg.get("resume"))
    with one_line_errors("tripose.train", on_failure=guard.settle, keep_exceptions=hydra_multirun()):
        metrics = run(cfg)
    return metrics.get("test/acc_20_all")


def cli() -> None:
    """The ``tripose-train`` console script (and ``python -m tripose.train``); ``--verbose`` keeps
    tracebacks (:mod:`tripose.run.errors`)."""
    import sys

    from tripose.run.overrides import exit_on_bad_overrides, expand_home

    take_verbose_flag()
    expand_home(sys.argv)  # data.root=~/cad: the shell leaves that ~ to us
    with one_line_errors("tripose.train"):
        exit_on_bad_overrides(sys.argv[1:], "tripose.train")  # a mistyped key or a wrong type, before Hydra starts
        with hydra_raises("tripose.train"):  # what fails outside the task (an unwritable output folder) reaches one_line_errors
            main()


if __name__ == "__main__":
    cli()
