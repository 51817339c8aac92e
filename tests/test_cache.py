"""The render cache cannot lie: killed writes, corrupted files and other settings are never served."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import ROOT
from tripose.data.cache import cache_key, load_or_build

SPEC = {"set": "db", "size": 32}


def _arrays():
    return {"rgb": np.arange(3 * 8 * 8, dtype=np.uint8).reshape(3, 8, 8), "q": np.eye(4, dtype=np.float32)}


def _counting_build(calls: list):
    def build():
        calls.append(1)
        return _arrays()
    return build


def _entry(tmp_path: Path) -> Path:
    return tmp_path / f"db-{cache_key(SPEC)}.npz"


def test_manifest_records_spec_checksum_and_arrays(tmp_path):
    load_or_build(tmp_path, "db", SPEC, _arrays)
    m = json.loads(_entry(tmp_path).with_suffix(".json").read_text())
    assert m["spec"]["size"] == 32 and m["key"] == cache_key(SPEC) and len(m["sha256"]) == 64
    assert m["bytes"] == _entry(tmp_path).stat().st_size and m["arrays"]["rgb"] == [[3, 8, 8], "|u1"]
    calls = []
    arrays, hit = load_or_build(tmp_path, "db", SPEC, _counting_build(calls))
    assert hit and not calls and np.array_equal(arrays["rgb"], _arrays()["rgb"])


@pytest.mark.parametrize("damage, reason", [
    ("flip_byte", "does not match its manifest's SHA-256"),
    ("truncate", "truncated or overwritten"),
    ("no_manifest", "did not finish"),
    ("manifest_garbage", "is unreadable"),
    ("manifest_other_spec", "was made with other settings"),
])
def test_damaged_entries_are_rebuilt_naming_the_file(tmp_path, caplog, damage, reason):
    load_or_build(tmp_path, "db", SPEC, _arrays)
    npz, manifest = _entry(tmp_path), _entry(tmp_path).with_suffix(".json")
    if damage == "flip_byte":
        b = bytearray(npz.read_bytes())
        b[len(b) // 2] ^= 0xFF
        npz.write_bytes(bytes(b))
    elif damage == "truncate":
        npz.write_bytes(npz.read_bytes()[:-100])
    elif damage == "no_manifest":
        manifest.unlink()
    elif damage == "manifest_garbage":
        manifest.write_text("{not json")
    else:  # a manifest made for another spec under this name (e.g. a key collision or a copied file)
        m = json.loads(manifest.read_text())
        m["spec"]["size"] = 64
        manifest.write_text(json.dumps(m))
    calls = []
    arrays, hit = load_or_build(tmp_path, "db", SPEC, _counting_build(calls))
    assert not hit and calls == [1] and np.array_equal(arrays["q"], np.eye(4))
    out = caplog.text  # a warning in the log (Hydra's train.log under a training)
    assert f"rebuilding cache entry {npz}" in out and reason in out
    assert load_or_build(tmp_path, "db", SPEC, _counting_build(calls))[1]  # sound again


def test_other_settings_never_reuse_an_entry(tmp_path):
    load_or_build(tmp_path, "db", SPEC, _arrays)
    calls = []
    _, hit = load_or_build(tmp_path, "db", {**SPEC, "size": 64}, _counting_build(calls))
    assert not hit and calls == [1]
    assert len(list(tmp_path.glob("db-*.npz"))) == 2


_SLOW_WRITER = """
import sys, numpy as np
from tripose.data.cache import load_or_build
big = {"rgb": np.random.default_rng(0).integers(0, 255, (600, 1024, 1024), dtype=np.uint8)}  # 600 MB
load_or_build(sys.argv[1], "db", {"set": "db", "size": 32}, lambda: big)
"""


def test_kill_9_mid_write_leaves_nothing_that_is_served(tmp_path):
    """A preparation killed while the archive is being written leaves at most a stray temporary
    file; the next run builds the entry again instead of reading half an archive."""
    proc = subprocess.Popen([sys.executable, "-c", _SLOW_WRITER, str(tmp_path)], cwd=ROOT)
    try:
        deadline = time.monotonic() + 120
        while not list(tmp_path.glob("*.tmp")) or os.path.getsize(next(tmp_path.glob("*.tmp"))) < 50_000_000:
            assert proc.poll() is None and time.monotonic() < deadline, "the writer ended before it was killed"
            time.sleep(0.005)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait(timeout=60)
    assert proc.returncode == -signal.SIGKILL
    assert not _entry(tmp_path).exists() and not _entry(tmp_path).with_suffix(".json").exists()
    calls = []
    arrays, hit = load_or_build(tmp_path, "db", SPEC, _counting_build(calls))
    assert not hit and calls == [1] and arrays["rgb"].shape == (3, 8, 8)


@pytest.mark.slow
def test_killed_preparation_keeps_finished_sets_and_redoes_the_rest(tmp_path):
    """A real ``tripose.train`` killed after its first set was cached, while rendering the next:
    the next run serves the finished set from the cache and renders the others."""
    cache = tmp_path / "cache"
    args = [sys.executable, "-m", "tripose.train", "data.num_objects=2", "views.db_level=1", "views.train_level=2",
            "patch.size=32", "trainer.max_epochs=1", "data.steps_per_epoch=1", "trainer.enable_progress_bar=false",
            f"paths.cache_dir={cache}"]
    proc = subprocess.Popen([*args, f"hydra.run.dir={tmp_path / 'a'}"], cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 300
        while not list(cache.glob("db-*.json")):
            assert proc.poll() is None and time.monotonic() < deadline, "preparation ended before it was killed"
            time.sleep(0.01)
        time.sleep(0.3)  # into the training set's rendering
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait(timeout=60)
    assert not list(cache.glob("train-*.json"))  # the training set was not finished
    out = subprocess.run([*args, f"hydra.run.dir={tmp_path / 'b'}"], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    rows = {ln.split()[0]: ln for ln in out.stdout.splitlines() if ln.split() and ln.split()[0] in ("db", "train")}
    assert "(cache)" in rows["db"] and "(built)" in rows["train"], out.stdout
