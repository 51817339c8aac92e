"""Retrieval: 10k queries against 10k / 100k / 1M 32-D templates (issue 5's target: 1M in <= 1 s
with recall@1 >= 0.99 against faiss flat).

Templates are synthetic but shaped like learned descriptors: objects far apart (the loss pushes
different objects beyond its margin), each object's templates along a smooth curve of poses
with small noise; a query is a template's descriptor plus noise, as a real view lies near its
nearest template. Times are medians after a warm-up (at 1M the exact searches run once, unwarmed);
index building is timed once, apart.

``python -m bench.retrieval [--sizes 10000,100000,1000000]``
"""
from __future__ import annotations

import argparse
import statistics
import time

import torch

from tripose.retrieval.index import HAVE_FAISS, Index


def descriptors(n: int, d: int = 32, per_object: int = 2000, seed: int = 0) -> torch.Tensor:
    """(n, d): objects at random centres, templates on a random smooth curve around each."""
    g = torch.Generator().manual_seed(seed)
    objects = -(-n // per_object)
    centres = torch.randn(objects, 1, d, generator=g) * 2.0
    # A pose curve: a few random Fourier components per object.
    s = torch.linspace(0, 2 * torch.pi, per_object)
    k = torch.arange(1, 4, dtype=torch.float32)
    amp = torch.randn(objects, 3, d, generator=g) * 0.5
    phase = torch.rand(objects, 3, 1, generator=g) * 2 * torch.pi
    curve = torch.einsum("okd,oks->osd", amp, torch.sin(k[None, :, None] * s[None, None, :] + phase))
    x = (centres + curve).reshape(-1, d)[:n]
    return (x + 0.02 * torch.randn(x.shape, generator=g)).contiguous()


def timed(fn, repeats: int, warmup: bool = True) -> tuple[float, object]:
    """Median seconds of ``repeats`` calls of ``fn`` (after one warm-up call unless told not to) and its last output."""
    out = fn() if warmup else None
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t)
    return statistics.median(ts), out


def main(sizes: tuple[int, ...] = (10_000, 100_000, 1_000_000), queries: int = 10_000) -> list[dict]:
    rows = []
    for n in sizes:
        db = descriptors(n)
        g = torch.Generator().manual_seed(1)
        pick = torch.randint(n, (queries,), generator=g)
        q = db[pick] + 0.05 * torch.randn(queries, db.shape[1], generator=g)
        reps = 3 if n <= 100_000 else 1
        # At 1M the exact searches take 7-14 s a call here: one call each, no warm-up (half a
        # minute of make bench saved; a warm-up's page faults are a rounding error on that).
        warm = n <= 100_000
        torch_index = Index(db, "torch")  # tripose's fallback: blocked matrix products
        t_bf, (_, brute) = timed(lambda: torch_index.search(q, 1), reps, warm)
        brute = brute[:, 0]
        if not HAVE_FAISS:
            rows.append({"templates": n, "method": "torch (blocked matmul)", "build_s": 0.0, "search_s": t_bf, "recall": 1.0})
            continue
        found = {}
        for kind, label in (("flat", "faiss flat"), ("ivf", "faiss IVF (nprobe 16)"), ("hnsw", "faiss HNSW (M 32, ef 128)")):
            t0 = time.perf_counter()
            index = Index(db, "faiss", kind)
            build = time.perf_counter() - t0
            t, (_, i) = timed(lambda: index.search(q, 1), reps, warm or kind != "flat")
            found[kind] = i[:, 0]
            rows.append({"templates": n, "method": label, "build_s": build, "search_s": t, "recall": None})
        # Recall against faiss flat (the reference). Brute force in torch is exact too, but
        # it rounds differently: it disagrees with flat on ~0.1% of queries, all near-ties.
        flat = found["flat"]
        for r, kind in zip(rows[-3:], ("flat", "ivf", "hnsw")):
            r["recall"] = float((found[kind] == flat).float().mean())
        rows.insert(len(rows) - 3, {"templates": n, "method": "torch (blocked matmul)", "build_s": 0.0, "search_s": t_bf,
                                    "recall": float((brute == flat).float().mean())})
    return rows


def report(rows: list[dict], queries: int = 10_000) -> str:
    lines = [f"{queries} queries, 32-D, 1-NN, {torch.get_num_threads()} threads", "",
             "| templates | method | build (s) | search (s) | queries/s | recall@1 vs faiss flat |", "|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['templates']:,} | {r['method']} | {r['build_s']:.1f} | {r['search_s']:.3f} | "
                     f"{queries / r['search_s']:,.0f} | {r['recall']:.4f} |")
    return "\n".join(lines)


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="10000,100000,1000000")
    a = ap.parse_args()
    print(report(main(tuple(int(s) for s in a.sizes.split(",")))))
