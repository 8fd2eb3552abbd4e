"""The run log: every command, state change and result in SQLite (WAL, synchronous=FULL).

A row is committed before the command it records is acknowledged, so a crash (kill -9,
power loss) loses no acknowledged command. One writer thread commits what every caller
queued since its last commit in one transaction (one fsync for many rows: group commit),
so a burst of commands, or an e-stop from the event loop (:meth:`RunLog.append_async`),
never waits for a disk write per row and never blocks the loop. Rows form a keyed hash
chain (:mod:`server.logchain`): editing, deleting or reordering a row is detected by
:meth:`RunLog.verify`, and a signed head (:meth:`RunLog.head`) recorded elsewhere reveals
a cut-off tail. The idempotency table keeps the outcome of every motion command by its key,
so a retry after a restart replays it too.

If a commit fails (disk full, the file gone), the log refuses every later write
(UnavailableError): nothing is acknowledged without its record.
"""

from __future__ import annotations

import asyncio
import json
import queue
import sqlite3
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from manway.server import logchain
from manway.twin.errors import UnavailableError

GENESIS = logchain.GENESIS
KINDS = ("command", "state", "result", "event")
TERMINAL = ("DONE", "FAULT", "ESTOP", "INTERRUPTED")  # a run's outcome: its first row in one of these
MAX_BATCH = 512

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
CREATE TABLE IF NOT EXISTS meta (k TEXT PRIMARY KEY, v TEXT NOT NULL);
"""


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


class _Write:
    """One queued statement, and the wait for its commit."""

    __slots__ = ("sql", "args", "_done", "error", "_callbacks")

    def __init__(self, sql: str, args: tuple):
        self.sql, self.args = sql, args
        self._done = threading.Event()
        self.error: BaseException | None = None
        self._callbacks: list = []

    def finish(self, error: BaseException | None) -> None:
        self.error = error
        self._done.set()
        for cb in self._callbacks:
            cb()

    def wait(self) -> None:
        self._done.wait()
        if self.error is not None:
            raise UnavailableError(f"the run log could not be written: {self.error}") from self.error


def _decode(b: bytes) -> str:
    return b.decode("utf-8", "replace")


class RunLog:
    """Append-only, keyed hash-chained log in one SQLite file; safe to call from any thread."""

    def __init__(self, path: str | Path, key: str | None = None, key_file: str | None = None):
        self.path = str(path)
        try:
            self._db = sqlite3.connect(self.path, check_same_thread=False, isolation_level=None)
            self._db.text_factory = _decode  # a damaged row reads as text; verify() names it
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("PRAGMA synchronous=FULL")
            self._db.executescript(_SCHEMA)
            last = self._db.execute("SELECT id, hash FROM log ORDER BY id DESC LIMIT 1").fetchone()
            meta = dict(self._db.execute("SELECT k, v FROM meta").fetchall())
        except sqlite3.DatabaseError as e:
            raise UnavailableError(f"the run log {self.path} is damaged ({e}): keep it for the audit, move it aside "
                                   "and start with a new one") from e
        self._last_id, self._last_hash = (last[0], last[1]) if last else (0, GENESIS)
        self._rlock = threading.Lock()  # the reading connection
        self._read = sqlite3.connect(self.path, check_same_thread=False, isolation_level=None)
        self._read.text_factory = _decode
        legacy = last is not None and "keyed_from" not in meta
        self.key = logchain.load_key(self.path, key, key_file, create=last is None or legacy)
        self._mu = threading.Lock()  # ids and hashes are given out in queue order
        self._queue: queue.SimpleQueue[_Write | None] = queue.SimpleQueue()
        self._broken: BaseException | None = None
        self._committed = self._last_id  # rows this process knows are on disk
        self.commits = 0
        self._writer = threading.Thread(target=self._write_loop, name="manway-runlog", daemon=True)
        self._writer.start()
        if "keyed_from" in meta:
            self.keyed_from = int(meta["keyed_from"])
        else:
            self.keyed_from = self._last_id + 1
            self._put("INSERT OR REPLACE INTO meta VALUES ('keyed_from', ?)", (str(self.keyed_from),)).wait()
            if legacy:  # the first keyed row links the old SHA-256 chain to the keyed one
                self.append("event", "chain_keyed", {"legacy_rows": self._last_id})

    # --- writing ----------------------------------------------------------------------
    def _put(self, sql: str, args: tuple) -> _Write:
        if self._broken is not None:
            raise UnavailableError(f"the run log could not be written: {self._broken}")
        w = _Write(sql, args)
        self._queue.put(w)
        return w

    def _write_loop(self) -> None:
        while True:
            first = self._queue.get()
            if first is None:
                return
            batch = [first]
            while len(batch) < MAX_BATCH:
                try:
                    nxt = self._queue.get_nowait()
                except queue.Empty:
                    break
                if nxt is None:
                    self._queue.put(None)  # finish this batch, then stop
                    break
                batch.append(nxt)
            error = None
            try:
                self._db.execute("BEGIN")
                for w in batch:
                    self._db.execute(w.sql, w.args)
                self._db.execute("COMMIT")  # one fsync for the whole batch
                self.commits += 1
            except BaseException as e:  # noqa: BLE001 - every waiter must hear of it
                error = e
                self._broken = e
                try:
                    self._db.execute("ROLLBACK")
                except sqlite3.Error:
                    pass
            for w in batch:
                if error is None and w.sql.startswith("INSERT INTO log"):
                    self._committed = max(self._committed, w.args[0])
                w.finish(error)

    def _enqueue_row(self, kind: str, name: str, payload: dict | None, run_id: int | None) -> tuple[int, _Write]:
        if kind not in KINDS:
            raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
        body = json.dumps(payload or {}, sort_keys=True, separators=(",", ":"), default=_jsonable)
        with self._mu:
            rid, ts = self._last_id + 1, time.time()
            h = logchain.row_mac(self.key, self._last_hash, rid, ts, kind, run_id, name, body)
            w = self._put("INSERT INTO log VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                          (rid, ts, kind, run_id, name, body, self._last_hash, h))
            self._last_id, self._last_hash = rid, h
        return rid, w

    def append(self, kind: str, name: str, payload: dict | None = None, run_id: int | None = None) -> int:
        """Commit one row (durably, before returning); returns its id."""
        rid, w = self._enqueue_row(kind, name, payload, run_id)
        w.wait()
        return rid

    async def append_async(self, kind: str, name: str, payload: dict | None = None,
                           run_id: int | None = None) -> int:
        """:meth:`append` for the event loop: the row is queued at once and the caller
        awaits its commit without blocking the loop."""
        rid, w = self._enqueue_row(kind, name, payload, run_id)
        await _committed(w)
        return rid

    def put_idempotent(self, key: str, scope: str, fingerprint: str, status: int, body: dict) -> None:
        self._put("INSERT OR REPLACE INTO idempotency VALUES (?, ?, ?, ?, ?, ?)",
                  (key, scope, fingerprint, status, json.dumps(body, default=_jsonable), time.time())).wait()

    def get_idempotent(self, key: str) -> tuple[str, str, int, dict] | None:
        row = self._query("SELECT scope, fingerprint, status, body FROM idempotency WHERE key = ?", (key,), one=True)
        return None if row is None else (row[0], row[1], row[2], _loads(row[3], f"idempotency key {key!r}"))

    # --- reading ----------------------------------------------------------------------
    def _query(self, sql: str, args: tuple = (), one: bool = False):
        try:
            with self._rlock:
                cur = self._read.execute(sql, args)
                return cur.fetchone() if one else cur.fetchall()
        except sqlite3.DatabaseError as e:
            raise UnavailableError(f"the run log cannot be read ({e}); GET /api/log/verify says where") from e

    def rows(self, after: int = 0, limit: int = 100, run_id: int | None = None,
             kind: str | None = None, name: str | None = None, newest_first: bool = False) -> list[LogRow]:
        q, args = "SELECT id, ts, kind, run_id, name, payload FROM log WHERE id > ?", [after]
        for col, v in (("run_id", run_id), ("kind", kind), ("name", name)):
            if v is not None:
                q, args = q + f" AND {col} = ?", [*args, v]
        out = self._query(q + f" ORDER BY id {'DESC' if newest_first else ''} LIMIT ?", (*args, limit))
        return [LogRow(r[0], r[1], r[2], r[3], r[4], _loads(r[5], f"row {r[0]}")) for r in out]

    def last(self, kind: str, name: str | None = None) -> LogRow | None:
        rows = self.rows(kind=kind, name=name, limit=1, newest_first=True)
        return rows[0] if rows else None

    def max_run_id(self) -> int:
        return int(self._query("SELECT MAX(run_id) FROM log", one=True)[0] or 0)

    def run_outcome(self, run_id: int) -> LogRow | None:
        """The run's first terminal state row (its outcome, never rewritten), or None while open."""
        marks = ",".join("?" * len(TERMINAL))
        r = self._query("SELECT id, ts, kind, run_id, name, payload FROM log WHERE run_id = ? AND kind = 'state' "
                        f"AND json_extract(payload, '$.to') IN ({marks}) ORDER BY id LIMIT 1", (run_id, *TERMINAL),
                        one=True)
        return None if r is None else LogRow(r[0], r[1], r[2], r[3], r[4], _loads(r[5], f"row {r[0]}"))

    def runs(self) -> list[dict]:
        """One summary per run: id, start and end time, its outcome (the first terminal
        state it reached, which nothing later rewrites) or, while it is open, its last state."""
        marks = ",".join("?" * len(TERMINAL))
        spans = self._query("SELECT run_id, MIN(ts), MAX(ts), COUNT(*) FROM log WHERE run_id IS NOT NULL "
                            "GROUP BY run_id ORDER BY run_id")
        final = dict(self._query(
            "SELECT run_id, payload FROM log WHERE id IN (SELECT MIN(id) FROM log WHERE kind = 'state' AND "
            f"run_id IS NOT NULL AND json_extract(payload, '$.to') IN ({marks}) GROUP BY run_id)", TERMINAL))
        latest = dict(self._query(
            "SELECT run_id, payload FROM log WHERE id IN (SELECT MAX(id) FROM log WHERE kind = 'state' "
            "AND run_id IS NOT NULL GROUP BY run_id)"))
        out = []
        for rid, t0, t1, n in spans:
            last = _loads(final.get(rid) or latest.get(rid) or "{}", f"run {rid}")
            out.append({"run_id": rid, "started": t0, "ended": t1, "rows": n,
                        "last_state": last.get("to"), "reason": last.get("reason")})
        return out

    def count(self) -> dict[str, int]:
        return dict(self._query("SELECT kind, COUNT(*) FROM log GROUP BY kind"))

    # --- proof --------------------------------------------------------------------------
    def head(self) -> dict:
        """The signed head: ``{"rows", "head_hash", "time", "signature"}`` over the committed
        rows; record it elsewhere and pass it to :meth:`verify` later."""
        r = self._query("SELECT id, hash FROM log ORDER BY id DESC LIMIT 1", one=True)
        rows, h = (r[0], r[1]) if r else (0, GENESIS)
        t = time.time()
        return {"rows": rows, "head_hash": h, "time": t, "signature": logchain.sign_head(self.key, rows, h, t)}

    def verify(self, head: dict | None = None) -> dict:
        """Check the file, the chain and (given one) a recorded head; see :func:`server.logchain.verify`."""
        return logchain.verify(self.path, self.key, self.keyed_from, self._committed, head)

    def close(self) -> None:
        self._queue.put(None)
        self._writer.join(timeout=10)
        with self._rlock:
            self._read.close()
        self._db.close()


async def _committed(w: _Write) -> None:
    loop = asyncio.get_running_loop()
    fut = loop.create_future()

    def done() -> None:
        loop.call_soon_threadsafe(lambda: fut.done() or fut.set_result(None))

    w._callbacks.append(done)
    if w._done.is_set():  # committed before the callback was in place
        done()
    await fut
    w.wait()  # raises if the commit failed


def _loads(text: str, what: str):
    try:
        return json.loads(text)
    except ValueError as e:
        raise UnavailableError(f"the run log's {what} is damaged ({e}); GET /api/log/verify says where") from e


def _jsonable(v):
    import numpy as np

    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    raise TypeError(f"not JSON serialisable: {type(v).__name__}")
