"""Keep freed memory for reuse: glibc malloc settings for rendering work.

A render allocates and frees the same few large buffers over and over (FFT
batches, spectra, crops of a few MB each). glibc returns such blocks to the
system (``mmap``/``munmap``, and trimming the heap), so every new one starts
on fresh pages, and the page faults cost as much as the FFTs: one 512x512 RGB
convolution took 15-22 ms with the defaults and 6-8 ms with freed memory
kept (README.md, "How it renders"; ``docs/training_data.md``).
``keep_freed_memory`` changes two process-wide malloc settings; the CLI calls
it, a library user calls it once at the start.
"""
from __future__ import annotations

import ctypes
import ctypes.util

__all__ = ["keep_freed_memory"]

_M_TRIM_THRESHOLD = -1  # glibc's mallopt parameter numbers (malloc.h)
_M_MMAP_THRESHOLD = -3
MMAP_THRESHOLD_BYTES = 32 << 20  # blocks up to this come from the heap (glibc's maximum on 64-bit)
TRIM_THRESHOLD_BYTES = 256 << 20  # freed memory kept at the heap's top before it is returned


def keep_freed_memory() -> bool:
    """Have glibc's malloc serve blocks up to 32 MB from its heap and keep up
    to 256 MB of freed memory there for reuse, instead of returning it to the
    system. The process's resident memory then stays near its peak between
    renders. Returns False, changing nothing, where the C library has no
    ``mallopt`` (macOS, Windows, musl)."""
    name = ctypes.util.find_library("c")
    try:
        mallopt = ctypes.CDLL(name).mallopt
    except (OSError, AttributeError, TypeError):
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    return bool(mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES)
                and mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES))
