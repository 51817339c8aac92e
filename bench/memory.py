"""Peak resident memory of a LineMOD-sized preparation and training (issue 5: under 8 GiB).

LineMOD-sized: 15 objects with the default grids (623 templates and 2,359 training views
each, plus the validation and test views), so ~45k rendered patches, then training at the
issue's 300-triplet batch. Toy objects stand in for the LineMOD meshes so that the figure does
not depend on ../shared/data; the sets are cached in .cache/tripose after the first run (about
3 minutes of rendering). The peak RSS is that one child's, from ``wait4`` (``RUSAGE_CHILDREN``
would report the largest of every child this process ever waited for).

``python -m bench.memory``
"""
from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main(objects: int = 15, steps: int = 20) -> dict:
    out = Path(tempfile.mkdtemp(prefix="tripose-mem-"))
    cmd = [sys.executable, "-m", "tripose.train", f"data.num_objects={objects}", "data.batch_size=300",
           f"data.steps_per_epoch={steps}", "trainer.max_epochs=1", "trainer.enable_progress_bar=false",
           f"paths.cache_dir={ROOT / '.cache' / 'tripose'}", f"hydra.run.dir={out}"]
    wall, peak = peak_rss(cmd)
    return {"objects": objects, "steps": steps, "peak_rss_gib": peak, "wall_s": wall}


def peak_rss(cmd: list[str]) -> tuple[float, float]:
    """Runs ``cmd`` in the project root; returns (wall seconds, the child's peak RSS in GiB)."""
    t = time.perf_counter()
    # stderr to a file, not a pipe: nothing reads a pipe during wait4, and a preparation's progress
    # bars filled one (64 KB) and blocked the child for good.
    with tempfile.TemporaryFile() as log:
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=log,
                                env={**os.environ, "TQDM_DISABLE": "1"})
        _, status, usage = os.wait4(proc.pid, 0)
        proc.returncode = os.waitstatus_to_exitcode(status)
        log.seek(0)
        err = log.read().decode(errors="replace")
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({proc.returncode}): {err[-2000:]}")
    return time.perf_counter() - t, usage.ru_maxrss / 2**20  # ru_maxrss is in KiB on Linux


def report(r: dict) -> str:
    return (f"| objects | training steps (300 triplets) | peak RSS (GiB) | wall (s) |\n|---|---|---|---|\n"
            f"| {r['objects']} | {r['steps']} | {r['peak_rss_gib']:.2f} | {r['wall_s']:.0f} |")


if __name__ == "__main__":
    print(report(main()))
