"""How sure a figure is: 95% intervals for rates (Wilson) and for average recalls (a bootstrap
over frames).

A rate k/n of independent trials gets the Wilson score interval, which stays inside [0, 1] and
is sound for small n and rates near 0 or 1 (unlike the normal approximation). BOP's average
recalls are means over targets of per-target recalls, and targets of one frame share its light,
clutter and camera, so their interval resamples whole frames (a percentile bootstrap).

Pure numpy; no I/O.
"""
from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence

import numpy as np

#: z of a two-sided 95% interval.
Z95: float = 1.959963984540054
#: The rates of :func:`tripose.metrics.pose.retrieval_metrics` that get an interval: the
#: classification rate over ``n``, ``acc_<t>`` over the correctly classified, ``acc_<t>_all``
#: over ``n`` (each also ``_sym``).
#: The rates given intervals: ``<prefix>/classification``, ``<prefix>/acc_<t>[_all]``, and the full
#: poses' ``<prefix>/pose[_coarse]/acc_<t>_all`` of ``export=bop`` (after and before refinement).
_RATE = re.compile(r"^(?P<prefix>[^/]+(?:/pose(?:_coarse)?)?)/(?P<name>classification|acc_\d+(?P<all>_all)?(_sym)?)$")


def wilson(k: float, n: float, z: float = Z95) -> tuple[float, float]:
    """The Wilson score interval of k successes in n trials; (0, 1) for n = 0."""
    if n <= 0:
        return 0.0, 1.0
    if not 0 <= k <= n:
        raise ValueError(f"wilson: k={k} successes is outside [0, n={n}]")
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)


def bootstrap_mean(values: Sequence[float] | np.ndarray, groups: Sequence | np.ndarray, n_boot: int = 2000,
                   seed: int = 0, level: float = 0.95) -> tuple[float, float]:
    """A percentile-bootstrap interval of the mean of ``values``, resampling whole groups.

    Args:
        values: (N,) per-item values (e.g. a target's recall averaged over BOP's thresholds).
        groups: (N,) each item's group (e.g. its (scene, frame) id as one hashable or an int).
        n_boot: resamples; seed: their generator's seed (the same seed, the same interval).
        level: the interval's coverage.

    Returns:
        (lo, hi); (nan, nan) for no items.
    """
    v = np.asarray(values, np.float64)
    if v.size == 0:
        return math.nan, math.nan
    g = np.asarray(groups)
    if len(g) != len(v):
        raise ValueError(f"bootstrap_mean: {len(g)} groups for {len(v)} values")
    _, inverse = np.unique(g, return_inverse=True, axis=0 if g.ndim > 1 else None)
    inverse = inverse.reshape(-1)
    sums = np.bincount(inverse, weights=v)
    counts = np.bincount(inverse).astype(np.float64)
    rng = np.random.default_rng(seed)
    draw = rng.integers(0, len(sums), size=(n_boot, len(sums)))
    means = sums[draw].sum(axis=1) / counts[draw].sum(axis=1)
    a = (1 - level) / 2
    lo, hi = np.quantile(means, [a, 1 - a])
    return float(lo), float(hi)


def rate_intervals(metrics: Mapping[str, float]) -> dict[str, object]:
    """95% Wilson intervals of the top-level rates of a metrics dict, from their counts.

    For each prefix with ``<prefix>/n`` (``test``, ``tune``, ``report``, ``val``...): the
    classification rate and ``acc_<t>_all`` over ``n``, ``acc_<t>`` over the correctly
    classified (``<prefix>/n_classified``, which is added too). Per-object keys get none.

    Returns:
        ``<key>_ci95: [lo, hi]`` per rate, and ``<prefix>/n_classified``.
    """
    out: dict[str, object] = {}
    for key, value in metrics.items():
        m = _RATE.match(key)
        if m is None or not isinstance(value, (int, float)) or f"{m['prefix']}/n" not in metrics:
            continue
        n = float(metrics[f"{m['prefix']}/n"])
        if m["name"].startswith("acc_") and not m["all"]:  # the paper's fraction of the recognised
            cls = metrics.get(f"{m['prefix']}/classification")
            if cls is None:
                continue
            n = float(round(cls * n))
            out[f"{m['prefix']}/n_classified"] = n
        out[f"{key}_ci95"] = list(wilson(round(float(value) * n), n))
    return out
