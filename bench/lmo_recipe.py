"""The LM-O presets' wall time and test figures, measured as a user gets them (issue 17).

``python -m bench.lmo_recipe [--experiment lmo_colour] [--root ../shared/data/lmo]``: clones this
checkout's committed ``HEAD`` into a temporary folder, runs ``tripose.train +experiment=<name>``
there with an empty cache (rendering included), and records the wall time, the prepare and fit
times, the machine and the test figures in ``bench/results/lmo_recipe.json`` (``lmo_colour``) or
``bench/results/lmo_recipe-<name>.json``; ``make bench`` shows every recorded preset. About an
hour on 2 cores, so it is not part of ``make bench``. ``--record <run_dir> --wall <s> [--commit
<rev>]`` records a run made the same way by hand instead.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench.machine import cpu_and_cores

ROOT = Path(__file__).resolve().parents[1]
RESULT = ROOT / "bench" / "results" / "lmo_recipe.json"
#: The baseline of issue 17: the README's recipe from a fresh clone, before the preset existed.
BASELINE = {"wall_s": 54 * 60, "prepare_s": 294, "fit_s": 2934}
#: The preset the issue's 30-minute target names (its result keeps the original file name).
DEFAULT = "lmo_colour"
KEYS = ("test/classification", "test/acc_10", "test/acc_20", "test/acc_40", "test/acc_20_all", "test/mean_angle_err")


def result_path(experiment: str) -> Path:
    """Where ``experiment``'s run is recorded."""
    return RESULT if experiment == DEFAULT else RESULT.with_name(f"lmo_recipe-{experiment}.json")


def record(run_dir: Path, wall_s: float, commit: str, note: str = "", experiment: str = DEFAULT) -> dict:
    """The run's figures and times, and this machine's CPU (record where the run ran), written to
    :func:`result_path` (atomically)."""
    m = json.loads((run_dir / "metrics.json").read_text())
    # A members=K run trains its other networks after the first: their time is fit time too.
    fit = m["time/fit_s"] + m.get("time/members_s", 0.0)
    out = {"experiment": experiment, "commit": commit, "machine": cpu_and_cores(), "wall_s": wall_s,
           "prepare_s": m["time/prepare_s"], "fit_s": fit, "epochs": m["train/epochs"],
           "networks": m.get("eval/networks", 1.0), "note": note, **{k: m[k] for k in KEYS}}
    path = result_path(experiment)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(out, indent=2))
    tmp.replace(path)
    return out


def _row(r: dict) -> str:
    name = r.get("experiment", DEFAULT)
    return (f"| `+experiment={name}` ({_schedule(r)}), {r['commit']}, {r.get('machine', 'machine not recorded')} | "
            f"{r['wall_s'] / 60:.1f} min | {r['prepare_s']:.0f} s | {r['fit_s']:,.0f} s | "
            f"{r['test/classification']:.3f} | {r['test/acc_20']:.3f} | {r['test/acc_20_all']:.3f} | {r['test/acc_40']:.3f} | "
            f"{r['test/mean_angle_err']:.1f} |")


def report(*runs: dict) -> str:
    """The markdown section ``make bench`` writes: the baseline, then each recorded preset with
    its verdict against the 30 minutes and its note."""
    verdicts = [f"`{r.get('experiment', DEFAULT)}` {'**met**' if r['wall_s'] / 60 <= 30 else '**NOT met**'} "
                f"({r['wall_s'] / 60:.1f} min)" for r in runs]
    return "\n".join([
        "## LM-O presets: time to their test figures",
        "`python -m bench.lmo_recipe [--experiment <preset>]` (a fresh clone, an empty cache, nothing else running): "
        "`tripose.train +experiment=<preset> data.root=../shared/data/lmo`, rendering included. "
        f"Target: <= 30 minutes with the same test figures: {'; '.join(verdicts)}.", "",
        "| run | wall time | prepare | fit | classification | acc_20 | acc_20_all | acc_40 | mean err |",
        "|---|---|---|---|---|---|---|---|---|",
        f"| baseline (issue 17: the README recipe, 150 epochs) | {BASELINE['wall_s'] / 60:.0f} min | {BASELINE['prepare_s']} s | "
        f"{BASELINE['fit_s']:,} s | - | - | - | - | - |",
    ] + [_row(r) for r in runs] + [f"\n`{r.get('experiment', DEFAULT)}`: {r['note']}" for r in runs if r.get("note")])


def _schedule(r: dict) -> str:
    """``150 epochs``, or ``2 networks x 80 epochs`` for a ``members=K`` run."""
    n = int(r.get("networks", 1))
    return f"{r['epochs']:.0f} epochs" if n == 1 else f"{n} networks x {r['epochs']:.0f} epochs"


def section() -> str:
    """The section from the recorded runs (the issue's preset first), or how to record one."""
    paths = ([RESULT] if RESULT.is_file() else []) + sorted(RESULT.parent.glob("lmo_recipe-*.json"))
    if paths:
        return report(*(json.loads(p.read_text()) for p in paths))
    return ("## LM-O presets: time to their test figures\n\nNot recorded yet: `python -m bench.lmo_recipe` "
            "(about an hour on 2 cores) records it.")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--experiment", default=DEFAULT, help="the preset (tripose/conf/experiment/<name>.yaml)")
    ap.add_argument("--root", default=str(ROOT.parent / "shared" / "data" / "lmo"), help="the LM-O BOP root")
    ap.add_argument("--record", type=Path, help="record this run folder instead of running the recipe")
    ap.add_argument("--wall", type=float, help="with --record: the run's wall time in seconds")
    ap.add_argument("--commit", help="with --record: the commit the run was made from (default: HEAD)")
    ap.add_argument("--note", default="", help="with --record: what else the reader should know of the run")
    args = ap.parse_args()
    commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                            check=True).stdout.strip()
    if args.record:
        if args.wall is None:
            raise SystemExit("bench.lmo_recipe: --record needs --wall <seconds>")
        print(report(record(args.record, args.wall, args.commit or commit, args.note, args.experiment)))
        return
    with tempfile.TemporaryDirectory() as tmp:
        clone = Path(tmp) / "tripose"
        subprocess.run(["git", "clone", "-q", str(ROOT), str(clone)], check=True)
        run_dir = Path(tmp) / "run"
        t0 = time.perf_counter()
        # The clone's ../shared/data is not the checkout's: the scene grounds and backgrounds
        # are read beside the dataset root.
        root = Path(args.root).resolve()
        subprocess.run([sys.executable, "-m", "tripose.train", f"+experiment={args.experiment}", f"data.root={root}",
                        f"paths.data_dir={root.parent}", f"paths.cache_dir={Path(tmp) / 'cache'}",
                        f"hydra.run.dir={run_dir}"], cwd=clone, check=True)
        print(report(record(run_dir, time.perf_counter() - t0, commit, experiment=args.experiment)))


if __name__ == "__main__":
    main()
