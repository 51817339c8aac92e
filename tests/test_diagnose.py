"""tripose.diagnose on a real trained run of the generated BOP fixture, and its bad inputs."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from tests.conftest import ROOT
from tripose.data.bop import BopObjects
from tests.test_evaluate import train_cli

from .bop_fixture import write_bop

TINY_BOP = ["data=linemod", "data.min_visib=0.5", "data.real_train_fraction=0", "views.db_level=0", "views.train_level=1",
            "views.inplane=false", "patch.size=32", "data.val_per_object=3", "data.batch_size=16",
            "data.steps_per_epoch=3", "trainer.max_epochs=1", "trainer.enable_progress_bar=false"]


@pytest.fixture(scope="module")
def colour_run(tmp_path_factory):
    base = tmp_path_factory.mktemp("diagnose")
    root = base / "bop"
    write_bop(root, num_objects=2, frames=6, depth_frames=0)  # colour-only frames, as LM-O's
    run = train_cli(base / "run", base / "cache", [*TINY_BOP, f"data.root={root}", "patch.channels=[rgb]"])
    return run, root, base / "cache"


def _diagnose(args: list[str]) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "tripose.diagnose", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=600)


def test_diagnose_writes_the_ladder(colour_run, tmp_path):
    run, root, cache = colour_run
    out = _diagnose([f"run_dir={run}", f"out={tmp_path / 'd'}", f"paths.cache_dir={cache}"])
    assert out.returncode == 0, out.stderr[-3000:]
    result = json.loads((tmp_path / "d" / "ladder.json").read_text())
    rows = {r["input"]: r for r in result["rows"]}
    assert [r["input"] for r in result["rows"]] == ["grid oracle", "renders on black", "renders on real surroundings",
                                    "... at photo brightness", "real crops", "real crops, refined"]
    assert result["n"] == 6 and "data.crop=box" in result["protocol"]
    # The refined rung: the same 6 crops' full poses, refined on their frames (a colour run: colour).
    assert "the refined rung: pose_refine=auto, GT boxes" in result["protocol"]
    refined, before = rows["real crops, refined"], result["refined_before"]
    assert set(before) == {"classification", "acc_10", "acc_20", "acc_40", "acc_20_all", "mean_angle_err", "acc_20_sym"}
    assert set(refined) == set(before) | {"input"}
    # The rung's figures are those of the refined poses written beside it: recomputed here from
    # the BOP CSV against the fixture's GT (one test crop per frame).
    objects = BopObjects(root, min_visib=0.5)
    errs = []
    for line in (tmp_path / "d" / "bop" / "tripose_bop-test.csv").read_text().splitlines()[1:]:
        scene, frame, obj, _, R, _, _ = line.split(",")
        R = np.array(R.split(), float).reshape(3, 3)
        gts = [g for g in objects.frame_instances(int(scene), int(frame)) if g[0] == int(obj) and g[3] >= 0.5]
        errs.append(min((np.degrees(np.arccos(np.clip((np.trace(R.T @ g[1]) - 1) / 2, -1, 1))) for g in gts),
                        default=np.inf))
    errs = np.array(errs)
    assert len(errs) == 6
    assert refined["classification"] == pytest.approx(np.isfinite(errs).mean())
    assert refined["acc_20_all"] == pytest.approx((errs < 20).mean())
    assert refined["mean_angle_err"] == pytest.approx(errs[np.isfinite(errs)].mean(), abs=0.01)
    assert abs(refined["acc_20_all"] - refined["acc_20"] * refined["classification"]) < 1e-9
    assert (tmp_path / "d" / "bop" / "gallery.png").stat().st_size > 1000
    assert "| real crops, refined |" in (tmp_path / "d" / "ladder.md").read_text()
    oracle = rows["grid oracle"]
    assert oracle["classification"] == 1.0  # the oracle is told the object
    # The fixture's frames are renders on black, so the real crops are the renders on black but for
    # the frame's own camera; the two rungs see the same patches up to resampling.
    black, real = rows["renders on black"], rows["real crops"]
    assert abs(black["classification"] - real["classification"]) <= 1 / 6 + 1e-9
    # On black backgrounds the photo/render ratio is about one.
    assert all(0.8 < r < 1.25 for r in result["ratio"]), result["ratio"]
    md = (tmp_path / "d" / "ladder.md").read_text()
    assert "| grid oracle |" in md and "| real crops |" in md
    # The box-shape gate's tolerance for this data comes from the split's training crops alone:
    # none here (real_train_fraction=0); with half of them trained, their spread.
    assert "aspect_tol_train_p99" not in result and "Box-shape gate" not in md
    out = _diagnose([f"run_dir={run}", f"out={tmp_path / 'half'}", f"paths.cache_dir={cache}", "data.real_train_fraction=0.5"])
    assert out.returncode == 0, out.stderr[-3000:]
    half = json.loads((tmp_path / "half" / "ladder.json").read_text())
    assert half["n"] < 6 and 0 <= half["aspect_tol_train_p99"] < 1  # the other crops trained
    assert f"the {6 - half['n']} real training crops' boxes differ" in (tmp_path / "half" / "ladder.md").read_text()
    # No real crop trained but scene crops would: their visible boxes give the tolerance.
    out = _diagnose([f"run_dir={run}", f"out={tmp_path / 'sc'}", f"paths.cache_dir={cache}", "scenes=cluttered",
                     "scenes.per_object=3", "scenes.textures=null", "scenes.procedural_textures=1"])
    assert out.returncode == 0, out.stderr[-3000:]
    sc = json.loads((tmp_path / "sc" / "ladder.json").read_text())
    assert sc["n"] == 6 and sc["aspect_tol_source"] == "scene crops" and 0 <= sc["aspect_tol_train_p99"] < 1
    assert "the 6 scene crops' boxes differ" in (tmp_path / "sc" / "ladder.md").read_text()
    assert (tmp_path / "d" / "worst_real_crops.png").stat().st_size > 1000
    # Every rung is matched as the run's test would be: here with the gradient verification.
    out = _diagnose([f"run_dir={run}", f"out={tmp_path / 'v'}", f"paths.cache_dir={cache}", "retrieval.verify=edges",
                     "retrieval.verify_k=8"])
    assert out.returncode == 0, out.stderr[-3000:]
    ver = json.loads((tmp_path / "v" / "ladder.json").read_text())
    assert "verify=edges verify_k=8 verify_rolls=[-10, -5, 5, 10]" in ver["protocol"]
    vrows = {r["input"]: r for r in ver["rows"]}
    assert abs(vrows["renders on black"]["classification"] - vrows["real crops"]["classification"]) <= 1 / 6 + 1e-9


def test_diagnose_bad_inputs_say_what_is_wrong(colour_run, tmp_path):
    run, root, cache = colour_run
    out = _diagnose([f"run_dir={run}", "patch.channels=[rgb,depth]", f"paths.cache_dir={cache}", f"out={tmp_path}"])
    assert out.returncode != 0
    last = out.stderr.strip().splitlines()[-1]  # (progress bars above it go to stderr too)
    assert "Traceback" not in out.stderr and last.startswith("tripose.diagnose: patch.channels=['rgb', 'depth'] need depth")
    out = _diagnose([f"run_dir={run}", "data=toy", f"paths.cache_dir={cache}", f"out={tmp_path}"])
    assert out.returncode != 0 and "needs real test crops" in out.stderr
    out = _diagnose(["--help"])
    assert out.returncode == 0 and "run_dir=<run>" in out.stdout
    out = _diagnose([])
    assert out.returncode != 0 and "run_dir=<trained run directory> is required" in out.stderr


def test_the_verification_settings_bench_scores_its_grid_where_no_photo_is(colour_run, tmp_path):
    """bench/verify_settings.py: every setting of its grid scored on held-out scene crops (another
    seed than the run's) and the real tune crops, and apart on the report crops, which choose
    nothing; the setting in use marked."""
    from bench.verify_settings import CHOOSING, HELD_OUT_SEED, MIN_GRADIENT_GRID, REPORTED, SHARPNESS_GRID, SHIFT_GRID, measure
    from tripose.retrieval.verify import QUERY_MIN_GRADIENT, SHARPNESS

    run, root, cache = colour_run
    res = measure(str(run), [f"paths.cache_dir={cache}", "retrieval.verify=edges", "retrieval.verify_k=8", "scenes=cluttered",
                             "scenes.textures=null", "scenes.procedural_textures=1"], str(tmp_path / "vs"), per_object=3)
    sets = res["sets"]
    assert set(sets) == {*CHOOSING, REPORTED} and sets[CHOOSING[0]] == 6 and sets[CHOOSING[1]] + sets[REPORTED] == 6
    assert len(res["rows"]) == len(SHARPNESS_GRID) * len(MIN_GRADIENT_GRID) * len(SHIFT_GRID)
    assert res["chosen"] == [SHARPNESS, QUERY_MIN_GRADIENT, 1]
    for row in res["rows"]:
        assert row["mean"] == pytest.approx(sum(row[n]["acc_20_all"] for n in CHOOSING) / len(CHOOSING))
        assert all(0 <= row[n]["acc_20_all"] <= row[n]["classification"] <= 1 for n in res["sets"])
    md = (tmp_path / "vs" / "verify_settings.md").read_text()
    assert md.count(" (now) |") == 1 and REPORTED in md
    seeds = {json.loads(p.read_text())["spec"]["scenes"]["seed"] for p in cache.glob("scenes-*.json")}
    assert HELD_OUT_SEED in seeds  # the run's seed is 0: the held-out draw is its own
    with pytest.raises(ValueError, match="must set retrieval.verify=edges"):
        measure(str(run), [f"paths.cache_dir={cache}"], str(tmp_path / "no"))
