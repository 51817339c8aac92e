"""What a finished run or evaluation prints and writes besides its metrics: the figures table,
the per-object CSV and the test descriptors."""
from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np

from tripose.data.atomic import atomic_path
from tripose.metrics.retrieval import THRESHOLDS_DEG


def write_descriptors(path: Path, ev: dict, names: list[str]) -> None:
    """The test queries' descriptors, objects, rotations and predictions (``tripose.report``
    draws the paper's 3-D descriptor scatter from them); written atomically."""
    qs = ev["queries"]
    with atomic_path(path, ".npz") as tmp:
        np.savez(tmp, f=qs["f"].numpy(), obj=qs["obj"].numpy(), q=qs["q"].numpy(), pred_obj=ev["pred_obj"].numpy(),
                 names=np.asarray(names, dtype=str))


def format_table(metrics: dict[str, float], names: list[str], prefix: str = "test") -> str:
    """Per-object and overall classification / angular accuracy table; the name column is as
    wide as the longest name (at least 12), so every row's figures stand in the same columns."""
    cols = ["classification", "acc_10", "acc_20", "acc_40", "mean_angle_err", "n"]
    if f"{prefix}/acc_20_sym" in metrics:  # symmetric objects: errors up to their symmetries too
        cols[-1:-1] = ["acc_20_sym", "mean_angle_err_sym"]
    w = max([12, *(len(str(n)) + 2 for n in names)])
    head = f"{'object':<{w}}" + "".join(f"{c:>20}" for c in cols)
    rows = [head, "-" * len(head)]
    for label, p in [(n, f"{prefix}/obj_{n}") for n in names] + [("all", prefix)]:
        vals = []
        for c in cols:
            v = metrics.get(f"{p}/{c}", math.nan)
            vals.append(f"{int(v):>20d}" if c == "n" and not math.isnan(v) else f"{v:>20.3f}")
        rows.append(f"{label:<{w}}" + "".join(vals))
    return "\n".join(rows)


def per_object_csv(metrics: dict[str, float], names: list[str], prefix: str = "test") -> str:
    """The per-object figures (and ``all``) as CSV, one row per object."""
    cols = ["n", "classification", *[f"acc_{t}" for t in THRESHOLDS_DEG], "mean_angle_err"]
    if f"{prefix}/acc_20_sym" in metrics:
        cols += ["acc_20_sym", "mean_angle_err_sym"]
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["object", *cols])
    for label, p in [(n, f"{prefix}/obj_{n}") for n in names] + [("all", prefix)]:
        if f"{p}/n" in metrics:
            w.writerow([label, *(f"{metrics.get(f'{p}/{c}', float('nan')):.6g}" for c in cols)])
    return buf.getvalue()


def _ci(metrics: dict, key: str) -> str:
    ci = metrics.get(f"{key}_ci95")
    return f" [{ci[0]:.3f}, {ci[1]:.3f}]" if isinstance(ci, (list, tuple)) and len(ci) == 2 else ""


def summary_line(metrics: dict, prefix: str) -> str:
    """One line of a prefix's headline figures with their 95% intervals (``tune``, ``report``)."""
    parts = [f"n {int(metrics[f'{prefix}/n'])}"]
    for k in ("classification", "acc_20", "acc_20_all"):
        if f"{prefix}/{k}" in metrics:
            parts.append(f"{k} {metrics[f'{prefix}/{k}']:.3f}{_ci(metrics, f'{prefix}/{k}')}")
    return ", ".join(parts)


def bop_line(metrics: dict, prefix: str) -> str:
    """One line of BOP's recalls under ``prefix`` (``test/bop``, ...) with their 95% intervals."""
    parts = [f"BOP errors over {int(metrics[f'{prefix}/n'])} targets in {int(metrics.get(f'{prefix}/frames', 0))} frames"]
    for k, label in (("ar_mssd", "AR_MSSD"), ("ar_mspd", "AR_MSPD"), ("ar_mssd_mspd", "mean (no VSD: colour only)"),
                     ("add_s_0.1d", "ADD(-S) < 0.1d")):
        parts.append(f"{label} {metrics[f'{prefix}/{k}']:.3f}{_ci(metrics, f'{prefix}/{k}')}")
    return ", ".join(parts)


def rounded(x, digits: int = 6):
    """Floats in nested dicts and lists rounded for printing (1e-6 is a micrometre, or a millionth
    of a rotation's entry)."""
    if isinstance(x, float):
        return round(x, digits)
    if isinstance(x, dict):
        return {k: rounded(v, digits) for k, v in x.items()}
    if isinstance(x, list):
        return [rounded(v, digits) for v in x]
    return x
