"""Evaluation entry point: a trained run on any data.

``python -m tripose.evaluate run_dir=<run> [ckpt=best|last|<file>] [ensemble=<run>,...] [out=<dir>] [export=bop] [overrides...]``

The run's config is composed again with the overrides on top (``data=linemod data.root=...``,
``data.real_train_fraction=0`` to test on every real crop of a new root, ``retrieval.k=5
retrieval.refine=true``), its templates and test set prepared (cached), the checkpoint's weights
loaded (``weights_only``; a run trained with ``members=K`` brings its members' best checkpoints,
and ``ensemble=`` other runs' too, their descriptors concatenated to the run's:
:class:`tripose.models.ensemble.DescriptorEnsemble`), and into ``out`` (default ``<run>/eval/<data.name>``) go:
``metrics.json`` (DESIGN.md's format), ``per_object.csv``, ``confusion.csv`` / ``confusion.png``
and ``angle_error_histogram.png``; with ``export=bop`` (a BOP source) also
``tripose_<dataset>-<split>.csv``, the BOP19 results of full 6D poses estimated from each test
instance's GT box as the detection (:class:`tripose.predictor.Predictor`).
"""
from __future__ import annotations

import sys

from tripose.run.evaluation import evaluate
from tripose.run.folders import open_run, parse_members, parse_run_args, run_cli
from tripose.run.members import run_members

__all__ = ["evaluate", "main", "cli"]

#: Keys of this command (everything else is a config override).
OWN_KEYS = ("run_dir", "ckpt", "out", "export", "detections", "device", "ensemble", "subset")
USAGE = """usage: tripose-evaluate run_dir=<run> [ckpt=best|last|<file>] [ensemble=<run>[,<run>...]] [out=<dir>]
                        [export=bop [detections=<file>]] [subset=tune|report] [overrides...]
       (or python -m tripose.evaluate ...)

A trained run's metrics on its test set or on other data; with export=bop (a BOP source) also the
BOP19 results CSV of 6D poses from each test instance's GT box (or from the boxes of a BOP
default-detection JSON, detections=<file>), scored with BOP's MSSD, MSPD, ADD(-S).
Keys: run_dir (required), ckpt (default best), ensemble (other runs, e.g. other seeds, whose best
checkpoints' descriptors join the run's), out (default <run>/eval/<data.name>), export, detections,
device (auto: a GPU if torch sees one | cpu | cuda), subset (tune | report: the table, per_object.csv
and plots of that part of the real test crops; metrics.json always has test/, tune/ and report/);
anything else is a config override of the run's config (data=..., retrieval.k=5, ...).
Example: tripose-evaluate run_dir=outputs/lmo_colour/runs/<time> export=bop
         tripose-evaluate run_dir=<run> data=linemod data.root=/data/bop/lmo data.real_train_fraction=0"""


def parse_args(argv: list[str]) -> tuple[dict[str, str], list[str]]:
    """Splits ``key=value`` arguments into this command's keys and config overrides."""
    return parse_run_args(argv, OWN_KEYS, "tripose.evaluate", USAGE)


def main(argv: list[str] | None = None) -> dict[str, float]:
    own, overrides = parse_args(sys.argv[1:] if argv is None else argv)
    ckpt, cfg, out_dir = open_run(own, overrides, "eval")
    members = [*run_members(own["run_dir"]), *parse_members(own.get("ensemble"))]
    return evaluate(cfg, ckpt, out_dir, own.get("export"), own.get("detections"), own.get("device", "auto"), members,
                    own.get("subset"))


def cli(prog: str = "tripose-evaluate") -> None:
    """The ``tripose-evaluate`` console script; ``prog`` names it in messages."""
    run_cli(main, prog, OWN_KEYS, USAGE)


if __name__ == "__main__":
    cli("tripose.evaluate")
