"""Giving freed memory back to the operating system between the big steps of a job.

The C allocator keeps memory a program frees for its next allocations; after a step
that freed hundreds of megabytes in pieces (the texture step's per-photo samples, a
render's buffers) the process's resident size stays at its peak although the memory
is free. :func:`release_free_memory` asks glibc to return what it can
(``malloc_trim``); elsewhere it does nothing.
"""

from __future__ import annotations

import ctypes
import functools
import sys
from typing import Any

__all__ = ["release_free_memory"]


@functools.lru_cache(maxsize=1)
def _trim() -> Any:
    if not sys.platform.startswith("linux"):
        return None
    try:
        trim = ctypes.CDLL(None).malloc_trim  # the C library the interpreter runs on
    except (OSError, AttributeError):  # not glibc (musl has no malloc_trim)
        return None
    trim.argtypes = [ctypes.c_size_t]
    trim.restype = ctypes.c_int
    return trim


def release_free_memory() -> None:
    """Return the allocator's free memory to the operating system, where the C library
    allows it (glibc); a few milliseconds. Memory still in use is not touched."""
    trim = _trim()
    if trim is not None:
        trim(0)
