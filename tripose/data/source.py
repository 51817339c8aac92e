"""What an object source is (``data=toy|meshes|linemod|bop|bigbird``), and helpers they share.

A source gives the objects' meshes and a cache key (:class:`ObjectSource`); one with real posed
frames also cuts their GT crops (:class:`RealFrames`); one that knows its objects' symmetries says
so (:class:`KnowsSymmetries`). The datamodule asks which a source is, never probes attributes.
"""
from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np
import trimesh


@runtime_checkable
class ObjectSource(Protocol):
    """The objects to render: ``names`` (one per object, in label order), their meshes in metres
    centred on the cube's centre, and a JSON-able ``key()`` that changes when they do."""

    @property
    def names(self) -> Sequence[str]: ...

    def key(self) -> dict: ...

    def meshes(self) -> list[trimesh.Trimesh]: ...


@runtime_checkable
class RealFrames(ObjectSource, Protocol):
    """A source with real posed frames: their GT crops as the arrays of
    :meth:`tripose.data.realcrop.RealCrops.arrays` and the depth file of a frame, for error messages."""

    def real_samples(self, cube: float, size: int, crop: str = "centre", box_scale: float = 1.2) -> dict[str, np.ndarray]: ...

    def depth_path(self, *frame: int) -> Path | str: ...


@runtime_checkable
class KnowsSymmetries(Protocol):
    """A source whose objects' symmetries are known: per object, (M, 3, 3) rotations (identity first)."""

    def symmetries(self) -> list[np.ndarray]: ...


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
