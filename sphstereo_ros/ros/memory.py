"""Keep freed image-sized buffers in the process instead of returning them to the kernel.

glibc's malloc serves a request of more than its mmap threshold (128 KiB at start,
raised on the fly, up to 32 MiB, when such a block is freed) with a fresh ``mmap`` and
gives it back with ``munmap`` when freed; memory at the top of a heap beyond its trim
threshold is returned too. A process that only receives 3 MB images 60 times a second
(each copied into a new buffer by the middleware and again by the Python message) then
touches every page of every buffer for the first time, and the kernel zeroes and maps
them 4 KiB at a time. ``benchmarks/bench_receive.py`` measures such a subscriber
(docs/benchmarks.md, "reuse_freed_memory"): 0.35-0.38 of a core with glibc's defaults,
0.14-0.16 with :func:`reuse_freed_memory`.

With both thresholds raised, a freed buffer stays in the heap and the next image of
the same size reuses its pages; the resident size stays at the working set's peak.
``disparity_node`` does not call it: there the pipeline's own large arrays already keep
glibc's dynamic threshold high, and the call changed nothing measurable but the
resident size (+42 MiB). It is for other processes that take large images.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import platform

#: mallopt parameter numbers (glibc malloc.h).
M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3
#: Buffers up to this size come from the heap (a 1600 x 1600 float32 array is 10 MB).
MMAP_THRESHOLD_BYTES = 32 << 20
#: Free memory at the top of a heap is returned to the kernel only beyond this.
TRIM_THRESHOLD_BYTES = 256 << 20


def reuse_freed_memory(mmap_threshold: int = MMAP_THRESHOLD_BYTES,
                       trim_threshold: int = TRIM_THRESHOLD_BYTES) -> bool:
    """Raise glibc malloc's mmap and trim thresholds for the whole process.

    Takes effect for every later allocation, in every thread. Returns True when both
    were set; False where the C library is not glibc (nothing is changed) or glibc
    refused a value.
    """
    if platform.libc_ver()[0] != 'glibc':
        return False
    name = ctypes.util.find_library('c') or 'libc.so.6'
    try:
        mallopt = ctypes.CDLL(name).mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    return bool(mallopt(M_MMAP_THRESHOLD, int(mmap_threshold))) and bool(
        mallopt(M_TRIM_THRESHOLD, int(trim_threshold)))
