"""Time to accuracy: epochs and wall time until validation classification reaches 0.98, static
vs dynamic margin (issue 5's target: dynamic in at most 1/3 of the epochs static needs).

Runs a 2-job sweep of the ``test_b`` preset at 32-D (``loss=static,dynamic``) on the toy objects
unless ``--multirun`` points at finished test_b jobs; reads each job's per-epoch validation
classification from TensorBoard.

``python -m bench.time_to_accuracy [--multirun outputs/test_b/multiruns/<time>] [--epochs 15]``
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

from tripose.report import find_jobs, read_history

ROOT = Path(__file__).resolve().parents[1]


def first_epoch_at(history: list[tuple[int, float]], level: float) -> int | None:
    return next((e for e, v in history if v >= level), None)


def main(multirun: Path | None = None, epochs: int = 15, level: float = 0.98) -> list[dict]:
    if multirun is None:
        base = Path(tempfile.mkdtemp(prefix="tta-"))
        cmd = [sys.executable, "-m", "tripose.train", "-m", "+experiment=test_b", "model.descriptor_dim=32",
               f"trainer.max_epochs={epochs}", "trainer.enable_progress_bar=false", f"paths.cache_dir={ROOT / '.cache' / 'tripose'}",
               f"hydra.sweep.dir={base}"]
        subprocess.run(cmd, cwd=ROOT, check=True, capture_output=True)
        multirun = base
    rows = []
    for j in find_jobs(Path(multirun)):
        if "model.descriptor_dim=3" in j.overrides:
            continue
        h = read_history(j.path)["val/classification"]
        e = first_epoch_at(h, level)
        fit = j.metrics.get("time/fit_s", float("nan"))
        n_ep = max(int(j.metrics.get("train/epochs", len(h))), 1)
        rows.append({"config": j.label, "epochs_to_level": e, "seconds_to_level": None if e is None else fit * e / n_ep,
                     "best_val_classification": max(v for _, v in h) if h else float("nan"), "epochs_run": len(h)})
    return rows


def report(rows: list[dict], level: float = 0.98) -> str:
    lines = [f"| configuration | epochs to val classification {level} | wall time (s) | best val classification | epochs run |",
             "|---|---|---|---|---|"]
    for r in rows:
        e = "not reached" if r["epochs_to_level"] is None else str(r["epochs_to_level"])
        s = "–" if r["seconds_to_level"] is None else f"{r['seconds_to_level']:.0f}"
        lines.append(f"| {r['config']} | {e} | {s} | {r['best_val_classification']:.3f} | {r['epochs_run']} |")
    return "\n".join(lines)


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--multirun", type=Path)
    ap.add_argument("--epochs", type=int, default=15)
    a = ap.parse_args()
    print(report(main(a.multirun, a.epochs)))
