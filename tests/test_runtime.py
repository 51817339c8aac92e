"""The allocator setting that keeps freed blocks for the next training step."""
from __future__ import annotations

import subprocess
import sys

import pytest

# A child process, so that the setting does not leak into the other tests' allocator. It frees a
# 59 MB tensor (a 300-triplet batch; above glibc's default mmap threshold) and reports how much
# freed memory the heap kept (mallinfo2's fordblks).
_PROBE = """
import ctypes, torch
from tripose.run.runtime import keep_freed_memory
class Info(ctypes.Structure):
    _fields_ = [(n, ctypes.c_size_t) for n in
                ("arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks", "fsmblks", "uordblks", "fordblks", "keepcost")]
libc = ctypes.CDLL("libc.so.6")
libc.mallinfo2.restype = Info
if {apply}:
    assert keep_freed_memory() and keep_freed_memory()  # idempotent
x = torch.empty(900, 4, 64, 64).fill_(1)
del x
print(libc.mallinfo2().fordblks)
"""


def _kept_after_free(apply: bool) -> int:
    out = subprocess.run([sys.executable, "-c", _PROBE.format(apply=apply)], capture_output=True, text=True)
    if out.returncode != 0 and "mallinfo2" in out.stderr:
        pytest.skip("no glibc mallinfo2 here")
    assert out.returncode == 0, out.stderr
    return int(out.stdout.strip())


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc mallopt")
def test_freed_batch_buffers_stay_in_the_heap_for_reuse():
    size = 900 * 4 * 64 * 64 * 4
    assert _kept_after_free(False) < size  # default: unmapped on free, faulted in again next step
    assert _kept_after_free(True) >= size


_TRIM_PROBE = """
import os, torch
from tripose.run.runtime import keep_freed_memory, release_freed_memory
def rss():
    return int(open("/proc/self/statm").read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
assert keep_freed_memory()
x = torch.empty(900, 4, 64, 64).fill_(1)
del x
kept = rss()
assert release_freed_memory()
print(kept - rss())
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc malloc_trim")
def test_release_hands_the_kept_blocks_back_after_the_preparation():
    out = subprocess.run([sys.executable, "-c", _TRIM_PROBE], capture_output=True, text=True, check=False)
    assert out.returncode == 0, out.stderr
    size = 900 * 4 * 64 * 64 * 4
    assert int(out.stdout.strip()) > 0.9 * size  # the freed 59 MB leave the resident set


def test_device_names():
    import torch

    from tripose.run.runtime import resolve_device

    assert resolve_device("cpu") == torch.device("cpu")
    assert resolve_device("auto").type == ("cuda" if torch.cuda.is_available() else "cpu")
    with pytest.raises(ValueError, match="device must be auto, cpu, cuda or cuda:<n>, got 'gpu'"):
        resolve_device("gpu")
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="device=cuda, but torch .* sees no CUDA device"):
            resolve_device("cuda")
