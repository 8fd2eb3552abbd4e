"""The run log: every command, state change and result in SQLite (WAL, synchronous=FULL).

A row is committed before the command it records is acknowledged, so a crash (kill -9,
power loss) loses no acknowledged command. Rows form a hash chain: each row's ``hash`` is
SHA-256 over the previous row's hash and the row's own fields, so editing, deleting or
reordering a row is detected by :meth:`RunLog.verify`. The idempotency table keeps the
outcome of every motion command by its key, so a retry after a restart replays it too.
"""

from __future__ import annotations

import hashlib
import json
import sqlite3
import threading
import time
from dataclasses import dataclass
from pathlib import Path

GENESIS = "0" * 64
KINDS = ("command", "state", "result", "event")

_SCHEMA = """
CREATE TABLE IF NOT EXISTS log (
    id INTEGER PRIMARY KEY,
    ts REAL NOT NULL,
    kind TEXT NOT NULL,
    run_id INTEGER,
    name TEXT NOT NULL,
    payload TEXT NOT NULL,
    prev_hash TEXT NOT NULL,
    hash TEXT NOT NULL
);
CREATE INDEX IF NOT EXISTS log_run ON log(run_id);
CREATE TABLE IF NOT EXISTS idempotency (
    key TEXT PRIMARY KEY,
    scope TEXT NOT NULL,
    fingerprint TEXT NOT NULL,
    status INTEGER NOT NULL,
    body TEXT NOT NULL,
    ts REAL NOT NULL
);
"""


def _row_hash(prev: str, rid: int, ts: float, kind: str, run_id: int | None, name: str, payload: str) -> str:
    text = json.dumps([prev, rid, repr(ts), kind, run_id, name, payload], separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


@dataclass(frozen=True)
class LogRow:
    id: int
    ts: float
    kind: str
    run_id: int | None
    name: str
    payload: dict

    def to_dict(self) -> dict:
        return dict(self.__dict__)


class RunLog:
    """Append-only, hash-chained log in one SQLite file; safe to call from any thread."""

    def __init__(self, path: str | Path):
        self.path = str(path)
        self._lock = threading.Lock()
        self._db = sqlite3.connect(self.path, check_same_thread=False, isolation_level=None)
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute("PRAGMA synchronous=FULL")
        self._db.executescript(_SCHEMA)
        last = self._db.execute("SELECT id, hash FROM log ORDER BY id DESC LIMIT 1").fetchone()
        self._last_id, self._last_hash = (last[0], last[1]) if last else (0, GENESIS)

    # --- writing ----------------------------------------------------------------------
    def append(self, kind: str, name: str, payload: dict | None = None, run_id: int | None = None) -> int:
        """Commit one row (durably, before returning); returns its id."""
        if kind not in KINDS:
            raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
        body = json.dumps(payload or {}, sort_keys=True, separators=(",", ":"), default=_jsonable)
        with self._lock:
            rid, ts = self._last_id + 1, time.time()
            h = _row_hash(self._last_hash, rid, ts, kind, run_id, name, body)
            self._db.execute("INSERT INTO log VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                             (rid, ts, kind, run_id, name, body, self._last_hash, h))
            self._last_id, self._last_hash = rid, h
        return rid

    def put_idempotent(self, key: str, scope: str, fingerprint: str, status: int, body: dict) -> None:
        with self._lock:
            self._db.execute("INSERT OR REPLACE INTO idempotency VALUES (?, ?, ?, ?, ?, ?)",
                             (key, scope, fingerprint, status, json.dumps(body, default=_jsonable), time.time()))

    def get_idempotent(self, key: str) -> tuple[str, str, int, dict] | None:
        with self._lock:
            row = self._db.execute("SELECT scope, fingerprint, status, body FROM idempotency WHERE key = ?",
                                   (key,)).fetchone()
        return None if row is None else (row[0], row[1], row[2], json.loads(row[3]))

    # --- reading ----------------------------------------------------------------------
    def rows(self, after: int = 0, limit: int = 100, run_id: int | None = None,
             kind: str | None = None) -> list[LogRow]:
        q, args = "SELECT id, ts, kind, run_id, name, payload FROM log WHERE id > ?", [after]
        if run_id is not None:
            q, args = q + " AND run_id = ?", [*args, run_id]
        if kind is not None:
            q, args = q + " AND kind = ?", [*args, kind]
        with self._lock:
            out = self._db.execute(q + " ORDER BY id LIMIT ?", (*args, limit)).fetchall()
        return [LogRow(r[0], r[1], r[2], r[3], r[4], json.loads(r[5])) for r in out]

    def last(self, kind: str) -> LogRow | None:
        with self._lock:
            r = self._db.execute("SELECT id, ts, kind, run_id, name, payload FROM log WHERE kind = ? "
                                 "ORDER BY id DESC LIMIT 1", (kind,)).fetchone()
        return None if r is None else LogRow(r[0], r[1], r[2], r[3], r[4], json.loads(r[5]))

    def max_run_id(self) -> int:
        with self._lock:
            r = self._db.execute("SELECT MAX(run_id) FROM log").fetchone()
        return int(r[0] or 0)

    def runs(self) -> list[dict]:
        """One summary per run: id, start and end time, the last state it reached."""
        with self._lock:
            spans = self._db.execute("SELECT run_id, MIN(ts), MAX(ts), COUNT(*) FROM log WHERE run_id IS NOT NULL "
                                     "GROUP BY run_id ORDER BY run_id").fetchall()
            states = dict(self._db.execute(
                "SELECT run_id, payload FROM log WHERE id IN (SELECT MAX(id) FROM log WHERE kind = 'state' "
                "AND run_id IS NOT NULL GROUP BY run_id)").fetchall())
        out = []
        for rid, t0, t1, n in spans:
            last = json.loads(states.get(rid, "{}"))
            out.append({"run_id": rid, "started": t0, "ended": t1, "rows": n,
                        "last_state": last.get("to"), "reason": last.get("reason")})
        return out

    def count(self) -> dict[str, int]:
        with self._lock:
            return dict(self._db.execute("SELECT kind, COUNT(*) FROM log GROUP BY kind").fetchall())

    def verify(self) -> dict:
        """Recompute the hash chain: ``{"ok", "rows", "first_bad_id"}``."""
        prev, n = GENESIS, 0
        with self._lock:
            cur = self._db.execute("SELECT id, ts, kind, run_id, name, payload, prev_hash, hash FROM log ORDER BY id")
            for rid, ts, kind, run_id, name, payload, prev_hash, h in cur:
                n += 1
                if prev_hash != prev or _row_hash(prev, rid, ts, kind, run_id, name, payload) != h:
                    return {"ok": False, "rows": n, "first_bad_id": rid}
                prev = h
            integrity = self._db.execute("PRAGMA integrity_check").fetchone()[0]
        return {"ok": integrity == "ok", "rows": n, "first_bad_id": None}

    def close(self) -> None:
        with self._lock:
            self._db.close()


def _jsonable(v):
    import numpy as np

    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    raise TypeError(f"not JSON serialisable: {type(v).__name__}")
