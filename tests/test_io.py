"""Atomic writes: whole files or none, with ordinary permissions."""
from __future__ import annotations

import json
import os
import stat

import pytest

from tripose.data.atomic import atomic_path, write_json_atomic


def test_written_files_are_whole_and_readable_by_others(tmp_path):
    p = tmp_path / "sub" / "m.json"
    write_json_atomic(p, {"b": 1, "a": 2})
    assert json.loads(p.read_text()) == {"a": 2, "b": 1}
    mode = stat.S_IMODE(os.stat(p).st_mode)
    assert mode == 0o666 & ~_umask() and mode & 0o044  # not mkstemp's owner-only 0600
    assert [q.name for q in p.parent.iterdir()] == ["m.json"]


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    p = tmp_path / "out.txt"
    p.write_text("old")
    with pytest.raises(RuntimeError):
        with atomic_path(p) as tmp:
            tmp.write_text("half")
            raise RuntimeError("killed mid-write")
    assert p.read_text() == "old" and [q.name for q in tmp_path.iterdir()] == ["out.txt"]


def _umask() -> int:
    m = os.umask(0)
    os.umask(m)
    return m
