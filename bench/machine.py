"""What a benchmark figure depends on: the CPU's model, its vector and bf16 units, and core count."""
from __future__ import annotations

import os
import platform
from pathlib import Path


def cpu_model(info: str | None = None) -> str:
    """The CPU's model name from /proc/cpuinfo (or ``info``, its text), with the widest units it
    has: " with AMX" (bf16 matrix units, which speed the network's step more than batch
    generation), " with AVX-512", or " (AVX2 only)", where oneDNN emulates bf16 and the trainer
    runs fp32. One model name covers several kinds (an "AMD EPYC" VM may have AVX-512 or not),
    and their figures differ by 2x or more."""
    cpu = platform.processor() or "unknown CPU"
    if info is None:
        try:
            info = Path("/proc/cpuinfo").read_text()
        except OSError:
            return cpu
    lines = info.splitlines()
    cpu = next((ln.split(":", 1)[1].strip() for ln in lines if ln.startswith("model name")), cpu)
    flags = next((set(ln.split(":", 1)[1].split()) for ln in lines if ln.startswith("flags")), set())
    if "amx_bf16" in flags:
        return f"{cpu} with AMX"
    if "avx512f" in flags:
        return f"{cpu} with AVX-512"
    return f"{cpu} (AVX2 only)" if "avx2" in flags else cpu


def cpu_and_cores() -> str:
    """``<model>, <n> cores``."""
    return f"{cpu_model()}, {os.cpu_count()} cores"
