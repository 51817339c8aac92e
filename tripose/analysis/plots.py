"""Figures: the paper's angular-error histogram and descriptor scatter, confusion matrices and
per-epoch curves. Each function returns a matplotlib Figure and writes nothing; callers log or
save it (:func:`save_png` writes atomically).
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import torch
from matplotlib import colormaps
from matplotlib.figure import Figure

from tripose.data.atomic import atomic_path

# Figures are built with the object API, not pyplot: no GUI backend is needed (headless
# machines) and none is switched under a notebook user's feet.


def _subplots(figsize: tuple[float, float], **kw) -> tuple[Figure, object]:
    fig = Figure(figsize=figsize, dpi=100)
    return fig, fig.add_subplot(**kw)


def angle_error_histogram(edges: torch.Tensor, counts: torch.Tensor, title: str = "", thresholds=(10, 20, 40)) -> Figure:
    """Bars of the rotation errors of correctly classified queries, with the threshold lines.

    Args:
        edges: (n+1,) bin edges in degrees; counts: (n,) queries per bin.
    """
    fig, ax = _subplots((6, 3.2))
    e, c = np.asarray(edges, dtype=float), np.asarray(counts, dtype=float)
    total = max(c.sum(), 1.0)
    ax.bar(e[:-1], c / total, width=np.diff(e), align="edge", color="#4878d0", edgecolor="white")
    for t in thresholds:
        ax.axvline(t, color="#d65f5f", ls="--", lw=1)
        ax.text(t, ax.get_ylim()[1] * 0.95, f" {t}°", color="#d65f5f", va="top", fontsize=8)
    ax.set(xlabel="rotation error (deg)", ylabel="fraction of correct queries", xlim=(0, 180), title=title)
    fig.tight_layout()
    return fig


def descriptor_scatter(f: torch.Tensor, obj: torch.Tensor, names: Sequence[str] | None = None, title: str = "") -> Figure:
    """3-D scatter of (N, 3) descriptors coloured by object (the paper's Fig. 5)."""
    if f.shape[1] != 3:
        raise ValueError(f"descriptor_scatter needs 3-D descriptors, got {f.shape[1]}-D")
    fig, ax = _subplots((5, 5), projection="3d")
    f, obj = np.asarray(f, dtype=float), np.asarray(obj)
    cmap = colormaps["tab20"]
    for o in np.unique(obj):
        sel = obj == o
        label = names[o] if names is not None and o < len(names) else str(o)
        ax.scatter(*f[sel].T, s=4, color=cmap(int(o) % 20), label=label, depthshade=False)
    ax.set_title(title)
    if len(np.unique(obj)) <= 20:
        ax.legend(markerscale=3, fontsize=7, loc="upper left")
    fig.tight_layout()
    return fig


def confusion_matrix(pred: torch.Tensor, gt: torch.Tensor, names: Sequence[str]) -> tuple[np.ndarray, Figure]:
    """Row-normalised confusion matrix (rows: true object, columns: predicted) and its figure."""
    n = len(names)
    m = np.zeros((n, n), dtype=np.int64)
    np.add.at(m, (np.asarray(gt), np.asarray(pred)), 1)
    rows = m.sum(1, keepdims=True)
    frac = np.divide(m, rows, out=np.zeros_like(m, dtype=float), where=rows > 0)
    size = max(4.0, 0.45 * n + 2)
    fig, ax = _subplots((size, size))
    ax.imshow(frac, cmap="Blues", vmin=0, vmax=1)
    ax.set(xticks=range(n), yticks=range(n), xlabel="predicted", ylabel="true", title="classification (row-normalised)")
    ax.set_xticklabels(names, rotation=60, ha="right", fontsize=8)
    ax.set_yticklabels(names, fontsize=8)
    if n <= 25:
        for i in range(n):
            for j in range(n):
                if m[i, j]:
                    ax.text(j, i, f"{frac[i, j]:.2f}", ha="center", va="center", fontsize=7,
                            color="white" if frac[i, j] > 0.5 else "black")
    fig.tight_layout()
    return m, fig


def curves(series: Mapping[str, Sequence[tuple[int, float]]], ylabel: str, title: str = "") -> Figure:
    """One line per configuration: (epoch, value) points, e.g. classification rate per epoch."""
    fig, ax = _subplots((6, 3.5))
    for label, pts in series.items():
        if pts:
            x, y = zip(*pts)
            ax.plot(x, y, marker="o", ms=2, label=label)
    ax.set(xlabel="epoch", ylabel=ylabel, title=title)
    ax.grid(alpha=0.3)
    if series:
        ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def save_png(fig: Figure, path: str | Path) -> Path:
    """Writes ``fig`` to ``path`` atomically (:func:`tripose.data.atomic.atomic_path`)."""
    with atomic_path(path, ".png") as tmp:
        fig.savefig(tmp, format="png")
    return Path(path)
