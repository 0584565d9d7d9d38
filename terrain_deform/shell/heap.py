"""Freed heap pages handed back to the OS."""
from __future__ import annotations

import ctypes


def _load_libc():
    try:
        return ctypes.CDLL("libc.so.6")
    except OSError:  # not glibc: nothing to trim
        return None


_LIBC = _load_libc()


def trim_heap() -> None:
    """Hand freed heap pages back to the OS. glibc keeps what numpy frees below its mmap threshold
    (blast patches, mesh and map buffers come and go), so without this a node's RSS only
    ratchets up over hours. Well under a millisecond."""
    if _LIBC is not None:
        _LIBC.malloc_trim(0)
