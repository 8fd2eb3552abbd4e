"""The stop latch in shared memory: a small mmap'd file that the stop line writes and the
console reads (and the console writes, and the line reads), without a lock, each field
with a single writer.

Layout (little-endian, ``SIZE`` bytes); the line owns ``gen``..``beat``, the console owns
``released``..``t_applied``:

| offset | field | writer | what |
|---|---|---|---|
| 0 | magic | creator | ``b"MWSTOP01"`` |
| 8 | gen | line | a seqlock: odd while the line writes a stop's record |
| 16 | seq | line | stops latched so far (the newest stop's number) |
| 24 | t_received | line | when its request was read [s, CLOCK_MONOTONIC] |
| 32 | t_latched | line | when it was latched (just before ``seq`` moved) [s, CLOCK_MONOTONIC] |
| 40 | wall | line | the same instant, time.time() [s since the epoch] |
| 48 | token_ok | line | 1 if it came with the console's token |
| 49 | source | line | the peer ``address:port``, 63 bytes of UTF-8, NUL-padded |
| 112 | pid | line | the line's process id |
| 120 | beat | line | the line's heartbeat [s, CLOCK_MONOTONIC], every 0.2 s |
| 128 | released | console | the newest ``seq`` released by an authorised reset |
| 136 | applied | console | the newest ``seq`` applied to the twin |
| 144 | t_applied | console | when [s, CLOCK_MONOTONIC] |

A stop is *latched* while ``seq > released``: the twin is held stopped (re-stopped before
every physics step, whatever else reset it) until the console's authorised ``POST
/api/reset`` moves ``released`` up to ``seq``. Times are ``time.perf_counter()``, which is
CLOCK_MONOTONIC on Linux (one clock for both processes).
"""

from __future__ import annotations

import mmap
import os
import struct
import time
from dataclasses import dataclass

MAGIC = b"MWSTOP01"
SIZE = 256
_Q = struct.Struct("<Q")
_D = struct.Struct("<d")
_RECORD = struct.Struct("<Qddd?63s")  # seq, t_received, t_latched, wall, token_ok, source (at 16)
OFF_GEN, OFF_SEQ, OFF_PID, OFF_BEAT = 8, 16, 112, 120
OFF_RELEASED, OFF_APPLIED, OFF_T_APPLIED = 128, 136, 144


@dataclass(frozen=True)
class Stop:
    """One latched stop, as the line recorded it."""

    seq: int
    t_received: float  # [s, CLOCK_MONOTONIC]
    t_latched: float  # [s, CLOCK_MONOTONIC]
    wall: float  # [s since the epoch]
    token_ok: bool
    source: str  # "address:port"

    @property
    def receive_to_latch_ms(self) -> float:
        return (self.t_latched - self.t_received) * 1000.0


def create(path: str) -> None:
    """A fresh latch file at ``path`` (mode 0600): nothing latched."""
    fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_TRUNC, 0o600)
    try:
        os.write(fd, MAGIC + bytes(SIZE - len(MAGIC)))
    finally:
        os.close(fd)


class Latch:
    """The latch file mapped into this process. Either side opens it; each writes only its
    own fields (see the module's table)."""

    def __init__(self, path: str):
        self.path = path
        fd = os.open(path, os.O_RDWR)
        try:
            self._mm = mmap.mmap(fd, SIZE)
        finally:
            os.close(fd)
        if self._mm[:8] != MAGIC:
            self._mm.close()
            raise ValueError(f"{path} is not a stop latch (expected the magic {MAGIC!r})")

    def close(self) -> None:
        self._mm.close()

    def _q(self, off: int) -> int:
        return _Q.unpack_from(self._mm, off)[0]

    def _d(self, off: int) -> float:
        return _D.unpack_from(self._mm, off)[0]

    # --- the line's side ------------------------------------------------------------------
    def latch(self, t_received: float, token_ok: bool, source: str) -> Stop:
        """Latch a new stop (the line, its only writer): the record first, ``seq`` last."""
        gen = self._q(OFF_GEN)
        _Q.pack_into(self._mm, OFF_GEN, gen + 1)  # odd: being written
        seq = self._q(OFF_SEQ) + 1
        t_latched, wall = time.perf_counter(), time.time()
        _RECORD.pack_into(self._mm, OFF_SEQ, seq, t_received, t_latched, wall, token_ok,
                          source.encode("utf-8", "replace")[:63])
        _Q.pack_into(self._mm, OFF_GEN, gen + 2)
        return Stop(seq, t_received, t_latched, wall, token_ok, source)

    def beat(self, pid: int) -> None:
        _Q.pack_into(self._mm, OFF_PID, pid)
        _D.pack_into(self._mm, OFF_BEAT, time.perf_counter())

    # --- the console's side ---------------------------------------------------------------
    def seq(self) -> int:
        """The newest stop's number (0: none yet); what the stepping thread reads per step."""
        return self._q(OFF_SEQ)

    def last(self) -> Stop | None:
        """The newest stop's record (consistent: retried while the line writes one)."""
        for _ in range(1000):
            g1 = self._q(OFF_GEN)
            if g1 % 2 == 0:
                seq, t_rx, t_l, wall, ok, src = _RECORD.unpack_from(self._mm, OFF_SEQ)
                if self._q(OFF_GEN) == g1:
                    return None if seq == 0 else Stop(seq, t_rx, t_l, wall, ok,
                                                      src.rstrip(b"\0").decode("utf-8", "replace"))
            time.sleep(0)
        raise RuntimeError("the stop latch is being written without end")

    @property
    def released(self) -> int:
        return self._q(OFF_RELEASED)

    def release(self, seq: int) -> None:
        """Release the stops up to ``seq`` (the console's authorised reset)."""
        _Q.pack_into(self._mm, OFF_RELEASED, seq)

    def applied(self, seq: int, t_applied: float) -> None:
        _D.pack_into(self._mm, OFF_T_APPLIED, t_applied)
        _Q.pack_into(self._mm, OFF_APPLIED, seq)

    @property
    def latched(self) -> bool:
        return self.seq() > self.released

    def applied_record(self) -> tuple[int, float]:
        """(the newest stop applied to the twin, when [s, CLOCK_MONOTONIC])."""
        return self._q(OFF_APPLIED), self._d(OFF_T_APPLIED)

    def line_alive(self) -> tuple[int, float]:
        """(the line's pid, seconds since its last heartbeat)."""
        return self._q(OFF_PID), time.perf_counter() - self._d(OFF_BEAT)
