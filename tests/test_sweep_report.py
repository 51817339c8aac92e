"""A real 2-job Hydra multirun of a paper preset, and the report built from it."""
from __future__ import annotations

import subprocess
import sys

import pytest
import yaml

from tests.conftest import TINY_REAL, check_figures
from tripose.analysis.sweeps import build, find_jobs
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
        assert j.metrics["train/epochs"] == 2
        check_figures(j.metrics, descriptors=j.path / "test_descriptors.npz")
        saved = yaml.safe_load((j.path / ".hydra" / "config.yaml").read_text())
        assert j.label == f"loss={saved['loss']['kind']}"  # each folder holds the job its label names


def test_report_has_the_table_curves_and_scatters(sweep, tmp_path):
    report = build(sweep, tmp_path / "report")
    text = report.read_text()
    assert "| configuration | classification | 10° | 20° | 40° |" in text
    assert text.count("| loss=") == 2
    for name in ("classification.png", "mean_angle_err.png", "descriptors_0.png", "descriptors_1.png"):
        assert (tmp_path / "report" / name).read_bytes()[:4] == b"\x89PNG", name
        assert f"]({name})" in text
    jobs = find_jobs(sweep)
    from tripose.analysis.sweeps import read_history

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


@pytest.mark.slow
def test_test_a_sweep_turns_in_plane_rotations_off_everywhere(tmp_path):
    """The paper's test (a): the `without` arm has no in-plane angle in the templates (so none in the
    pushers), the training views or the rendered test views, and no anchor roll; `with` has them."""
    tiny = [o for o in TINY_REAL if not o.startswith("views.inplane")]
    cmd = [sys.executable, "-m", "tripose.train", "-m", "+experiment=test_a", "data.num_objects=2", *tiny,
           f"paths.cache_dir={tmp_path / 'cache'}", f"hydra.sweep.dir={tmp_path / 'sweep'}"]
    out = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stderr[-3000:]
    jobs = {j.label: j for j in find_jobs(tmp_path / "sweep")}
    assert sorted(jobs) == ["+inplane=with", "+inplane=without"]
    counts = {}
    for label, j in jobs.items():
        cfg = yaml.safe_load((j.path / ".hydra" / "config.yaml").read_text())
        off = label.endswith("without")
        assert (cfg["views"]["inplane_max"], cfg["augment"]["inplane_deg"]) == ((0.0, 0.0) if off else (45.0, 7.5))
        # The set table of train.log: templates, training and test views per set.
        rows = {ln.split()[0]: int(ln.split()[1]) for ln in (j.path / "train.log").read_text().splitlines()
                if ln.split()[:1] in (["db"], ["train"], ["test"]) and len(ln.split()) > 1 and ln.split()[1].isdigit()}
        counts[label] = rows
        check_figures(j.metrics)
    on, off = counts["+inplane=with"], counts["+inplane=without"]
    assert on["db"] == 7 * off["db"] and on["train"] == 7 * off["train"]  # 7 in-plane angles, -45..45 by 15
