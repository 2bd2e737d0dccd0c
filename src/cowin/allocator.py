"""Keep freed memory in the process between scans: glibc's malloc thresholds (issue 11, item 2).

PyTorch's CPU tensors come from ``malloc``. glibc serves a block above its mmap threshold (128 KiB
at start, raised as such blocks are freed, at most 32 MiB) with fresh pages from the kernel, and
hands the free top of its heap back once it passes the trim threshold. So each scan's BEV-sized
buffers (a 176 x 200 plane of 48 fp32 channels is 6.8 MB) are faulted in and zeroed by the kernel
again on every forward. `keep_freed_memory` sets both thresholds high, so the next scan reuses the
pages of the last one; `benchmarks/bench_allocator.py` measures what it gives against glibc's
defaults. What it costs: freed memory stays with the process (its RSS keeps the peak of a scan).

The inference commands (``cowin predict``, ``cowin demo``, ``cowin evaluate checkpoint``) call it;
training does not (its step was no faster with it: README, Benchmarks). ``COWIN_MALLOC=system``
keeps glibc's defaults. Only glibc has these settings: elsewhere (macOS, Windows, musl) it does
nothing.
"""

import ctypes
import os
import platform

from cowin.errors import ConfigError

ENV = "COWIN_MALLOC"
MODES = ("keep", "system")
# mallopt's parameter numbers (glibc's malloc.h)
M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3
MMAP_THRESHOLD = 32 * 2**20  # the largest glibc accepts on 64-bit (HEAP_MAX_SIZE / 2)
TRIM_THRESHOLD = 2**30  # free heap top kept before any is handed back: a scan's peak fits


def malloc_mode() -> str:
    """``COWIN_MALLOC``: ``keep`` (the default) or ``system``; anything else is a `ConfigError`."""
    mode = os.environ.get(ENV, "keep").strip().lower() or "keep"
    if mode not in MODES:
        raise ConfigError(f"{ENV} must be one of {', '.join(MODES)}, got {os.environ[ENV]!r}")
    return mode


def _glibc() -> ctypes.CDLL | None:
    if platform.system() != "Linux" or platform.libc_ver()[0] != "glibc":
        return None
    try:
        libc = ctypes.CDLL("libc.so.6")
        libc.mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
        return libc
    except (OSError, AttributeError):
        return None


def keep_freed_memory() -> bool:
    """Raise glibc's mmap and trim thresholds for this process; True when they were set.

    Process-wide and not undone: call it once, before the first scan, in a process that runs
    inference (the Python API leaves the choice to its caller)."""
    if malloc_mode() == "system":
        return False
    libc = _glibc()
    if libc is None:
        return False
    # both calls return 1 on success, 0 when glibc refuses the value
    mmap_set = libc.mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD) == 1
    return libc.mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD) == 1 and mmap_set
