"""Freed memory goes back to the system when the console trims (glibc)."""

import sys
import threading

import pytest

from manway.server import memory

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc_trim")


def _rss_mb() -> float:
    return int(next(v for v in open("/proc/self/status") if v.startswith("VmRSS")).split()[1]) / 1024


def test_trim_returns_memory_freed_on_other_threads():
    kept = []

    def churn():  # small blocks, as renders' and JSON's temporaries are; a few outlive the rest
        blocks = [bytearray(3000) for _ in range(60_000)]
        kept.extend(blocks[::40])  # pinning the heap: without a trim the freed pages stay
        blocks.clear()

    t = threading.Thread(target=churn)
    t.start()
    t.join()
    before = _rss_mb()
    assert memory.trim()
    assert before - _rss_mb() > 60, "the ~170 MB freed between the kept blocks stayed resident"
    kept.clear()


def test_arenas_can_be_limited():
    assert memory.limit_arenas(2)
