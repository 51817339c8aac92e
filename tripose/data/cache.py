"""On-disk cache of prepared sample sets that cannot lie.

A set is stored as ``<name>-<key>.npz``, where ``key`` hashes every value that shapes it (the
spec), beside its manifest ``<name>-<key>.json``: the full spec, the key, and the archive's
size, SHA-256 and arrays (name, shape, dtype). Both are written atomically (temporary file,
then rename), the archive first: the manifest is the commit mark. An entry is served only if
the manifest is there, names the same spec, and the archive matches its size, checksum and
arrays; anything else (a preparation killed between the two writes, a truncated or corrupted
archive, an entry made with other settings) is reported by file name and rebuilt.
"""
from __future__ import annotations

import hashlib
import json
import logging
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from tripose.data.atomic import atomic_path, write_json_atomic

log = logging.getLogger(__name__)

#: Bump when the way sets are rendered or stored changes, so old caches are not reused.
#: 2: manifests with checksums (version-1 entries have none and would be rebuilt anyway).
CACHE_VERSION = 2


def _canonical(spec: Mapping[str, Any]) -> str:
    return json.dumps({"version": CACHE_VERSION, **spec}, sort_keys=True, default=_jsonable)


def cache_key(spec: Mapping[str, Any]) -> str:
    """Stable 16-hex-digit key of a JSON-serialisable spec (key order does not matter)."""
    return hashlib.sha256(_canonical(spec).encode()).hexdigest()[:16]


def _jsonable(x: Any) -> Any:
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    raise TypeError(f"cache spec value of type {type(x).__name__} is not serialisable")


def file_sha256(path: Path) -> str:
    """SHA-256 of a file's bytes (about 1 GB/s here, so a LineMOD-sized set costs ~1 s)."""
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


def save_atomic(path: Path, arrays: Mapping[str, np.ndarray]) -> str:
    """Writes ``arrays`` to ``path`` (.npz) atomically; returns the file's SHA-256."""
    with atomic_path(path, ".tmp") as tmp:
        with open(tmp, "wb") as f:
            np.savez(f, **arrays)
        return file_sha256(tmp)


def _arrays_info(arrays: Mapping[str, np.ndarray]) -> dict[str, list]:
    return {k: [list(v.shape), v.dtype.str] for k, v in sorted(arrays.items())}


def check_entry(path: Path, spec: Mapping[str, Any]) -> str | None:
    """Why the cache entry at ``path`` must not be served, or None if it is sound.

    Checks, in order: the manifest exists and parses; it was made for ``spec``; the archive has
    the manifest's size and checksum.
    """
    manifest = path.with_suffix(".json")
    if not manifest.is_file():
        return f"{manifest.name} is missing (the preparation that wrote {path.name} did not finish)"
    try:
        m = json.loads(manifest.read_text())
        recorded, size, digest = m["spec"], int(m["bytes"]), m["sha256"]
    except (OSError, ValueError, KeyError, TypeError) as e:
        return f"manifest {manifest} is unreadable ({e})"
    if json.dumps(recorded, sort_keys=True) != json.dumps(json.loads(_canonical(spec)), sort_keys=True):
        return f"{manifest.name} was made with other settings"
    actual = path.stat().st_size
    if actual != size:
        return f"{path.name} has {actual} bytes, its manifest says {size} (truncated or overwritten)"
    if file_sha256(path) != digest:
        return f"{path.name} does not match its manifest's SHA-256 (corrupted)"
    return None


def load_or_build(
    cache_dir: str | Path, name: str, spec: Mapping[str, Any], build: Callable[[], Mapping[str, np.ndarray]]
) -> tuple[dict[str, np.ndarray], bool]:
    """Loads the cached arrays for (name, spec), or builds and caches them.

    Args:
        cache_dir: cache folder.
        name: set name, part of the file name for humans (``db``, ``train``, ...).
        spec: everything that shapes the set (JSON-serialisable).
        build: makes the arrays on a miss.

    Returns:
        (arrays, hit) where ``hit`` says whether the cache served them.
    """
    path = Path(cache_dir) / f"{name}-{cache_key(spec)}.npz"
    if path.is_file():
        problem = check_entry(path, spec)
        if problem is None:
            try:
                with np.load(path, allow_pickle=False) as z:  # data only, never pickled objects
                    arrays = {k: z[k] for k in z.files}
                manifest = json.loads(path.with_suffix(".json").read_text())
                if _arrays_info(arrays) == manifest["arrays"]:
                    return arrays, True
                problem = f"{path.name} holds other arrays than its manifest lists"
            except (OSError, ValueError, KeyError) as e:
                problem = f"{path.name} is unreadable ({e})"
        log.warning(f"tripose: rebuilding cache entry {path}: {problem}")
    # No manifest while the entry is rebuilt: a kill from here on leaves an entry that is refused.
    path.with_suffix(".json").unlink(missing_ok=True)
    t0 = time.perf_counter()
    arrays = dict(build())
    digest = save_atomic(path, arrays)
    write_json_atomic(path.with_suffix(".json"), {
        "spec": json.loads(_canonical(spec)), "key": cache_key(spec), "file": path.name,
        "bytes": path.stat().st_size, "sha256": digest, "arrays": _arrays_info(arrays),
    })
    # Where a first run's preparation goes, set by set (the summary table says only built/cache).
    log.info(f"built {name} in {time.perf_counter() - t0:.0f} s: {path.name}")
    return arrays, False
