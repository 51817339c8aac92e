"""On-disk cache of prepared sample sets, keyed by every value that shapes them.

A set is stored as one ``.npz`` per key. Writes go to a temporary file in the same folder and
are renamed into place, so an interrupted run never leaves a half-written cache entry.
"""
from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from tripose.io import atomic_path

#: Bump when the way sets are rendered or stored changes, so old caches are not reused.
CACHE_VERSION = 1


def cache_key(spec: Mapping[str, Any]) -> str:
    """Stable 16-hex-digit key of a JSON-serialisable spec (key order does not matter)."""
    blob = json.dumps({"version": CACHE_VERSION, **spec}, sort_keys=True, default=_jsonable)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def _jsonable(x: Any) -> Any:
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    raise TypeError(f"cache spec value of type {type(x).__name__} is not serialisable")


def save_atomic(path: Path, arrays: Mapping[str, np.ndarray]) -> None:
    """Writes ``arrays`` to ``path`` (.npz) atomically."""
    with atomic_path(path, ".tmp") as tmp, open(tmp, "wb") as f:
        np.savez(f, **arrays)


def load_or_build(
    cache_dir: str | Path, name: str, spec: Mapping[str, Any], build: Callable[[], Mapping[str, np.ndarray]]
) -> tuple[dict[str, np.ndarray], bool]:
    """Loads the cached arrays for (name, spec), or builds and caches them.

    Args:
        cache_dir: cache folder.
        name: set name, part of the file name for humans (``db``, ``train``, ...).
        spec: everything that shapes the set.
        build: makes the arrays on a miss.

    Returns:
        (arrays, hit) where ``hit`` says whether the cache served them.
    """
    path = Path(cache_dir) / f"{name}-{cache_key(spec)}.npz"
    if path.is_file():
        try:
            with np.load(path) as z:
                return {k: z[k] for k in z.files}, True
        except (OSError, ValueError) as e:  # a corrupt entry is rebuilt, not fatal
            print(f"tripose: ignoring unreadable cache file {path}: {e}")
    arrays = dict(build())
    save_atomic(path, arrays)
    (path.with_suffix(".json")).write_text(json.dumps(spec, indent=1, sort_keys=True, default=_jsonable))
    return arrays, False
