"""A Hydra multirun's jobs and their report (what ``tripose.report`` writes): the paper's table
(classification and 10/20/40-degree accuracies per configuration), validation curves from
TensorBoard's event files, and for 3-D descriptors one scatter of the test descriptors per
configuration (static vs dynamic margin side by side, the paper's figure).
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from tripose.analysis.plots import curves, descriptor_scatter, save_png
from tripose.data.atomic import write_text_atomic

COLUMNS = (("classification", "classification"), ("acc_10", "10°"), ("acc_20", "20°"), ("acc_40", "40°"),
           ("mean_angle_err", "mean err (°)"))


@dataclass
class Job:
    """One configuration of the sweep."""

    path: Path
    overrides: list[str]
    metrics: dict[str, float]
    label: str = ""
    history: dict[str, list[tuple[int, float]]] = field(default_factory=dict)


def find_jobs(root: Path) -> list[Job]:
    """Every finished job under ``root`` (sorted by path); raises if there is none."""
    if not root.is_dir():
        raise SystemExit(f"tripose.report: {root} is not a directory")
    jobs = []
    for m in sorted(root.rglob("metrics.json")):
        d = m.parent
        if d.parent.name == "eval" or (d.parent.parent.name == "eval"):
            continue  # tripose.evaluate outputs inside a job
        ov = d / ".hydra" / "overrides.yaml"
        try:
            metrics = json.loads(m.read_text())
            overrides = yaml.safe_load(ov.read_text()) if ov.is_file() else []
        except (json.JSONDecodeError, yaml.YAMLError) as e:
            raise SystemExit(f"tripose.report: cannot read {m} or {ov}: {e}") from None
        jobs.append(Job(d, [o for o in overrides or [] if not o.startswith("+experiment")], metrics))
    if not jobs:
        raise SystemExit(f"tripose.report: no finished job (metrics.json) under {root}")
    # A configuration's label: its overrides that not every job shares.
    common = set.intersection(*(set(j.overrides) for j in jobs)) if len(jobs) > 1 else set()
    for j in jobs:
        own = [o for o in j.overrides if o not in common]
        j.label = ", ".join(own) or j.path.name
    return jobs


def read_history(run: Path, tags: tuple[str, ...] = ("val/classification", "val/mean_angle_err")) -> dict[str, list[tuple[int, float]]]:
    """Per tag, (epoch, value) of every validation, from the run's TensorBoard event files."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    out: dict[str, list[tuple[int, float]]] = {t: [] for t in tags}
    for ev_dir in sorted({p.parent for p in (run / "tensorboard").rglob("events.out.tfevents*")}):
        acc = EventAccumulator(str(ev_dir), size_guidance={"scalars": 0})
        acc.Reload()
        scalars = acc.Tags().get("scalars", [])
        # Lightning logs the epoch as a scalar at each logged step: map steps to epochs with it.
        epoch_at = {e.step: int(e.value) for e in acc.Scalars("epoch")} if "epoch" in scalars else {}
        for t in tags:
            if t in scalars:
                for i, e in enumerate(acc.Scalars(t)):
                    out[t].append((epoch_at.get(e.step, i) + 1, float(e.value)))
    return {t: sorted(set(v)) for t, v in out.items()}


def _fmt(v: float) -> str:
    return "–" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.3f}" if abs(v) < 10 else f"{v:.1f}"


def table(jobs: list[Job], prefix: str = "test") -> str:
    head = "| configuration | " + " | ".join(c for _, c in COLUMNS) + " | epochs | fit (s) |"
    rows = [head, "|" + "---|" * (len(COLUMNS) + 3)]
    for j in jobs:
        m = j.metrics
        vals = [_fmt(m.get(f"{prefix}/{k}", float("nan"))) for k, _ in COLUMNS]
        rows.append(f"| {j.label} | " + " | ".join(vals) + f" | {int(m.get('train/epochs', 0))} | {m.get('time/fit_s', float('nan')):.0f} |")
    return "\n".join(rows)


def build(root: Path, out: Path | None = None) -> Path:
    """Writes the report of the sweep under ``root``; returns the path of report.md."""
    root = Path(root)
    jobs = find_jobs(root)
    out = Path(out or root)
    out.mkdir(parents=True, exist_ok=True)
    for j in jobs:
        j.history = read_history(j.path)
    lines = [f"# Report: {root}", "", f"{len(jobs)} configurations. Angular accuracies are fractions of the correctly "
             "classified test samples (the paper's convention); the table is the best checkpoint's test.", "",
             table(jobs), ""]
    for tag, ylabel, name in (("val/classification", "classification rate", "classification.png"),
                              ("val/mean_angle_err", "mean angle error (deg)", "mean_angle_err.png")):
        series = {j.label: j.history.get(tag, []) for j in jobs}
        if any(series.values()):
            save_png(curves(series, ylabel, f"{ylabel} per epoch (validation)"), out / name)
            lines += [f"![{ylabel}]({name})", ""]
    scatters = []
    for k, j in enumerate(jobs):
        npz = j.path / "test_descriptors.npz"
        if npz.is_file():
            d = np.load(npz)
            if d["f"].shape[1] == 3:
                name = f"descriptors_{k}.png"
                names = list(d["names"]) if "names" in d else None
                save_png(descriptor_scatter(d["f"], d["obj"], names, title=j.label), out / name)
                scatters.append(f"![{j.label}]({name})")
    if scatters:
        lines += ["## 3-D test descriptors, coloured by object", "", " ".join(scatters), ""]
    report = out / "report.md"
    write_text_atomic(report, "\n".join(lines))
    print(table(jobs))
    print(f"report: {report}")
    return report
