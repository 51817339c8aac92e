"""Failure and recovery: a run killed with SIGKILL resumes to the same result; same seed, same metrics."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from tests.conftest import ROOT, TINY_REAL, run_tiny
from tests.test_evaluate import train_cli
from tripose.run.folders import RunDirError

#: Long enough epochs (40 steps) to kill one in the middle; 4 epochs in about 15 s.
RESUMABLE = [
    "data.num_objects=2", "data.test_per_object=6", "views.db_level=0", "views.train_level=1", "views.inplane=false",
    "patch.size=32", "data.val_per_object=3", "data.batch_size=32", "data.steps_per_epoch=40", "trainer.max_epochs=4",
    "trainer.enable_progress_bar=false",
]


def _figures(metrics: dict) -> dict:
    """The run's figures, its intervals' ends as keys of their own (pytest.approx compares flat dicts)."""
    out = {}
    for k, v in metrics.items():
        if not k.startswith("time/"):
            out.update({f"{k}[{i}]": x for i, x in enumerate(v)} if isinstance(v, list) else {k: v})
    return out


def _saved_epoch(ckpt: Path) -> int | None:
    """The epoch a checkpoint was saved at, or None while it is missing or being written."""
    try:
        return torch.load(ckpt, weights_only=True, map_location="cpu")["epoch"]
    except Exception:  # noqa: BLE001  (absent, or caught mid-write)
        return None


def _kill_during_epoch(cmd: list[str], epoch: int, log: Path, ckpt: Path) -> None:
    """Starts ``cmd``, waits for its validation line of ``epoch`` and the ``last.ckpt`` written
    after it, lets the next epoch start, kill -9."""
    with open(log, "w") as f:
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=f, stderr=subprocess.STDOUT, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    try:
        deadline = time.monotonic() + 300
        while f"epoch {epoch}:" not in log.read_text():
            assert proc.poll() is None, log.read_text()[-3000:]
            assert time.monotonic() < deadline, "training never reached the epoch"
            time.sleep(0.02)
        while _saved_epoch(ckpt) != epoch:  # on a loaded machine the save can lag the line
            assert proc.poll() is None and time.monotonic() < deadline, "no checkpoint of the epoch"
            time.sleep(0.05)
        time.sleep(0.3)  # the next epoch's steps are running
        assert proc.poll() is None, "the run ended before it could be killed"
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait(timeout=60)
    assert proc.returncode == -signal.SIGKILL


@pytest.mark.slow
def test_kill_9_mid_epoch_then_resume_ends_like_an_uninterrupted_run(tmp_path):
    cache = tmp_path / "cache"
    full = train_cli(tmp_path / "full", cache, RESUMABLE)

    killed = tmp_path / "killed"
    cmd = [sys.executable, "-m", "tripose.train", *RESUMABLE, f"paths.cache_dir={cache}", f"hydra.run.dir={killed}"]
    _kill_during_epoch(cmd, 1, tmp_path / "killed.log", killed / "checkpoints" / "last.ckpt")
    assert not (killed / "metrics.json").exists()
    state = torch.load(killed / "checkpoints" / "last.ckpt", weights_only=True, map_location="cpu")
    assert (state["epoch"], state["global_step"]) == (1, 80)  # saved at the end of epoch 1 (2 x 40 steps)

    # As a user resumes: only the run folder (and this machine's cache folder).
    out = subprocess.run([sys.executable, "-m", "tripose.train", f"resume={killed}", f"paths.cache_dir={cache}"],
                         cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "resuming" in out.stdout and "epoch 0:" not in out.stdout and "epoch 2:" in out.stdout
    a = json.loads((full / "metrics.json").read_text())
    b = json.loads((killed / "metrics.json").read_text())
    assert b["train/steps"] == a["train/steps"] == 160  # the step count continued from 80
    # Same machine, same seed: the resumed run's batches are the uninterrupted run's, bit for bit.
    assert _figures(b) == pytest.approx(_figures(a), abs=1e-9)
    # The original record of the run is kept; the resume's own Hydra files sit beside it.
    assert "trainer.max_epochs=4" in (killed / ".hydra" / "overrides.yaml").read_text()
    assert (killed / ".hydra" / "resumed" / "overrides.yaml").is_file()


def test_same_seed_same_metrics(tmp_path):
    a = run_tiny(["data.num_objects=2"], tmp_path / "a")
    b = run_tiny(["data.num_objects=2"], tmp_path / "b")
    assert _figures(a) == _figures(b)  # exactly, not approximately
    c = run_tiny(["data.num_objects=2", "seed=1"], tmp_path / "c")
    assert _figures(c) != _figures(a)  # the seed does reach the batches


def test_resume_refuses_what_it_cannot_continue(tmp_path):
    from tests.conftest import compose
    from tripose.run.resume import resume_config

    with pytest.raises(RunDirError, match="no such run directory"):
        resume_config(compose([f"resume={tmp_path / 'nope'}"]))
    run = tmp_path / "run"
    (run / ".hydra").mkdir(parents=True)
    with pytest.raises(RunDirError, match=r"config.yaml is missing"):
        resume_config(compose([f"resume={run}"]))
    (run / ".hydra" / "config.yaml").write_text("seed: 0\n")
    with pytest.raises(RunDirError, match=r"last.ckpt does not exist: the run stopped before its first epoch ended"):
        resume_config(compose([f"resume={run}"]))


def test_resume_keeps_the_runs_config(tmp_path):
    """Overrides that would change the model or its batches are refused, naming the key; the
    free ones (more epochs) are taken."""
    cache = tmp_path / "cache"
    run = train_cli(tmp_path / "run", cache, ["data.num_objects=2", *TINY_REAL])
    common = [f"resume={run}", f"paths.cache_dir={cache}"]
    out = subprocess.run([sys.executable, "-m", "tripose.train", *common, "data.batch_size=8", "model.descriptor_dim=3"],
                         cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert out.returncode != 0
    assert "data.batch_size=8 (the run used 16)" in out.stderr and "model.descriptor_dim=3 (the run used 32)" in out.stderr
    out = subprocess.run([sys.executable, "-m", "tripose.train", *common, "data.num_objects=2", "trainer.max_epochs=2"],
                         cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    m = json.loads((run / "metrics.json").read_text())
    assert m["train/epochs"] == 2 and m["train/steps"] == 6  # one more epoch of 3 steps


@pytest.mark.slow
def test_resume_of_a_members_run_trains_only_its_unfinished_members(tmp_path):
    cache = tmp_path / "cache"
    run = train_cli(tmp_path / "run", cache, ["data.num_objects=2", "members=3", *TINY_REAL])
    done, killed = run / "members" / "seed_1", run / "members" / "seed_2"
    before = json.loads((done / "metrics.json").read_text())
    first = json.loads((run / "metrics.json").read_text())
    assert first["eval/networks"] == 3
    (killed / "metrics.json").unlink()  # as if the run had died while member 2 trained
    out = subprocess.run([sys.executable, "-m", "tripose.train", f"resume={run}", f"paths.cache_dir={cache}"],
                         cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "member 1 of 3 (seed 1) is trained" in out.stdout and "training member 2 of 3 (seed 2)" in out.stdout
    assert json.loads((done / "metrics.json").read_text()) == before  # left as it was
    again = json.loads((run / "metrics.json").read_text())
    # Member 2 trained again from its start, with its seed: the same three networks, the same figures.
    assert _figures(again) == pytest.approx(_figures(first), abs=1e-9)
