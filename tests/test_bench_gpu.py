"""The GPU check's code runs here on the CPU (a dry run: the same functions, no figures kept), the
LM-O batch bench builds and times its stages, and the reports render what was measured."""
from __future__ import annotations

import json

import torch

from bench import gpu, lmo_recipe


def test_gpu_check_functions_run_on_the_cpu_and_report():
    cpu = torch.device("cpu")
    steps = gpu.training_step(cpu, batch=4, repeats=2)
    assert [s["network"].split()[0].rstrip(",") for s in steps] == ["paper", "wide"]
    assert all(s["ms"] > 0 and s["patches_per_s"] == 3 * 4 / s["ms"] * 1e3 for s in steps)
    pred = gpu.predictor(cpu, templates=600, detections=3, repeats=2)
    assert pred["templates"] == 600 and pred["per_detection_ms"] == pred["batch_ms"] / 3
    r = {"device_name": "cpu", "torch": torch.__version__, "training_step": steps, "predictor": pred,
         "batch_generation": {"measured": True, "ms": 40.0, "threads": 2}}
    text = gpu.report(r)
    wide = steps[1]["ms"]
    assert f"{100 * 40.0 / (40.0 + wide):.0f}% of a step" in text and "600 templates" in text
    r["batch_generation"] = {"measured": False, "why": "ModuleNotFoundError: No module named 'kornia'"}
    assert "not measured here (ModuleNotFoundError" in gpu.report(r)


def test_lmo_recipe_section_gives_the_verdict_against_30_minutes():
    r = {"commit": "abc1234", "wall_s": 2900.0, "prepare_s": 300.0, "fit_s": 2600.0, "epochs": 150.0,
         "test/classification": 0.9, "test/acc_10": 0.1, "test/acc_20": 0.5, "test/acc_40": 0.8, "test/acc_20_all": 0.45,
         "test/mean_angle_err": 35.0}
    text = lmo_recipe.report(r)
    assert "`lmo_colour` **NOT met** (48.3 min)" in text and "| 0.900 | 0.500 | 0.450 |" in text
    assert "**met**" in lmo_recipe.report({**r, "wall_s": 1700.0})
    assert "(150 epochs)" in text and "(2 networks x 80 epochs)" in lmo_recipe.report({**r, "epochs": 80.0, "networks": 2.0})
    # Several presets: one row and one verdict each, each row naming its machine.
    both = lmo_recipe.report(r, {**r, "experiment": "lmo_synthetic", "machine": "AMD EPYC, 2 cores", "wall_s": 3300.0,
                                 "note": "early stopping"})
    assert "`lmo_colour` **NOT met** (48.3 min); `lmo_synthetic` **NOT met** (55.0 min)" in both
    assert "| `+experiment=lmo_synthetic` (150 epochs), abc1234, AMD EPYC, 2 cores | 55.0 min |" in both
    assert "`lmo_synthetic`: early stopping" in both


def test_lmo_recipe_records_each_preset_in_its_own_file(tmp_path, monkeypatch):
    monkeypatch.setattr(lmo_recipe, "RESULT", tmp_path / "lmo_recipe.json")
    run = tmp_path / "run"
    run.mkdir()
    m = {"time/prepare_s": 600.0, "time/fit_s": 2400.0, "train/epochs": 65.0, **{k: 0.5 for k in lmo_recipe.KEYS}}
    (run / "metrics.json").write_text(json.dumps(m))
    lmo_recipe.record(run, 3100.0, "abc1234", experiment="lmo_synthetic")
    assert not (tmp_path / "lmo_recipe.json").exists()
    saved = json.loads((tmp_path / "lmo_recipe-lmo_synthetic.json").read_text())
    assert saved["experiment"] == "lmo_synthetic" and saved["fit_s"] == 2400.0 and "cores" in saved["machine"]
    lmo_recipe.record(run, 2000.0, "abc1234")
    text = lmo_recipe.section()
    assert text.index("`+experiment=lmo_colour`") < text.index("`+experiment=lmo_synthetic`")  # the preset first


def test_lmo_batch_bench_times_the_presets_stages():
    """bench.lmo_batch builds the LM-O colour preset's augmentations from its config (100
    triplets, occluders and clutter on) and reports each stage and the batch / step share."""
    from bench import lmo_batch

    rows, whole = lmo_batch.preset_batches(repeats=1)
    assert whole["triplets"] == 100 and whole["batch_ms"] > 0 and whole["step_ms"] > 0
    assert whole["ratio"] == whole["batch_ms"] / whole["step_ms"]
    names = [r["stage"] for r in rows]
    assert any("occluders" in n for n in names) and any("real clutter" in n for n in names)
    assert "FractalNoise" in " ".join(names) and all(r["ms"] > 0 for r in rows)
    text = lmo_batch.report(rows, whole)
    assert f"{100 * whole['ratio']:.1f}%" in text and text.count("\n| ") == len(rows) + 1


