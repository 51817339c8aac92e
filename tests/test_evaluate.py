"""tripose.evaluate on a real trained run (made by the CLI in a subprocess), and its bad inputs."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import ROOT, SHARED_DATA, TINY_REAL, check_figures
from tripose.evaluate import main as evaluate_main
from tripose.run.folders import RunDirError, compose_run, merge_overrides

TINY_TOY = ["data.num_objects=2", "data.test_per_object=6", *TINY_REAL]


def train_cli(run_dir: Path, cache: Path, overrides: list[str]) -> Path:
    """``python -m tripose.train`` as a user runs it, into ``run_dir``."""
    cmd = [sys.executable, "-m", "tripose.train", *overrides, f"paths.cache_dir={cache}", f"hydra.run.dir={run_dir}"]
    out = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    return run_dir


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    base = tmp_path_factory.mktemp("evaluate")
    return train_cli(base / "run", base / "cache", TINY_TOY), base / "cache"


def test_merge_overrides_replaces_keys_and_groups():
    old = ["data=linemod", "data.root=/a", "patch.channels=[rgb]", "+experiment=demo"]
    assert merge_overrides(old, ["data=toy", "patch.size=32"]) == ["patch.channels=[rgb]", "+experiment=demo", "data=toy", "patch.size=32"]
    assert merge_overrides(old, ["data.root=/b"]) == ["data=linemod", "patch.channels=[rgb]", "+experiment=demo", "data.root=/b"]


def test_evaluate_reproduces_the_training_runs_test_metrics(trained, tmp_path):
    run, cache = trained
    out = tmp_path / "eval"
    m = evaluate_main([f"run_dir={run}", f"out={out}", f"paths.cache_dir={cache}", "device=cpu"])
    train_m = json.loads((run / "metrics.json").read_text())
    for k in ("test/classification", "test/acc_10", "test/acc_20", "test/acc_40", "test/n", "test/obj_toy1/acc_20"):
        assert m[k] == pytest.approx(train_m[k], abs=1e-9), k
    saved = json.loads((out / "metrics.json").read_text())
    assert saved["test/n"] == 12
    for name in ("per_object.csv", "confusion.csv", "confusion.png", "angle_error_histogram.png"):
        assert (out / name).stat().st_size > 0, name
    assert (out / "confusion.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rows = (out / "per_object.csv").read_text().splitlines()
    assert rows[0].startswith("object,n,classification") and rows[-1].startswith("all,12,")
    conf = [list(map(int, r.split(","))) for r in (out / "confusion.csv").read_text().split()]
    assert sum(map(sum, conf)) == 12 and sum(conf[i][i] for i in range(2)) == round(12 * m["test/classification"])


def test_evaluate_with_refinement_and_default_output_folder(trained):
    run, cache = trained
    m = evaluate_main([f"run_dir={run}", f"paths.cache_dir={cache}", "retrieval.k=4", "retrieval.refine=true", "ckpt=last"])
    assert (run / "eval" / "toy" / "metrics.json").is_file()
    check_figures(m)
    nn = evaluate_main([f"run_dir={run}", f"paths.cache_dir={cache}", "ckpt=last", f"out={run / 'eval_1nn'}"])
    # Refinement moves the rotations off the template grid, never the object: a refine that did
    # nothing would leave the errors as 1-NN's.
    assert m["test/classification"] == nn["test/classification"] and m["test/n"] == nn["test/n"] == 12
    assert m["test/mean_angle_err"] != pytest.approx(nn["test/mean_angle_err"], abs=1e-6)


def test_a_runs_test_figures_use_its_inplane_variants_and_box_shape_gate(trained, tmp_path):
    """A run trained with in-plane test variants and the box-shape gate reports the figures that
    tripose.evaluate gives it (both from ensemble_figures' matching), not the plain matching's."""
    _, cache = trained
    keys = ["retrieval.inplane_tta=[-7.5,7.5]", "retrieval.aspect_tol=0.3", "retrieval.k=3", "retrieval.vote=true"]
    run = train_cli(tmp_path / "run", cache, [*TINY_TOY, *keys])
    m = json.loads((run / "metrics.json").read_text())
    assert "single/test/classification" not in m and m["eval/networks"] == 1
    again = evaluate_main([f"run_dir={run}", f"out={tmp_path / 'eval'}", f"paths.cache_dir={cache}"])
    for k in ("test/classification", "test/acc_20", "test/mean_angle_err", "test/n"):
        assert again[k] == pytest.approx(m[k], abs=1e-6), k

    import torch
    import yaml

    from tripose.data.datamodule import EvalBatches
    from tripose.metrics.evaluation import evaluate_descriptors
    from tripose.retrieval.embed import embed
    from tripose.run.builders import build_datamodule, retrieval_settings
    from tripose.run.folders import cpu_bf16, find_checkpoint, load_network

    _, cache = trained
    run = train_cli(tmp_path / "run", cache, [*TINY_TOY, "members=2"])
    member = run / "members" / "seed_1"
    assert yaml.safe_load((member / ".hydra" / "overrides.yaml").read_text())[-2:] == ["seed=1", "members=1"]
    m = json.loads((run / "metrics.json").read_text())
    assert m["eval/networks"] == 2 and "single/test/classification" in m and m["time/members_s"] > 0
    # The member is a run of its own: evaluated alone, its own test figures; and it is the run a
    # separate `seed=1` training makes, figure for figure.
    alone = evaluate_main([f"run_dir={member}", f"out={tmp_path / 'alone'}", f"paths.cache_dir={cache}"])
    own = json.loads((member / "metrics.json").read_text())
    assert alone["test/acc_20"] == pytest.approx(own["test/acc_20"], abs=1e-9) and alone["eval/networks"] == 1
    separate = json.loads((train_cli(tmp_path / "seed1", cache, [*TINY_TOY, "seed=1"]) / "metrics.json").read_text())
    assert {k: v for k, v in own.items() if not k.startswith("time/")} == \
        {k: v for k, v in separate.items() if not k.startswith("time/")}
    # The run's test figures by hand: each network on the same sets, descriptors side by side.
    cfg = compose_run(run, [f"paths.cache_dir={cache}"])
    dm = build_datamodule(cfg)
    dm.setup("test")
    db, test = dm.sets["db"], dm.sets["test"]
    nets = [load_network(compose_run(r, [f"paths.cache_dir={cache}"]), find_checkpoint(r)) for r in (run, member)]
    f_db, f_q = (torch.cat([embed(n, (b["x"] for b in EvalBatches(s, dm.fmt, 64)), cpu_bf16(cfg)) for n in nets], 1)
                 for s in (db, test))
    assert f_q.shape == (12, 2 * cfg.model.descriptor_dim)
    ev = evaluate_descriptors(f_db, db.obj, db.q, f_q, test.obj, test.q, retrieval_settings(cfg), dm.names, "test")
    # tripose.evaluate brings the run's members itself, and gives the training's figures.
    again = evaluate_main([f"run_dir={run}", f"out={tmp_path / 'eval'}", f"paths.cache_dir={cache}"])
    assert again["eval/networks"] == 2
    for k in ("test/classification", "test/acc_20", "test/mean_angle_err"):
        assert m[k] == pytest.approx(ev.metrics[k], abs=1e-6) and again[k] == pytest.approx(m[k], abs=1e-6), k
    # ensemble= adds other runs; one that cuts other patches is refused, naming it and the key.
    with pytest.raises(RunDirError, match=r"ensemble member .*patch\.rgb_norm is fixed there, patch here"):
        evaluate_main([f"run_dir={trained[0]}", f"ensemble={member}", f"paths.cache_dir={cache}", "patch.rgb_norm=patch",
                       f"out={tmp_path / 'x'}"])
    with pytest.raises(RunDirError, match="does not exist"):
        evaluate_main([f"run_dir={trained[0]}", f"ensemble={tmp_path / 'nope'}", f"out={tmp_path / 'x'}"])
    assert not (tmp_path / "x" / "metrics.json").exists()


def test_a_runs_test_figures_use_its_gradient_verification(trained, tmp_path):
    """A run trained with retrieval.verify=edges reports the verified figures, which
    tripose.evaluate reproduces; evaluated without it, the same network matches differently."""
    _, cache = trained
    keys = ["retrieval.verify=edges", "retrieval.verify_k=20", "retrieval.k=3"]
    run = train_cli(tmp_path / "run", cache, [*TINY_TOY, *keys])
    m = json.loads((run / "metrics.json").read_text())
    check_figures(m)
    again = evaluate_main([f"run_dir={run}", f"out={tmp_path / 'eval'}", f"paths.cache_dir={cache}"])
    for k in ("test/classification", "test/acc_10", "test/acc_20", "test/mean_angle_err", "test/n"):
        assert again[k] == pytest.approx(m[k], abs=1e-6), k
    plain = evaluate_main([f"run_dir={run}", f"out={tmp_path / 'plain'}", f"paths.cache_dir={cache}", "retrieval.verify=null"])
    assert plain["test/mean_angle_err"] != pytest.approx(m["test/mean_angle_err"], abs=1e-6)


def test_bad_run_dirs_and_checkpoints(trained, tmp_path):
    run, cache = trained
    with pytest.raises(RunDirError, match="does not exist"):
        evaluate_main([f"run_dir={tmp_path / 'nope'}"])
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(RunDirError, match="no checkpoint"):
        evaluate_main([f"run_dir={empty}"])
    (empty / "checkpoints").mkdir()
    (empty / "checkpoints" / "last.ckpt").write_bytes((run / "checkpoints" / "last.ckpt").read_bytes())
    with pytest.raises(RunDirError, match="overrides.yaml is missing"):
        evaluate_main([f"run_dir={empty}"])
    with pytest.raises(RunDirError, match="input planes"):
        evaluate_main([f"run_dir={run}", f"paths.cache_dir={cache}", "patch.channels=[rgb]", f"out={tmp_path / 'x'}"])
    with pytest.raises(RunDirError, match="descriptor length"):
        evaluate_main([f"run_dir={run}", f"paths.cache_dir={cache}", "model.descriptor_dim=8", f"out={tmp_path / 'x'}"])
    with pytest.raises(ValueError, match="device must be auto, cpu, cuda"):
        evaluate_main([f"run_dir={run}", f"paths.cache_dir={cache}", "device=tpu", f"out={tmp_path / 'x'}"])
    truncated = tmp_path / "trunc.ckpt"
    truncated.write_bytes((run / "checkpoints" / "last.ckpt").read_bytes()[:5000])
    with pytest.raises(RunDirError, match="cannot read checkpoint"):
        evaluate_main([f"run_dir={run}", f"ckpt={truncated}", f"paths.cache_dir={cache}", f"out={tmp_path / 'x'}"])
    with pytest.raises(SystemExit, match="run_dir"):
        evaluate_main(["retrieval.k=3"])
    assert not (tmp_path / "x" / "metrics.json").exists()  # nothing half-written on errors


def test_cli_reports_bad_input_in_one_line(tmp_path):
    out = subprocess.run([sys.executable, "-m", "tripose.evaluate", f"run_dir={tmp_path}"], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode != 0 and "Traceback" not in out.stderr and "has no checkpoint" in out.stderr


@pytest.mark.slow
@pytest.mark.skipif(not (SHARED_DATA / "lmo").is_dir(), reason="../shared/data/lmo not present")
def test_evaluate_a_toy_trained_colour_run_on_real_lmo_frames(tmp_path):
    """Another data root: a colour-only toy run evaluated on every real crop of two LM-O objects."""
    run = train_cli(tmp_path / "run", tmp_path / "cache", [*TINY_TOY, "patch.channels=[rgb]"])
    m = evaluate_main([
        f"run_dir={run}", f"paths.cache_dir={tmp_path / 'cache'}", "data=linemod", f"data.root={SHARED_DATA / 'lmo'}",
        "data.obj_ids=[1,5]", "data.real_train_fraction=0",
    ])
    # Every GT instance of objects 1 and 5 with visib >= 0.7 (data=linemod's min_visib), counted
    # here from the BOP files themselves, is a test query.
    want = 0
    for scene in (SHARED_DATA / "lmo" / "test").iterdir():
        gt = json.loads((scene / "scene_gt.json").read_text())
        info = json.loads((scene / "scene_gt_info.json").read_text())
        want += sum(g["obj_id"] in (1, 5) and i["visib_fract"] >= 0.7 for f in gt for g, i in zip(gt[f], info[f]))
    assert m["test/n"] == want > 20
    check_figures(m)
    assert (run / "eval" / "linemod" / "confusion.png").is_file()
    cfg = compose_run(run, ["data=linemod", f"data.root={SHARED_DATA / 'lmo'}"])
    assert cfg.patch.size == 32 and list(cfg.patch.channels) == ["rgb"]  # the run's own patch settings


def test_train_log_holds_the_sets_the_epochs_and_the_final_table(trained):
    """Hydra's train.log in the run folder: what the console showed, through ``logging``."""
    run, _ = trained
    log = (run / "train.log").read_text()
    assert "sets\nset" in log and "(built)" in log  # the set summary
    assert "epoch 0: classification=" in log  # a line per validated epoch
    assert "test figures\nobject" in log and "metrics: " in log  # the final table


def test_training_logs_the_test_figures_to_tensorboard(trained):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    run, _ = trained
    tags, scalars, hparams = set(), set(), {}
    for ev in {p.parent for p in (run / "tensorboard").rglob("events.out.tfevents*")}:
        acc = EventAccumulator(str(ev))
        acc.Reload()
        tags |= set(acc.Tags().get("images", []))
        scalars |= set(acc.Tags().get("scalars", []))
        hparams.update(acc.PluginTagToContent("hparams"))
    assert {"test/angle_error_histogram", "test/queries_and_matches", "train/triplets"} <= tags
    assert any(t.startswith("lr-") for t in scalars), scalars  # the learning-rate monitor
    # One HParams session: the composed config with the final test figures.
    assert "_hparams_/session_start_info" in hparams and "_hparams_/experiment" in hparams
    start = hparams["_hparams_/session_start_info"].decode("latin-1")
    assert "data/name" in start and "loss/_target_" in start
    assert "test/acc_20_all" in hparams["_hparams_/experiment"].decode("latin-1")
    # 32-D descriptors: the embedding projector's files instead of a 3-D scatter.
    assert list((run / "tensorboard").rglob("projector_config.pbtxt"))


@pytest.mark.parametrize("channels", ["[rgb,depth]", "[rgb]"])
def test_export_bop_writes_full_6d_poses_from_gt_boxes(tmp_path, channels):
    """A colour+depth run (centre crops) and a colour run (box crops) trained on a rendered BOP
    fixture, exported in the BOP19 CSV format."""
    from tests.bop_fixture import write_bop

    root = tmp_path / "bop"
    root.mkdir()
    gt = write_bop(root, num_objects=2, frames=8)["gt"]
    run = train_cli(tmp_path / "run", tmp_path / "cache", [
        "data=linemod", f"data.root={root}", "data.min_visib=0.5", *TINY_REAL, "data.real_train_fraction=0.5",
        f"patch.channels={channels}",
        # Colour alone: 3 steps tell the two objects apart about as often as chance; 40 do.
        *([] if "depth" in channels else ["data.steps_per_epoch=40"])])
    m = evaluate_main([f"run_dir={run}", f"paths.cache_dir={tmp_path / 'cache'}", "export=bop", "subset=report"])
    csv_path = run / "eval" / "linemod" / "tripose_bop-test.csv"
    lines = csv_path.read_text().splitlines()
    assert lines[0] == "scene_id,im_id,obj_id,score,R,t,time"
    assert len(lines) - 1 == m["test/n"] == m["export/bop_rows"] and m["test/n"] >= 2
    truth = {(f, o): (R, t) for f, o, R, t in gt}
    matched = 0
    for line in lines[1:]:
        scene, im, obj, score, R, t, dt = line.split(",")
        R = np.array(R.split(), float).reshape(3, 3)
        t = np.array(t.split(), float)
        assert int(scene) == 1 and 0 < float(score) <= 1 and float(dt) > 0
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-5) and np.linalg.det(R) > 0
        assert int(obj) in {o for _, o, _, _ in gt}
        if (int(im), int(obj)) not in truth:  # the row names the recognised object; a 3-step model errs
            continue
        matched += 1
        _, t_true = truth[(int(im), int(obj))]
        # At the model origin, in mm. Depth: the surface depth plus the matched template's
        # offset, within the objects' radius (~5 cm) for a seconds-trained model. Colour: the
        # centre lies on the box centre's ray (a few degrees from the object's), at the distance
        # the matched template's box scale gives; that template's pose, and so its box, is only
        # roughly right after seconds of training (the GT-nearest template of level 2 alone is
        # off by up to 6% in depth here; test_crop.py checks the geometry to 1 cm), so the
        # distance is checked to 30%.
        t_true = t_true * 1000
        if "depth" in channels:
            assert np.linalg.norm(t - t_true) < 50, (t, t_true)
        else:
            ray = np.degrees(np.arccos(t @ t_true / np.linalg.norm(t) / np.linalg.norm(t_true)))
            assert ray < 4.0 and abs(np.linalg.norm(t) / np.linalg.norm(t_true) - 1) < 0.3, (t, t_true)
    assert matched >= (len(lines) - 1) / 2
    # BOP's errors over the same rows: a row of the wrong object is wrong at every threshold,
    # so no recall can exceed the share of rows that name the right object.
    assert m["test/bop/n"] == m["export/bop_rows"]
    for key in ("ar_mssd", "ar_mspd", "add_s_0.1d"):
        assert 0 <= m[f"test/bop/{key}"] <= matched / (len(lines) - 1) + 1e-9, key
    assert m["test/bop/ar_mssd_mspd"] == pytest.approx((m["test/bop/ar_mssd"] + m["test/bop/ar_mspd"]) / 2)
    # The fixed tune/report halves: every crop and every BOP target in one of them, each with its
    # figures, n and 95% interval, in the evaluation's and the training run's metrics.json.
    trained_m = json.loads((run / "metrics.json").read_text())
    saved = json.loads((run / "eval" / "linemod" / "metrics.json").read_text())
    for figures in (m, saved, trained_m):
        assert figures["tune/n"] + figures["report/n"] == figures["test/n"]
        for p in ("test", "tune", "report"):
            lo, hi = figures[f"{p}/classification_ci95"]
            assert 0 <= lo <= figures[f"{p}/classification"] <= hi <= 1
            assert f"{p}/acc_20_all_ci95" in figures and f"{p}/n_classified" in figures
    assert saved["tune/bop/n"] + saved["report/bop/n"] == saved["test/bop/n"]
    lo, hi = saved["report/bop/ar_mssd_ci95"]
    assert 0 <= lo <= saved["report/bop/ar_mssd"] <= hi <= 1
    # The targets scored, in BOP's format beside the CSV.
    targets = json.loads((run / "eval" / "linemod" / "targets.json").read_text())
    assert sum(t["inst_count"] for t in targets) == m["test/bop/n"]
    if "depth" in channels:  # depth puts translations within 5 cm: the loosest MSPD thresholds pass some
        assert m["test/bop/ar_mspd"] > 0
        return
    # The same boxes as a detector's file, plus a false positive of lower score in each frame:
    # every detection gets a row with the detector's score, and the greedy matching finds the
    # same estimates for the targets, so the recalls do not move.
    info = json.loads((root / "test" / "000001" / "scene_gt_info.json").read_text())
    scene_gt = json.loads((root / "test" / "000001" / "scene_gt.json").read_text())
    frames = {int(line.split(",")[1]) for line in lines[1:]}
    dets = []
    for f in sorted(frames):
        for g, gi in zip(scene_gt[str(f)], info[str(f)]):
            dets.append({"scene_id": 1, "image_id": f, "category_id": g["obj_id"], "bbox": gi["bbox_visib"], "score": 0.9})
            dets.append({"scene_id": 1, "image_id": f, "category_id": g["obj_id"], "bbox": [5, 5, 40, 40], "score": 0.1})
    # And one box almost wholly off the image, which the Predictor refuses: it costs its own row only.
    off = {**dets[0], "bbox": [-300, 5, 310, 40], "score": 0.05}
    path = tmp_path / "dets.json"
    path.write_text(json.dumps([*dets, off]))
    out = tmp_path / "with_dets"
    d = evaluate_main([f"run_dir={run}", f"paths.cache_dir={tmp_path / 'cache'}", "export=bop", f"detections={path}", f"out={out}"])
    rows = (out / "tripose_bop-test.csv").read_text().splitlines()[1:]
    assert len(rows) == len(dets) == d["export/bop_rows"] and {float(r.split(",")[3]) for r in rows} == {0.9, 0.1}
    assert d["test/bop/n"] == m["test/bop/n"]
    for key in ("ar_mssd", "ar_mspd", "add_s_0.1d"):
        assert d[f"test/bop/{key}"] >= m[f"test/bop/{key}"] - 1e-9, key
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps([{**dets[0], "category_id": 99}]))
    with pytest.raises(ValueError, match=r"bad.json: entry 0: category_id 99 is not an object of this dataset"):
        evaluate_main([f"run_dir={run}", f"paths.cache_dir={tmp_path / 'cache'}", "export=bop", f"detections={bad}", f"out={out}"])


