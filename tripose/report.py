"""Report of a sweep: ``python -m tripose.report <multirun dir> [out=<dir>]``.

Finds every job of a Hydra multirun (a folder with ``metrics.json`` and ``.hydra/overrides.yaml``),
and writes into ``out`` (default: the multirun folder) ``report.md`` with the paper's table
(classification and 10/20/40-degree accuracies per configuration), ``classification.png`` and
``mean_angle_err.png`` (one line per configuration and validation epoch, from TensorBoard's
event files), and for 3-D descriptors one scatter of the test descriptors per configuration
(static vs dynamic margin side by side, the paper's figure).
"""
from __future__ import annotations

import sys
from pathlib import Path

from tripose.analysis.sweeps import build

USAGE = """usage: tripose-report <multirun dir> [out=<dir>]   (or python -m tripose.report ...)

One table and report.md (with plots) over the jobs of a Hydra multirun sweep (default out: the sweep folder).
Example: tripose-report outputs/train/multiruns/<time>"""


def main(argv: list[str] | None = None) -> Path:
    args = sys.argv[1:] if argv is None else argv
    if any(a in ("-h", "--help") for a in args):
        print(USAGE)
        raise SystemExit(0)
    pos = [a for a in args if "=" not in a]
    kw = dict(a.split("=", 1) for a in args if "=" in a)
    unknown = set(kw) - {"out"}
    if len(pos) != 1 or unknown:
        raise SystemExit(USAGE + (f"\n(unknown keys: {sorted(unknown)})" if unknown else ""))
    return build(Path(pos[0]), Path(kw["out"]) if "out" in kw else None)


def cli() -> None:
    """The ``tripose-report`` console script."""
    main()


if __name__ == "__main__":
    cli()
