"""Give the process's freed memory back to the system (glibc ``malloc_trim``), and keep the
allocator from spreading it over many arenas.

Over a shift the console's resident memory grew by ~30 MB a run and never came down, but
almost none of it was live: a ``malloc_trim`` after a run returned all of it (measured
with tracemalloc and the soak, ``manway bench soak``). Renders, point clouds, JSON and
numpy temporaries freed on many threads stay in glibc's per-thread arenas until trimmed.
So the console trims when a run ends (``reset``, a new scene: nothing moves then), and
``limit_arenas`` at start keeps the arenas few. Both do nothing off glibc.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import threading

M_ARENA_MAX = -8  # mallopt parameter (glibc malloc.h)
_lock = threading.Lock()


def _libc():
    name = ctypes.util.find_library("c")
    try:
        lib = ctypes.CDLL(name) if name else None
    except OSError:
        return None
    return lib if lib is not None and hasattr(lib, "malloc_trim") else None


_LIBC = _libc()


def trim() -> bool:
    """Return the heap's free pages to the system; True when glibc did it."""
    if _LIBC is None:
        return False
    with _lock:  # one trim at a time
        _LIBC.malloc_trim(0)
    return True


def limit_arenas(n: int = 2) -> bool:
    """At most ``n`` malloc arenas for threads made from now on; True when glibc took it."""
    return _LIBC is not None and bool(_LIBC.mallopt(M_ARENA_MAX, int(n)))
