"""Timing helpers shared by the benchmarks: medians after a warm-up call."""
from __future__ import annotations

import statistics
import time
from collections.abc import Callable

import torch


def median_time(fn: Callable[[], object], repeats: int, warmup: int = 1, sync: Callable[[], None] | None = None) -> float:
    """Median seconds of ``repeats`` calls of ``fn`` after ``warmup`` calls; ``sync`` (e.g.
    ``torch.cuda.synchronize``) runs before each clock read, so asynchronous work is counted."""
    return interleaved_times([fn], repeats, warmup, sync)[0]


def interleaved_times(fns: list[Callable[[], object]], repeats: int, warmup: int = 1,
                      sync: Callable[[], None] | None = None) -> list[float]:
    """Median seconds of each of ``fns``, called in turn ``repeats`` times after ``warmup`` rounds,
    so that all see the same machine (this VM's speed drifts over tens of seconds)."""
    sync = sync or (lambda: None)
    for _ in range(warmup):
        for fn in fns:
            fn()
    ts: list[list[float]] = [[] for _ in fns]
    for _ in range(repeats):
        for fn, out in zip(fns, ts):
            sync()
            t = time.perf_counter()
            fn()
            sync()
            out.append(time.perf_counter() - t)
    return [statistics.median(t) for t in ts]


def bare_step(net: torch.nn.Module, loss, opt: torch.optim.Optimizer, x: dict, bf16: bool = True,
              device_type: str = "cpu") -> Callable[[], None]:
    """One training step on batch ``x`` without Lightning: forward (bf16 autocast on
    ``device_type`` when ``bf16``), triplet + pair loss, backward, optimiser step."""

    def step() -> None:
        with torch.autocast(device_type, dtype=torch.bfloat16, enabled=bf16):
            f = net(x["x"]).float()
        fa, fp, fk = f.chunk(3)
        out = loss(fa, fp, fk, x["q_anchor"], x["q_pusher"], x["obj_anchor"], x["obj_pusher"])
        opt.zero_grad()
        out["loss"].backward()
        opt.step()

    return step
