"""Process-wide settings for the CPU hot loop, applied once by the entry points.

Every training step allocates tensors of tens of MB (a 300-triplet batch of 4 planes is 59 MB,
and the network's activations are of that order). glibc serves blocks above its mmap threshold
(at most 32 MB, adjusted dynamically) with fresh ``mmap`` pages and returns them on free, so
every step pays the kernel's first-touch page faults again: about 17 ms for one 59 MB buffer
on this 2-core machine, against 1 ms to fill a reused one (measured, docs/benchmarks.md).
Raising the mmap and trim thresholds keeps freed blocks in the heap for the next step.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import sys

import torch

# mallopt(3) parameter numbers (malloc.h).
_M_TRIM_THRESHOLD, _M_TOP_PAD, _M_MMAP_THRESHOLD = -1, -2, -3

_applied = False


def keep_freed_memory(mmap_threshold: int = 256 << 20, trim_threshold: int = 512 << 20) -> bool:
    """Makes glibc keep freed blocks up to ``mmap_threshold`` bytes for reuse.

    Up to ``trim_threshold`` bytes of freed memory may stay mapped in the process (resident
    size grows by at most that). A no-op returning False off Linux/glibc, where the allocator
    is a different one; idempotent.
    """
    global _applied
    if _applied:
        return True
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # musl and others have no mallopt
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    # The top pad matters as much as the thresholds: with glibc's 128 kB default the freed
    # blocks were still unmapped between steps here (59 MB: 12 ms with it, 2.7 ms with 1 MB).
    settings = ((_M_MMAP_THRESHOLD, mmap_threshold), (_M_TRIM_THRESHOLD, trim_threshold), (_M_TOP_PAD, 1 << 20))
    _applied = all(mallopt(k, v) == 1 for k, v in settings)
    return _applied


def release_freed_memory() -> bool:
    """Hands the heap's freed memory back to the system (``malloc_trim(0)``), once a one-off
    phase is over.

    :func:`keep_freed_memory` keeps freed blocks mapped for the training steps to reuse, so the
    preparation's temporaries (rendered chunks, the pieces of a set before it is joined) would
    otherwise stay resident through the whole run: a 15-object preparation in two render
    workers peaked at 3.9 GiB against 3.0 in one. Returns False where glibc is not the allocator.
    """
    if not sys.platform.startswith("linux"):
        return False
    try:
        trim = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6").malloc_trim
    except (OSError, AttributeError):
        return False
    trim.argtypes, trim.restype = [ctypes.c_size_t], ctypes.c_int
    trim(0)
    return True


def resolve_device(name: str = "auto") -> torch.device:
    """The torch device of a ``device=`` key: ``auto`` (CUDA when torch sees a GPU, else the
    CPU), ``cpu``, ``cuda`` or ``cuda:<n>``.

    Raises:
        ValueError: an unknown name, or CUDA asked for where torch sees none.
    """
    name = str(name).strip().lower()
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cpu":
        return torch.device("cpu")
    if name == "cuda" or name.startswith("cuda:"):
        if not torch.cuda.is_available():
            raise ValueError(f"device={name}, but torch {torch.__version__} sees no CUDA device (a CPU build, or no GPU): "
                             "use device=cpu or device=auto")
        return torch.device(name)
    raise ValueError(f"device must be auto, cpu, cuda or cuda:<n>, got {name!r}")