def test_a_run_saved_before_a_module_moved_still_composes(trained, tmp_path):
    """Runs trained before the augment/ split saved ``tripose.augment.background.*`` targets: their
    configs are brought up to date when read (evaluate, predict, diagnose and resume all read them)."""
    import shutil

    from hydra.utils import instantiate

    from tripose.run.folders import MOVED_TARGETS

    run, cache = trained
    old = tmp_path / "old_run"
    shutil.copytree(run / ".hydra", old / ".hydra")
    saved = (old / ".hydra" / "config.yaml").read_text()
    assert "tripose.augment.noises.FractalNoise" in saved
    (old / ".hydra" / "config.yaml").write_text(saved.replace("tripose.augment.noises.FractalNoise",
                                                              "tripose.augment.background.FractalNoise"))
    cfg = compose_run(old, [f"paths.cache_dir={cache}"])
    assert cfg.noise._target_ == MOVED_TARGETS["tripose.augment.background.FractalNoise"]
    assert type(instantiate(cfg.noise)).__name__ == "FractalNoise"


def test_a_training_runs_test_scores_refined_and_coarse_poses(tmp_path):
    """test_poses=true: the run's test also estimates full 6D poses from the real frames' GT boxes,
    refined (retrieval.pose_refine=colour) and not, into <run>/poses and its metrics.json, with
    the gallery."""
    from tests.bop_fixture import write_bop

    root = tmp_path / "bop"
    root.mkdir()
    write_bop(root, num_objects=2, frames=8)
    run = train_cli(tmp_path / "run", tmp_path / "cache", [
        "data=linemod", f"data.root={root}", "data.min_visib=0.5", *TINY_REAL, "data.real_train_fraction=0.5",
        "patch.channels=[rgb]", "data.steps_per_epoch=10", "test_poses=true", "retrieval.pose_refine=colour"])
    m = json.loads((run / "metrics.json").read_text())
    for key in ("test/bop/ar_mspd", "test/bop_coarse/ar_mspd", "test/pose/acc_10_all", "test/pose_coarse/acc_10_all",
                "export/ms_per_detection", "export/refine_ms_per_detection"):
        assert key in m, key
    assert 0 <= m["test/bop/ar_mspd"] <= 1 and m["test/pose/n"] == m["test/n"]
    assert m["export/refine_ms_per_detection"] > 0  # refinement ran
    assert m["test/pose/acc_10_all_ci95"][0] <= m["test/pose/acc_10_all"] <= m["test/pose/acc_10_all_ci95"][1]
    assert (run / "poses" / "gallery.png").is_file() and (run / "poses" / "tripose_bop-test.csv").is_file()
