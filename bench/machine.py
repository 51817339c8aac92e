"""What a benchmark figure depends on: the CPU's model (and its bf16 matrix units) and core count."""
from __future__ import annotations

import os
import platform
from pathlib import Path


def cpu_model() -> str:
    """The CPU's model name from /proc/cpuinfo, with " with AMX" where it has AMX (bf16 matrix
    units, which speed the network's step more than batch generation)."""
    cpu = platform.processor() or "unknown CPU"
    try:
        info = Path("/proc/cpuinfo").read_text()
    except OSError:
        return cpu
    for line in info.splitlines():
        if line.startswith("model name"):
            cpu = line.split(":", 1)[1].strip()
            break
    return f"{cpu} with AMX" if "amx_bf16" in info else cpu


def cpu_and_cores() -> str:
    """``<model>, <n> cores``."""
    return f"{cpu_model()}, {os.cpu_count()} cores"
