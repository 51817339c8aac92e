"""A real 2-job Hydra multirun of a paper preset, and the report built from it."""
from __future__ import annotations

import subprocess
import sys

import pytest

from tests.conftest import TINY_REAL
from tripose.report import build, find_jobs
from tripose.report import main as report_main


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    base = tmp_path_factory.mktemp("sweep")
    cmd = [sys.executable, "-m", "tripose.train", "-m", "+experiment=test_b", "model.descriptor_dim=3",
           "data.num_objects=2", *[o for o in TINY_REAL if not o.startswith("trainer.max_epochs")], "trainer.max_epochs=2",
           f"paths.cache_dir={base / 'cache'}"]
    # As a user runs it: from a project folder, with the preset's default sweep folder.
    out = subprocess.run(cmd, cwd=base, capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stderr[-3000:]
    (multirun,) = (base / "outputs" / "test_b" / "multiruns").iterdir()
    return multirun


def test_test_b_sweep_makes_one_run_folder_per_configuration(sweep):
    jobs = find_jobs(sweep)
    assert sorted(j.label for j in jobs) == ["loss=dynamic", "loss=static"]
    for j in jobs:
        assert (j.path / "checkpoints" / "last.ckpt").is_file()
        assert list((j.path / "tensorboard").rglob("events.out.tfevents*"))  # one TensorBoard folder per job
        assert j.metrics["train/epochs"] == 2 and 0 <= j.metrics["test/classification"] <= 1
        assert (j.path / "test_descriptors.npz").is_file()


def test_report_has_the_table_curves_and_scatters(sweep, tmp_path):
    report = build(sweep, tmp_path / "report")
    text = report.read_text()
    assert "| configuration | classification | 10° | 20° | 40° |" in text
    assert text.count("| loss=") == 2
    for name in ("classification.png", "mean_angle_err.png", "descriptors_0.png", "descriptors_1.png"):
        assert (tmp_path / "report" / name).read_bytes()[:4] == b"\x89PNG", name
        assert f"]({name})" in text
    jobs = find_jobs(sweep)
    from tripose.report import read_history

    hist = read_history(jobs[0].path)
    assert [e for e, _ in hist["val/classification"]] == [1, 2]  # one point per validation epoch


def test_report_errors(tmp_path):
    with pytest.raises(SystemExit, match="no finished job"):
        report_main([str(tmp_path)])
    with pytest.raises(SystemExit, match="usage"):
        report_main([])
    with pytest.raises(SystemExit, match="not a directory"):
        report_main([str(tmp_path / "missing")])


def test_3d_descriptor_runs_log_the_scatter_figure(sweep):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    for j in find_jobs(sweep):
        tags = set()
        for ev in {p.parent for p in (j.path / "tensorboard").rglob("events.out.tfevents*")}:
            acc = EventAccumulator(str(ev))
            acc.Reload()
            tags |= set(acc.Tags().get("images", []))
        assert {"test/descriptors", "test/angle_error_histogram"} <= tags, tags
