"""The run log: every command, state change and result in SQLite (WAL, synchronous=FULL).

A command's row is committed before the command is acknowledged, so a crash (kill -9,
power loss) loses no acknowledged command. One writer thread commits what every caller
queued since its last commit in one transaction (one fsync for many rows: group commit).
Rows form a keyed hash chain (:mod:`server.logchain`): editing, deleting or reordering a
row is detected by :meth:`RunLog.verify`; after every commit the writer signs the head
(rows, last hash, where the keyed chain starts) into a file beside the database
(``<db>.head``), checked at every start, so a cut tail or a chain rewritten as unkeyed
SHA-256 is reported (:attr:`RunLog.proof`, naming the first bad row) without a head
recorded by hand. The idempotency table keeps the outcome of every motion command by its
key, so a retry after a restart replays it too.

The log never breaks the stop. When a commit fails (the file locked by another process,
the disk full) the rows stay queued, in order, with their ids and hashes, and the writer
tries again until it succeeds (:attr:`RunLog.failing` says why meanwhile, the console
raises an alarm); then everything is written and the log is ordinary again, by itself.
Meanwhile :meth:`record` (the stop, the machine's transitions and events) queues and never
waits or fails; :meth:`append` (a command, before it runs) refuses at once with
UnavailableError, so no command runs unrecorded; and beyond ``MAX_PENDING`` queued rows
new ones are counted and dropped, and the recovery row says how many (the run is
incomplete).
"""

from __future__ import annotations

import asyncio
import itertools
import json
import queue
import sqlite3
import threading
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path

from manway.server import logchain
from manway.twin.errors import UnavailableError

GENESIS = logchain.GENESIS
KINDS = ("command", "state", "result", "event")
TERMINAL = ("DONE", "FAULT", "ESTOP", "INTERRUPTED")  # a run's outcome: its first row in one of these
MAX_BATCH = 512
BUSY_TIMEOUT_S = 1.0  # how long one commit waits for another process's lock [s]
COMMIT_WAIT_S = 3.0  # how long a command waits for its row [s]
RETRY_S = (0.05, 1.0)  # the writer's first and longest pause between tries of a failed commit [s]
MAX_PENDING = 100_000  # rows queued while the log cannot be written; more are counted and dropped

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
    """One queued statement, and the wait for its commit (it may fail a few tries first)."""

    __slots__ = ("sql", "args", "committed", "_settled", "error", "_callbacks", "idem_key")

    def __init__(self, sql: str, args: tuple, idem_key: str | None = None):
        self.sql, self.args, self.idem_key = sql, args, idem_key
        self.committed = False
        self._settled = threading.Event()  # committed, or a try failed
        self.error: BaseException | None = None
        self._callbacks: list = []

    def finish(self, error: BaseException | None) -> None:
        self.error = error
        self.committed = error is None
        first = not self._settled.is_set()
        self._settled.set()
        if first:
            for cb in self._callbacks:
                cb()

    def wait(self, timeout_s: float = COMMIT_WAIT_S) -> None:
        """Until committed; UnavailableError when a try failed or ``timeout_s`` passed (the
        row stays queued and is written when the log is writable again)."""
        self._settled.wait(timeout_s)
        if not self.committed:
            why = self.error or f"not written within {timeout_s:g} s"
            raise UnavailableError(f"the run log could not be written: {why}") from self.error


def _decode(b: bytes) -> str:
    return b.decode("utf-8", "replace")