def test_make_bench_keeps_the_figures_measured_by_hand(tmp_path, monkeypatch):
    """bench/notes.md joins the generated page with its headings one level down: a new make bench
    writes it again instead of dropping what no bench module measures."""
    from bench import run

    assert run.NOTES.is_file() and "## Rendering" in run.NOTES.read_text()
    notes = tmp_path / "notes.md"
    notes.write_text("# Benchmarks measured by hand\n\nintro\n\n## Rendering\n\n| a | b |\n")
    monkeypatch.setattr(run, "NOTES", notes)
    text = run.hand_notes()
    assert text.splitlines()[0] == "## Measured by hand (`bench/notes.md`)" and "\n### Rendering\n" in text
    assert "intro" in text and "| a | b |" in text
    monkeypatch.setattr(run, "NOTES", tmp_path / "none.md")
    assert run.hand_notes() == ""


def test_make_bench_times_its_parts_against_its_15_minutes(capsys):
    """Each part's wall time goes to stderr as it ends and into a table with the total's verdict."""
    import time

    from bench import run

    walls: dict[str, float] = {}
    with run.timed("a part", walls):
        time.sleep(0.05)
    assert 0.05 <= walls["a part"] < 5 and "[bench] a part: 0 s" in capsys.readouterr().err
    assert "Measured 14.0 min: **met**" in run.walls_report({"x": 600.0, "y": 240.0})
    text = run.walls_report({"x": 600.0, "y": 301.0})
    assert "Measured 15.0 min: **NOT met**" in text and "| y | 301 |" in text


def test_detection_bench_matches_as_each_preset_is_configured():
    from bench import detection_real

    members, colour = detection_real.preset_matching("lmo_colour")
    assert members == 1 and colour["verify"] == "edges" and not colour["refine"] and colour["inplane_tta"] == ()
    members, pair = detection_real.preset_matching("lmo_colour_long")
    assert members == 2 and pair["verify"] is None and pair["inplane_tta"] == (-7.5, 7.5)
    assert detection_real.describe(1, colour) == (
        f"one network, k=10, gate {colour['aspect_tol']:g}, gradient verification of {colour['verify_k']} templates x 5 rolls "
        "x 9 offsets")
    # The report gives each preset measured its two rows, named by the preset and its matching.
    r = {"detections": 3, "frames": 1, "templates": 10, "precision": "fp32", "one_median_ms": 7.0, "one_p90_ms": 8.0,
         "frame_batched_median_ms": 1.0, "frame_batched_p90_ms": 2.0, "matching": {"lmo_colour": "words"},
         "lmo_colour_one_median_ms": 9.5, "lmo_colour_one_p90_ms": 9.9, "lmo_colour_frame_batched_median_ms": 4.25,
         "lmo_colour_frame_batched_p90_ms": 5.0}
    text = detection_real.report(r)
    assert "| <= 6.5 ms median | NOT met |" in text
    assert "| `lmo_colour`'s matching (words), one detection per call | 9.50 | 9.90 |" in text
    assert "| `lmo_colour`'s matching, a frame's detections in one call, per detection | 4.25 | 5.00 |" in text
    assert "lmo_synthetic" not in text and "start-up" not in text


def test_training_bench_times_bf16_only_where_the_cpu_runs_it(monkeypatch):
    from bench import training

    monkeypatch.setattr(training, "cpu_has_bf16", lambda: False)
    assert training.precisions() == ("32-true",)
    row = {"lightning_ms": 500.0, "bare_ms": 450.0, "lightning_patches_per_s": 1800.0, "bare_patches_per_s": 2000.0,
           "overhead": 1.11}
    text = training.report({"32-true": row})
    assert "| 32-true | 500 | 1,800 | 450 | 2,000 | 1.11 |" in text and "bf16-mixed: not timed" in text
    monkeypatch.setattr(training, "cpu_has_bf16", lambda: True)
    assert training.precisions() == ("bf16-mixed", "32-true")
    assert "not timed" not in training.report({"bf16-mixed": row, "32-true": row})


def test_predictor_bench_report_puts_each_figure_in_its_precision():
    from bench import predictor

    fp32 = {"bf16": False, "batched_patches_per_s": 3739.0, "single_patch_ms": 1.1, "image_detection_ms": 15.9,
            "image_detection_box_ms": 8.1}
    text = predictor.report(fp32)
    assert "| 3,739 | not timed (no bf16 units) |" in text and "| one patch: latency (ms) | 1.10 | - |" in text
    assert "(crop, rounds, pose): ms | 15.9 | |" in text and "(one cut, one match): ms | 8.1 | |" in text
    both = {**fp32, "bf16": True, "batched_patches_per_s_bf16": 9426.0, "single_patch_ms_bf16": 0.96}
    text = predictor.report(both)
    assert "| 3,739 | 9,426 |" in text and "(crop, rounds, pose): ms | | 15.9 |" in text


def test_machine_names_the_units_its_figures_depend_on():
    from bench.machine import cpu_model

    def info(flags: str) -> str:
        return f"processor\t: 0\nmodel name\t: AMD EPYC\nflags\t\t: fpu sse2 {flags}\n\nprocessor\t: 1\nmodel name\t: AMD EPYC\n"

    assert cpu_model(info("avx avx2 fma")) == "AMD EPYC (AVX2 only)"
    assert cpu_model(info("avx2 avx512f avx512_bf16")) == "AMD EPYC with AVX-512"
    assert cpu_model(info("avx2 avx512f amx_bf16 amx_tile")) == "AMD EPYC with AMX"
    assert cpu_model(info("sse4_2")) == "AMD EPYC"
