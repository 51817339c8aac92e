"""Timing helpers shared by the benchmarks: medians after a warm-up call."""
from __future__ import annotations

import statistics
import time
from collections.abc import Callable

import torch


def median_time(fn: Callable[[], object], repeats: int) -> float:
    """Median seconds of ``repeats`` calls of ``fn`` after one warm-up call."""
    return interleaved_times([fn], repeats)[0]


def interleaved_times(fns: list[Callable[[], object]], repeats: int) -> list[float]:
    """Median seconds of each of ``fns``, called in turn ``repeats`` times after a warm-up round,
    so that all see the same machine (this VM's speed drifts over tens of seconds)."""
    for fn in fns:
        fn()
    ts: list[list[float]] = [[] for _ in fns]
    for _ in range(repeats):
        for fn, out in zip(fns, ts):
            t = time.perf_counter()
            fn()
            out.append(time.perf_counter() - t)
    return [statistics.median(t) for t in ts]


def bare_step(net: torch.nn.Module, loss, opt: torch.optim.Optimizer, x: dict, bf16: bool = True) -> Callable[[], None]:
    """One training step on batch ``x`` without Lightning: forward (CPU bf16 autocast when
    ``bf16``), triplet + pair loss, backward, optimiser step."""

    def step() -> None:
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            f = net(x["x"]).float()
        fa, fp, fk = f.chunk(3)
        out = loss(fa, fp, fk, x["q_anchor"], x["q_pusher"], x["obj_anchor"], x["obj_pusher"])
        opt.zero_grad()
        out["loss"].backward()
        opt.step()

    return step