class RunLog:
    """Append-only, keyed hash-chained log in one SQLite file; safe to call from any thread."""

    def __init__(self, path: str | Path, key: str | None = None, key_file: str | None = None):
        self.path = str(path)
        try:
            self._db = sqlite3.connect(self.path, check_same_thread=False, isolation_level=None,
                                       timeout=BUSY_TIMEOUT_S)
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
        self.actor = None  # a callable: who caused a row now ({"station", "client"}), added to its payload as "by"
        self._rlock = threading.Lock()  # the reading connection
        self._read = sqlite3.connect(self.path, check_same_thread=False, isolation_level=None)
        self._read.text_factory = _decode
        legacy = last is not None and "keyed_from" not in meta
        self.key = logchain.load_key(self.path, key, key_file, create=last is None or legacy)
        self._mu = threading.Lock()  # ids and hashes are given out in queue order
        self._queue: queue.SimpleQueue[_Write | None] = queue.SimpleQueue()
        self.failing: str | None = None  # why the last commit failed, while rows wait to be written
        self.failing_since: float | None = None
        self._pending = 0  # rows queued, not yet committed
        self._dropped = 0  # rows refused beyond MAX_PENDING since the log last wrote
        self._last_write: _Write | None = None
        self._idem_pending: dict[str, tuple[str, str, int, dict]] = {}  # outcomes queued, not yet on disk
        self._committed = self._last_id  # rows this process knows are on disk
        self.commits = 0
        self.head_path = logchain.head_file_for(self.path)
        self.keyed_from = int(meta["keyed_from"]) if "keyed_from" in meta else self._last_id + 1
        # the log's proof of itself at start, against the head the writer last signed
        self.proof = logchain.verify(self.path, self.key, self.keyed_from, 0, None, logchain.read_head(self.head_path))
        # a log that failed its proof keeps the head that proves it: not re-signed over the evidence
        self._sign_heads = self.proof["ok"]
        self._writer = threading.Thread(target=self._write_loop, name="manway-runlog", daemon=True)
        self._writer.start()
        if "keyed_from" not in meta:
            self._put("INSERT OR REPLACE INTO meta VALUES ('keyed_from', ?)", (str(self.keyed_from),)).wait()
            if legacy:  # the first keyed row links the old SHA-256 chain to the keyed one
                self.append("event", "chain_keyed", {"legacy_rows": self._last_id})

    # --- writing ----------------------------------------------------------------------
    def _put(self, sql: str, args: tuple, idem_key: str | None = None) -> _Write:
        w = _Write(sql, args, idem_key)
        self._pending += 1
        self._last_write = w
        self._queue.put(w)
        return w

    def _write_loop(self) -> None:
        pending: deque[_Write] = deque()
        stopping, pause = False, RETRY_S[0]
        while True:
            if not pending:
                if stopping:
                    return
                first = self._queue.get()
                if first is None:
                    return
                pending.append(first)
            while True:  # everything queued since: it joins this commit, in order
                try:
                    nxt = self._queue.get_nowait()
                except queue.Empty:
                    break
                if nxt is None:
                    stopping = True
                    break
                pending.append(nxt)
            batch = list(itertools.islice(pending, MAX_BATCH))
            try:
                self._commit(batch)
            except sqlite3.Error as e:
                self._failed(e, batch)
                if stopping and time.monotonic() > getattr(self, "_closing_until", 0.0):
                    return  # closing with the log unwritable: the rows left are lost, as in a crash
                time.sleep(pause)
                pause = min(RETRY_S[1], pause * 2)
                continue
            pause = RETRY_S[0]
            for _ in batch:
                pending.popleft()
            self._committed_batch(batch)

    def _commit(self, batch: list[_Write]) -> None:
        """One transaction for ``batch``; after a failed try, rows that did reach the disk
        (a commit reported as failed after it was written) are not written twice."""
        self._db.execute("BEGIN IMMEDIATE")
        try:
            on_disk = (self._db.execute("SELECT MAX(id) FROM log").fetchone()[0] or 0) if self.failing else 0
            for w in batch:
                if w.sql.startswith("INSERT INTO log") and w.args[0] <= on_disk:
                    continue
                self._db.execute(w.sql, w.args)
            self._db.execute("COMMIT")  # one fsync for the whole batch
        except BaseException:
            try:
                self._db.execute("ROLLBACK")
            except sqlite3.Error:
                pass
            raise
        self.commits += 1

    def _failed(self, error: BaseException, batch: list[_Write]) -> None:
        if self.failing is None:
            self.failing_since = time.time()
        self.failing = f"{type(error).__name__}: {error}"
        for w in batch:
            w.finish(error)  # the waiters hear of it; the rows stay queued

    def _committed_batch(self, batch: list[_Write]) -> None:
        for w in batch:
            if w.sql.startswith("INSERT INTO log"):
                self._committed = max(self._committed, w.args[0])
                self._head = (w.args[0], w.args[7])
            if w.idem_key is not None:
                self._idem_pending.pop(w.idem_key, None)
            self._pending -= 1
            w.finish(None)
        if self._sign_heads and getattr(self, "_head", None) is not None:
            try:
                logchain.write_head(self.head_path, self.key, *self._head, self.keyed_from)
            except OSError as e:  # the head file is the proof's, not the log's: said, never fatal
                self.failing_since = self.failing_since or time.time()
                self.failing = f"the signed head {self.head_path} cannot be written: {e}"
                return
        if self.failing is not None:
            since, dropped = self.failing_since, self._dropped
            self.failing, self.failing_since, self._dropped = None, None, 0
            self.record("event", "log_recovered", {"failing_since": since, "recovered": time.time(),
                                                   "dropped_rows": dropped,
                                                   "incomplete": dropped > 0})

    def _enqueue_row(self, kind: str, name: str, payload: dict | None, run_id: int | None) -> tuple[int, _Write]:
        if kind not in KINDS:
            raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
        payload = payload or {}
        if self.actor is not None and "by" not in payload:  # who caused the row (server/actor.py)
            payload = {**payload, "by": self.actor()}
        body = json.dumps(payload, sort_keys=True, separators=(",", ":"), default=_jsonable)
        with self._mu:
            rid, ts = self._last_id + 1, time.time()
            h = logchain.row_mac(self.key, self._last_hash, rid, ts, kind, run_id, name, body)
            w = self._put("INSERT INTO log VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                          (rid, ts, kind, run_id, name, body, self._last_hash, h))
            self._last_id, self._last_hash = rid, h
        return rid, w

    def _refuse_while_failing(self) -> None:
        if self.failing is not None:
            raise UnavailableError(f"the run log cannot be written ({self.failing}); nothing was done. Commands "
                                   "are accepted again by themselves once it is writable; the e-stop always is")

    def append(self, kind: str, name: str, payload: dict | None = None, run_id: int | None = None) -> int:
        """Commit one row (durably, before returning; at most :data:`COMMIT_WAIT_S`); its id.
        For a command before it runs: refused at once (UnavailableError) while the log cannot
        be written; a row whose commit fails stays queued, followed by a row saying it was
        not acknowledged."""
        self._refuse_while_failing()
        rid, w = self._enqueue_row(kind, name, payload, run_id)
        try:
            w.wait()
        except UnavailableError as e:
            self.record("event", "unacknowledged", {"row": rid, "reason": str(e)})
            raise
        return rid

    def record(self, kind: str, name: str, payload: dict | None = None, run_id: int | None = None) -> int | None:
        """Queue one row and return at once, whatever the disk does: what the stop, the
        transitions and the events write (group commit writes it within milliseconds while
        the log is writable; in order, later, when it is not). Its id, or None when
        :data:`MAX_PENDING` rows already wait (counted in the recovery row)."""
        if self._pending >= MAX_PENDING:
            self._dropped += 1
            return None
        return self._enqueue_row(kind, name, payload, run_id)[0]

    def flush(self, timeout_s: float = COMMIT_WAIT_S) -> bool:
        """Wait until every row queued so far is committed (at most ``timeout_s``, not at all
        while the log is failing); whether they are."""
        w = self._last_write
        if w is None or w.committed:
            return True
        if self.failing is None:
            w._settled.wait(timeout_s)
        return w.committed

    async def append_async(self, kind: str, name: str, payload: dict | None = None,
                           run_id: int | None = None) -> int:
        """:meth:`append` for the event loop: the row is queued at once and the caller
        awaits its commit without blocking the loop."""
        self._refuse_while_failing()
        rid, w = self._enqueue_row(kind, name, payload, run_id)
        await _committed(w)
        return rid

    def put_idempotent(self, key: str, scope: str, fingerprint: str, status: int, body: dict) -> None:
        """Store a command's outcome by its key. It is found at once (also while the log
        cannot be written: kept in memory until it is on disk), so a retry never runs twice."""
        self._idem_pending[key] = (scope, fingerprint, status, body)
        self._put("INSERT OR REPLACE INTO idempotency VALUES (?, ?, ?, ?, ?, ?)",
                  (key, scope, fingerprint, status, json.dumps(body, default=_jsonable), time.time()), key).wait()

    def get_idempotent(self, key: str) -> tuple[str, str, int, dict] | None:
        if key in self._idem_pending:
            return self._idem_pending[key]
        row = self._query("SELECT scope, fingerprint, status, body FROM idempotency WHERE key = ?", (key,), one=True)
        return None if row is None else (row[0], row[1], row[2], _loads(row[3], f"idempotency key {key!r}"))

    def status(self) -> dict:
        """Whether the log is being written: ``{"writable", "reason", "failing_since",
        "pending_rows", "dropped_rows"}``."""
        return {"writable": self.failing is None, "reason": self.failing, "failing_since": self.failing_since,
                "pending_rows": max(0, self._pending), "dropped_rows": self._dropped}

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
        state it reached, which nothing later rewrites) or, while it is open, its last state;
        the site it ran at and the station (and client) whose command started it."""
        marks = ",".join("?" * len(TERMINAL))
        spans = self._query("SELECT run_id, MIN(ts), MAX(ts), COUNT(*) FROM log WHERE run_id IS NOT NULL "
                            "GROUP BY run_id ORDER BY run_id")
        final = dict(self._query(
            "SELECT run_id, payload FROM log WHERE id IN (SELECT MIN(id) FROM log WHERE kind = 'state' AND "
            f"run_id IS NOT NULL AND json_extract(payload, '$.to') IN ({marks}) GROUP BY run_id)", TERMINAL))
        latest = dict(self._query(
            "SELECT run_id, payload FROM log WHERE id IN (SELECT MAX(id) FROM log WHERE kind = 'state' "
            "AND run_id IS NOT NULL GROUP BY run_id)"))
        sites = {r[0]: r[1:] for r in self._query(
            "SELECT run_id, json_extract(payload, '$.name'), json_extract(payload, '$.manway') FROM log "
            "WHERE id IN (SELECT MIN(id) FROM log WHERE kind = 'event' AND name = 'site' AND run_id IS NOT NULL "
            "GROUP BY run_id)")}
        starters = {r[0]: r[1:] for r in self._query(  # who started it: its first transition's actor
            "SELECT run_id, json_extract(payload, '$.by.station'), json_extract(payload, '$.by.client') FROM log "
            "WHERE id IN (SELECT MIN(id) FROM log WHERE kind = 'state' AND run_id IS NOT NULL GROUP BY run_id)")}
        out = []
        for rid, t0, t1, n in spans:
            last = _loads(final.get(rid) or latest.get(rid) or "{}", f"run {rid}")
            site, by = sites.get(rid, (None, None)), starters.get(rid, (None, None))
            out.append({"run_id": rid, "started": t0, "ended": t1, "rows": n,
                        "last_state": last.get("to"), "reason": last.get("reason"),
                        "site": site[0], "manway": site[1], "station": by[0], "client": by[1]})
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
        """Check the file, the chain, the signed head the writer keeps and (given one) a
        recorded head; see :func:`server.logchain.verify`."""
        return logchain.verify(self.path, self.key, self.keyed_from, self._committed, head,
                               logchain.read_head(self.head_path))

    def close(self, timeout_s: float = 10.0) -> None:
        """Write what is queued (trying for up to ``timeout_s`` while the log is failing), then close."""
        self._closing_until = time.monotonic() + timeout_s
        self._queue.put(None)
        self._writer.join(timeout=timeout_s + 2)
        with self._rlock:
            self._read.close()
        self._db.close()


async def _committed(w: _Write) -> None:
    loop = asyncio.get_running_loop()
    fut = loop.create_future()

    def done() -> None:
        loop.call_soon_threadsafe(lambda: fut.done() or fut.set_result(None))

    w._callbacks.append(done)
    if w._settled.is_set():  # settled before the callback was in place
        done()
    await fut
    w.wait(0)  # raises if the commit failed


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
