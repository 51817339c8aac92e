"""Export entry point: a trained run as one model file to ship.

``tripose-export run_dir=<run> out=<file.tripose> [ckpt=best|last|<file>] [ensemble=<run>,...]
[overrides...]``

The run is loaded as ``tripose-predict run_dir=...`` loads it (its config with the overrides on
top, its templates prepared: cached renders), and everything the Predictor needs is written into
``out`` (:meth:`tripose.predictor.Predictor.save`, :mod:`tripose.data.model_file`): the networks, the
embedded templates, the verification's features, the objects' names, symmetries, meshes and
refinement models, and the retrieval settings. ``tripose-predict model=<file>`` and
``Predictor.load(<file>)`` then answer as the run does, without the run folder, the training
data or a renderer.
"""
from __future__ import annotations

import logging
import sys
import time
from pathlib import Path

from tripose.run.folders import parse_members, parse_run_args, run_cli

log = logging.getLogger(__name__)

#: Keys of this command (everything else is a config override).
OWN_KEYS = ("run_dir", "out", "ckpt", "ensemble")

USAGE = """usage: tripose-export run_dir=<run> out=<file.tripose> [ckpt=best|last|<file>] [ensemble=<run>,...] [overrides...]
       (or python -m tripose.export ...)

Writes the trained run as one model file: networks, templates, object meshes and settings.
Then: tripose-predict model=<file> image=... and Predictor.load(<file>) need neither the run
folder nor the training data nor pyrender.
Example: python -m tripose.export run_dir=outputs/demo/runs/<time> out=demo.tripose"""


def main(argv: list[str] | None = None) -> Path:
    from tripose.data.model_file import FORMAT
    from tripose.predictor import Predictor

    own, overrides = parse_run_args(sys.argv[1:] if argv is None else argv, OWN_KEYS, "tripose.export", USAGE)
    if not own.get("out"):
        raise SystemExit(f"tripose.export: out=<model file> is required (e.g. out=model.tripose)\n{USAGE}")
    out = Path(own["out"])
    if out.is_dir():
        raise SystemExit(f"tripose.export: out={out} is a folder: give the model file's name (e.g. out={out / 'model.tripose'})")
    t0 = time.perf_counter()
    p = Predictor.from_run(own["run_dir"], own.get("ckpt", "best"), overrides, ensemble=parse_members(own.get("ensemble")),
                           device="cpu")
    size = p.save(out)
    log.info(f"model file {out}: {size / 2 ** 20:.1f} MiB, {len(p.names)} objects, {len(p.db)} templates, "
             f"format {FORMAT} ({time.perf_counter() - t0:.1f} s)")
    return out


def cli(prog: str = "tripose-export") -> None:
    """The ``tripose-export`` console script; ``prog`` names it in messages."""
    run_cli(main, prog, OWN_KEYS, USAGE)


if __name__ == "__main__":
    cli("tripose.export")
