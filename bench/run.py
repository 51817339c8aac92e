"""``make bench``: runs the benchmarks, writes ``bench/results/*.json`` and ``docs/benchmarks.md``."""
from __future__ import annotations

import json
import statistics
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import torch

from bench import (
    batch_generation,
    detection_real,
    lmo_batch,
    lmo_recipe,
    memory,
    patches,
    predictor,
    rendering,
    retrieval,
    time_to_accuracy,
    training,
)
from bench.machine import cpu_and_cores
from tripose.data.atomic import write_text_atomic

ROOT = Path(__file__).resolve().parents[1]


def machine() -> str:
    """CPU model, cores, torch version and threads, for every figure's context."""
    return f"{cpu_and_cores()}, torch {torch.__version__}, {torch.get_num_threads()} threads"


def other_machines() -> list[dict]:
    """Earlier ``make bench`` results of other kinds of CPU kept in bench/results/benchmarks-*.json."""
    out = []
    for path in sorted((ROOT / "bench" / "results").glob("benchmarks-*.json")):
        try:
            out.append({"file": path.name, **json.loads(path.read_text())})
        except (OSError, json.JSONDecodeError):
            continue
    return out


def _verdict(ok: bool) -> str:
    return "**met**" if ok else "**NOT met**"


GPU_HOWTO = ("Measured by `make bench-gpu` (bench/gpu.py, sized for under 5 minutes; its CPU dry run here takes about 90 s) on a machine whose `python3` has torch "
             "with CUDA: the training step of both networks in bf16, CPU batch generation against that step, and the "
             "Predictor's network and search on the GPU. Where PyPI is out of reach there, `make gpu-wheels` (run where "
             "it is reachable) puts what batch generation needs besides torch and Lightning in `.whl/`. Its results "
             "(`bench/results/gpu.json`) appear here on the next `make bench`.")


NOTES = ROOT / "bench" / "notes.md"


def hand_notes() -> str:
    """bench/notes.md (figures measured outside ``make bench``) as a section of the generated
    page: its title becomes a ``##`` heading and its sections ``###`` ones, so a new ``make bench``
    keeps them instead of overwriting them."""
    if not NOTES.is_file():
        return ""
    lines = NOTES.read_text().strip().split("\n")
    out = ["## Measured by hand (`bench/notes.md`)" if i == 0 and ln.startswith("# ") else
           ("#" + ln if ln.startswith("## ") else ln) for i, ln in enumerate(lines)]
    return "\n".join(out)


def gpu_section() -> str:
    """The GPU figures of the last ``make bench-gpu`` (bench/results/gpu.json), else how to get them."""
    from bench import gpu

    path = ROOT / "bench" / "results" / "gpu.json"
    if path.is_file():
        return gpu.report(json.loads(path.read_text())) + "\n\n" + GPU_HOWTO
    return "## GPU\n\nNo GPU figures yet: no GPU machine has been at hand yet. " + GPU_HOWTO


@contextmanager
def timed(name: str, walls: dict[str, float]) -> Iterator[None]:
    """Times one part of ``make bench`` into ``walls[name]`` (seconds) and says so on stderr, so a
    user sees where the run is and the page can say where its minutes went."""
    print(f"[bench] {name} ...", file=sys.stderr, flush=True)
    t = time.perf_counter()
    yield
    walls[name] = time.perf_counter() - t
    print(f"[bench] {name}: {walls[name]:.0f} s", file=sys.stderr, flush=True)


def walls_report(walls: dict[str, float]) -> str:
    """The wall time of each part of ``make bench`` against its 15-minute target."""
    total = sum(walls.values())
    return "\n".join([
        "## Where `make bench` spends its time",
        f"Target: the whole run in <= 15 minutes. Measured {total / 60:.1f} min: {_verdict(total <= 15 * 60)}.", "",
        "| part | wall (s) |", "|---|---|", *(f"| {k} | {v:.0f} |" for k, v in walls.items())])


