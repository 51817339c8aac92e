"""``make bench``: runs the benchmarks, writes ``bench/results/*.json`` and ``docs/benchmarks.md``."""
from __future__ import annotations

import json
import os
import platform
from pathlib import Path

import torch

from bench import batch_generation
from tripose.io import write_text_atomic

ROOT = Path(__file__).resolve().parents[1]


def machine() -> str:
    """CPU model, cores, torch version and threads, for every figure's context."""
    cpu = platform.processor() or "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} cores, torch {torch.__version__}, {torch.get_num_threads()} threads"


def main() -> None:
    sections, results = [], {"machine": machine()}
    for channels in (("rgb", "depth"), ("rgb", "depth", "normals"), ("rgb",)):
        rows = batch_generation.main(300, 20, channels)
        results["batch_generation_" + "_".join(channels)] = rows
        sections.append(batch_generation.report(rows, 300, channels))
    frac = next(r for r in results["batch_generation_rgb_depth"] if r["noise"] == "fractal")["ratio"]
    verdict = "met" if frac <= 0.15 else "NOT met"
    parts = batch_generation.stages()
    results["batch_generation_stages"] = parts
    write_text_atomic(ROOT / "bench" / "results" / "batch_generation.json", json.dumps(results, indent=2))
    sections.insert(0, f"Target (issue 3): fractal batch generation for 300 triplets <= 15% of a step. Measured "
                       f"{100 * frac:.1f}% for `[rgb, depth]`: {verdict}. Each figure is the median of 20 calls "
                       "alternating with training steps, so both see the same machine (this VM drifts by 20-30%).")
    sections.insert(1, "Where the fractal batch's time goes (stages measured separately; the fill includes the "
                       "noise):\n\n| stage | ms |\n|---|---|\n" + "\n".join(f"| {r['stage']} | {r['ms']:.1f} |" for r in parts))
    doc = "\n\n".join(
        ["# Benchmarks", f"Written by `make bench` (medians of 20 repeats after two warm-up calls; the process keeps freed memory for reuse as training does, `tripose/runtime.py`). Machine: {results['machine']}.",
         "## Online batch generation vs a training step", *sections]
    )
    write_text_atomic(ROOT / "docs" / "benchmarks.md", doc + "\n")
    print(doc)


if __name__ == "__main__":
    main()
