"""Helpers shared by the object sources (``data=linemod|bigbird|meshes``)."""
from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path


def require_root(root: str | Path | None, what: str, hint: str) -> Path:
    """The resolved ``data.root`` folder; errors name the key.

    Args:
        root: the configured value.
        what: what the folder is, for the not-found message (e.g. "BOP dataset root").
        hint: what to give when it is unset.
    """
    if root is None or str(root) == "":
        raise ValueError(f"data.root is not set: {hint}")
    path = Path(root).expanduser().resolve()
    if not path.is_dir():
        raise FileNotFoundError(f"data.root: {what} not found: {path}")
    return path


def file_fingerprint(paths: Iterable[Path], root: Path) -> list[list]:
    """(path relative to ``root``, size, mtime) of the files that exist, so a cache key notices
    when a dataset changes on disk."""
    out = []
    for p in paths:
        if p.exists():
            st = p.stat()
            out.append([str(p.relative_to(root)), st.st_size, int(st.st_mtime)])
    return out