def main() -> None:
    sections, results, walls = [], {"machine": machine()}, {}
    # First, while this process is small: a child forked from a large parent starts with its pages.
    # --- memory ---------------------------------------------------------------------------------
    with timed("memory", walls):
        mem = memory.main()
    results["memory"] = mem
    mem_section = ["## Memory", f"Target: peak RSS of a LineMOD-sized preparation and training under 8 GiB. Measured "
                 f"{mem['peak_rss_gib']:.2f} GiB: {_verdict(mem['peak_rss_gib'] < 8)}.", memory.report(mem)]
    # --- batch generation (issue 3) ---------------------------------------------------------
    batch_sections = []
    with timed("batch generation", walls):
        # The target's channels get 20 calls a noise; the other two tables, which have no target,
        # 10 (each call is a batch and a step: half a second on a 2-core AVX2 CPU in fp32).
        for channels, repeats in ((("rgb", "depth"), 20), (("rgb", "depth", "normals"), 10), (("rgb",), 10)):
            rows = batch_generation.main(300, repeats, channels)
            results["batch_generation_" + "_".join(channels)] = rows
            batch_sections.append(batch_generation.report(rows, 300, channels, repeats))
        # The ratio swings by about a point from run to run here: two more fractal runs give its range.
        reps = [next(r for r in results["batch_generation_rgb_depth"] if r["noise"] == "fractal")["ratio"]]
        reps += [batch_generation.main(300, 20, ("rgb", "depth"), ("fractal",))[0]["ratio"] for _ in range(2)]
        parts = batch_generation.stages()
    results["batch_generation_fractal_ratio_runs"] = reps
    frac = statistics.median(reps)
    results["batch_generation_stages"] = parts
    top = sorted(parts, key=lambda r: -r["ms"])[:2]
    sections += ["## Online batch generation vs a training step",
                 f"Target: fractal batch generation for 300 triplets <= 15% of a step. Measured {100 * frac:.1f}% "
                 f"for `[rgb, depth]` (median of 3 runs: {', '.join(f'{100 * r:.1f}%' for r in reps)}): "
                 f"{_verdict(frac <= 0.15)}"
                 + "".join(f"; on {o['machine'].split(',')[0]} (`bench/results/{o['file']}`, an earlier run) "
                           f"{100 * statistics.median(o['batch_generation_fractal_ratio_runs']):.1f}%"
                           for o in other_machines() if o.get("batch_generation_fractal_ratio_runs")
                           and o.get("machine", "").split(",")[0] != results["machine"].split(",")[0])
                 + f". Every noise against the same 15% (issue 37), `[rgb, depth]`: "
                 f"{batch_generation.verdicts(results['batch_generation_rgb_depth'])}"
                 + ". Each figure is the median of 20 calls alternating with training steps, "
                 "so both see the same machine (this VM drifts by 20-30%). What bounds it now: "
                 + " and ".join(f"{r['stage'].split(' (')[0].split(',')[0]} ({r['ms']:.1f} ms)" for r in top) + "; see the stages. "
                 "The roll runs as OpenCV warps on uint8 colour (two threads were no faster inside a batch); the octaves are one "
                 "GEMM per octave and term plus one wide GEMM, in bfloat16 (`noise.gemm_dtype=auto`); noises drawn "
                 "from their parameters alone fill the planes without packing them. The noise is drawn fresh for "
                 "every background, as in the paper (`noise.bank` reuses octave fields but changed training).",
                 "Where the fractal batch's time goes (stages timed in turn, apart from the batch; the fill includes the noise):\n\n"
                 "| stage | ms |\n|---|---|\n" + "\n".join(f"| {r['stage']} | {r['ms']:.1f} |" for r in parts),
                 *batch_sections]
    with timed("the LM-O preset's batch", walls):
        lb_rows, lb = lmo_batch.preset_batches()
    results["lmo_batch"] = {"stages": lb_rows, **lb}
    sections += ["### The LM-O colour preset's batch",
                 "No target of its own: the preset's 100-triplet batch with every augmentation on (fractal fill, real "
                 "clutter, occluders, colour jitter, roll) against a bare step of its wide network, random stand-in sets "
                 "of the real sizes (`bench/lmo_batch.py`).", lmo_batch.report(lb_rows, lb)]
    # --- training step (issue 5) ------------------------------------------------------------
    with timed("training step", walls):
        tr = training.main()
    results["training"] = tr
    best = max(v["lightning_patches_per_s"] for v in tr.values())
    sections += ["## Training step: Lightning vs the bare network",
                 f"Target: >= 1,000 patches/s forward+backward at 300 triplets. Measured {best:,.0f} patches/s "
                 f"through Lightning: {_verdict(best >= 1000)}.", training.report(tr)]
    # --- rendering ----------------------------------------------------------------------------
    with timed("rendering", walls):
        rr = rendering.main()
    results["rendering"] = rr
    v128 = next(r["views_per_s"] for r in rr if r["size"] == 128)
    sections += ["## Rendering", f"Target: >= 300 views/s at 128 px. Measured {v128:.0f}: {_verdict(v128 >= 300)} "
                 "(pyrender on Mesa llvmpipe, the CPU rasteriser; one renderer reused, no 4x MSAA on top of the 2x "
                 "supersampling, `tripose/render/settings.py`). The set rows render and cut whole sets, with "
                 "`render_workers` processes (their start-up included).", rendering.report(rr)]
    # --- patches and normals ------------------------------------------------------------------
    with timed("patches and normals", walls):
        pa = patches.main()
    results["patches"] = pa
    sections += ["## Patch extraction and normals", "No target. Extraction converts and re-measures only the source "
                 "pixels under the cube's window; the per-step normals cost is part of the `[rgb, depth, normals]` "
                 "batch figures above.", patches.report(pa)]
    # --- retrieval ----------------------------------------------------------------------------
    with timed("retrieval", walls):
        rt = retrieval.main()
    results["retrieval"] = rt
    big = [r for r in rt if r["templates"] == 1_000_000 and not r["method"].startswith("torch") and r["method"] != "faiss flat"]
    ok = [r for r in big if r["search_s"] <= 1.0 and r["recall"] >= 0.99]
    sections += ["## Retrieval",
                 "Target: 10k queries over 1M templates in <= 1 s with recall@1 >= 0.99 against faiss flat. "
                 + ("Met by " + ", ".join(f"{r['method']} ({r['search_s']:.2f} s, recall {r['recall']:.3f})" for r in ok)
                    if ok else "NOT met: " + ", ".join(f"{r['method']} {r['search_s']:.2f} s, recall {r['recall']:.3f}" for r in big))
                 + ".", retrieval.report(rt)]
    # --- predictor ----------------------------------------------------------------------------
    with timed("predictor", walls):
        pr = predictor.main()
    results["predictor"] = pr
    pbest = max(pr["batched_patches_per_s"], pr.get("batched_patches_per_s_bf16", 0.0))
    sections += ["## Predictor", f"Target: >= 2,000 patches/s batched. Measured {pbest:,.0f}: {_verdict(pbest >= 2000)}.",
                 predictor.report(pr)]
    with timed("detection on real frames", walls):
        dr = detection_real.main()
    results["detection_real"] = dr
    sections += ["### One detection on real LM-O frames",
                 f"Target: <= {detection_real.TARGET_MS} ms median per detection (issue 17: 100x OpenCV LINE-2D's ~650 ms "
                 "per query over the same templates). Issue 17's 23.9 ms median was measured before box crops existed: "
                 "the colour-only Predictor then tried five template extents for the distance and 2-4 cut-and-match "
                 "rounds per detection (the `centre` path, still used by centre-crop runs); a box-crop run takes one cut "
                 "and one match, and the answer's alternatives are converted in one batch.", detection_real.report(dr)]
    # --- time to accuracy -------------------------------------------------------------------
    with timed("time to accuracy", walls):
        ta = time_to_accuracy.main()
    results["time_to_accuracy"] = ta
    text, ok = time_to_accuracy.verdict(ta)
    target = "target <= 1/3: " + ("no verdict" if ok is None else _verdict(ok))
    sections += ["## Time to accuracy (toy objects, 32-D, validation classification)",
                 f"{text} {target}. Both runs share one schedule (cosine over 40 epochs) and stop at the level; "
                 "static may run three times dynamic's epochs, which settles the target without running it to its "
                 "end. Other seeds, and static run to the end: `docs/time-to-accuracy.md`.",
                 time_to_accuracy.report(ta)]
    fig = time_to_accuracy.plot({f"{r['config']} seed {r['seed']}": Path(r["run_dir"]) for r in ta},
                                ROOT / "docs" / "figures" / "time_to_accuracy_bench.png")
    sections[-1] += f"\n\n![validation classification per epoch]({fig.relative_to(ROOT / 'docs')})"
    sections += mem_section
    results["wall_s"] = walls
    sections.append(walls_report(walls))
    # --- GPU ----------------------------------------------------------------------------------
    sections.append(lmo_recipe.section())  # recorded by `python -m bench.lmo_recipe` (an hour: not run here)
    sections += [s for s in (hand_notes(),) if s]
    sections.append(gpu_section())
    write_text_atomic(ROOT / "bench" / "results" / "benchmarks.json", json.dumps(results, indent=2))
    doc = "\n\n".join(
        ["# Benchmarks", "Written by `make bench` (medians after warm-up calls; the process keeps freed memory for reuse "
         f"as training does, `tripose/run/runtime.py`). Machine: {results['machine']}.", *sections]
    )
    write_text_atomic(ROOT / "docs" / "benchmarks.md", doc + "\n")
    print(doc)


if __name__ == "__main__":
    main()
