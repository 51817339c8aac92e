"""Time to accuracy: epochs and wall time until validation classification reaches 0.98, dynamic vs
static margin (issue 5's target: dynamic in at most 1/3 of the epochs static needs).

Both runs are the ``test_b`` preset at 32-D on the toy objects, with the same learning-rate
schedule: cosine over ``horizon`` epochs whatever the run's own length, so that a run's first
epochs do not depend on how long it may go on. Each stops as soon as it reaches the level
(Lightning's ``EarlyStopping`` with ``stopping_threshold``). The dynamic margin runs first, for up
to ``horizon`` epochs; the static margin then runs for at most three times dynamic's count. If it
has not reached the level by then, the ratio is below 1/3, which is what the target asks;
``--static-epochs`` lets it run on to measure its own count (about 36 epochs here, 8 minutes).

``python -m bench.time_to_accuracy [--horizon 40] [--seed 0] [--static-epochs N] [--out DIR] [--plot PNG]``;
``python -m bench.time_to_accuracy --plot PNG --runs LABEL=RUN_DIR ...`` draws finished runs.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

from tripose.analysis.plots import curves, save_png
from tripose.analysis.sweeps import read_history

ROOT = Path(__file__).resolve().parents[1]


def first_epoch_at(history: list[tuple[int, float]], level: float) -> int | None:
    """The first (1-based) epoch whose value reaches ``level``; None if none did."""
    return next((e for e, v in history if v >= level), None)


def train_until(loss: str, max_epochs: int, horizon: int, seed: int, run_dir: Path, level: float) -> dict:
    """One ``tripose.train`` run that stops at ``level``; its epochs, time and best value."""
    stop = "+callbacks.stop_at_level."
    cmd = [
        sys.executable, "-m", "tripose.train", "+experiment=test_b", f"loss={loss}", "model.descriptor_dim=32",
        f"seed={seed}", f"trainer.max_epochs={max_epochs}", f"scheduler.T_max={horizon}", "test_best=false",
        "trainer.enable_progress_bar=false", f"paths.cache_dir={ROOT / '.cache' / 'tripose'}", f"hydra.run.dir={run_dir}",
        # The level is read off validation; a token test set (10 views per object, not 100) spares
        # each run rendering and testing what this bench never reads.
        "data.test_per_object=10",
        f"{stop}_target_=lightning.pytorch.callbacks.EarlyStopping", f"{stop}monitor=val/classification",
        f"{stop}mode=max", f"{stop}stopping_threshold={level}", f"{stop}patience={max_epochs + 1}",
    ]
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"time-to-accuracy run failed ({' '.join(cmd[2:6])}):\n{done.stderr[-3000:]}")
    h = read_history(run_dir)["val/classification"]
    e = first_epoch_at(h, level)
    fit = json.loads((run_dir / "metrics.json").read_text()).get("time/fit_s", float("nan"))
    return {"config": f"loss={loss}", "seed": seed, "epochs_to_level": e,
            "seconds_to_level": fit if e is not None else None,  # the run stopped at the level
            "best_val_classification": max(v for _, v in h) if h else float("nan"),
            "epochs_run": len(h), "max_epochs": max_epochs, "run_dir": str(run_dir)}


def plot(runs: dict[str, Path], path: Path, level: float = 0.98) -> Path:
    """Validation classification per epoch of each run (label -> run folder), with the level."""
    fig = curves({label: read_history(d)["val/classification"] for label, d in runs.items()},
                 "val classification", f"toy objects, 32-D: epochs to {level}")
    fig.axes[0].axhline(level, color="grey", ls="--", lw=1)
    return save_png(fig, path)


def main(horizon: int = 40, level: float = 0.98, seed: int = 0, static_epochs: int | None = None,
         out: Path | None = None) -> list[dict]:
    out = Path(tempfile.mkdtemp(prefix="tta-")) if out is None else out
    dyn = train_until("dynamic", horizon, horizon, seed, out / "dynamic", level)
    cap = static_epochs or (3 * dyn["epochs_to_level"] if dyn["epochs_to_level"] else horizon)
    return [dyn, train_until("static", min(cap, horizon), horizon, seed, out / "static", level)]


def verdict(rows: list[dict], level: float = 0.98) -> tuple[str, bool | None]:
    """A sentence on the target and whether it is met (None: the dynamic margin never got there)."""
    by = {r["config"].split("=")[1]: r for r in rows}
    d, s = by["dynamic"], by["static"]
    e_d, e_s = d["epochs_to_level"], s["epochs_to_level"]
    if e_d is None:
        return (f"The dynamic margin did not reach {level} within {d['epochs_run']} epochs (best "
                f"{d['best_val_classification']:.3f}): no ratio.", None)
    if e_s is not None:
        return f"Dynamic margin reached {level} in {e_d} epochs, static in {e_s}: ratio {e_d / e_s:.2f}.", e_d <= e_s / 3
    bound = e_d / (s["epochs_run"] + 1)  # static needs more epochs than it ran
    return (f"Dynamic margin reached {level} in {e_d} epochs; static had not after {s['epochs_run']} (best "
            f"{s['best_val_classification']:.3f}), so it needs at least {s['epochs_run'] + 1} and the ratio is at most "
            f"{e_d}/{s['epochs_run'] + 1} = {bound:.2f}.", bound <= 1 / 3)


def report(rows: list[dict], level: float = 0.98) -> str:
    lines = [f"| configuration | seed | epochs to val classification {level} | wall time (s) | best val classification | epochs run (of at most) |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        e = "not reached" if r["epochs_to_level"] is None else str(r["epochs_to_level"])
        s = "–" if r["seconds_to_level"] is None else f"{r['seconds_to_level']:.0f}"
        lines.append(f"| {r['config']} | {r['seed']} | {e} | {s} | {r['best_val_classification']:.3f} | "
                     f"{r['epochs_run']} ({r['max_epochs']}) |")
    return "\n".join(lines)


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--horizon", type=int, default=40, help="epochs of the cosine schedule, and dynamic's limit")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--static-epochs", type=int, help="let the static margin run this long (default 3x dynamic's epochs)")
    ap.add_argument("--out", type=Path, help="keep the runs here (default: a temporary folder)")
    ap.add_argument("--plot", type=Path, help="draw the runs' curves into this PNG")
    ap.add_argument("--runs", nargs="*", default=[], metavar="LABEL=DIR",
                    help="with --plot: draw these finished runs instead of training")
    a = ap.parse_args()
    if a.runs:
        print(plot({k: Path(v) for k, v in (r.split("=", 1) for r in a.runs)}, a.plot or Path("time_to_accuracy.png")))
        sys.exit(0)
    rows = main(a.horizon, seed=a.seed, static_epochs=a.static_epochs, out=a.out)
    print(report(rows))
    print(verdict(rows)[0])
    if a.plot:
        print(plot({f"{r['config']} seed {r['seed']}": Path(r["run_dir"]) for r in rows}, a.plot))
