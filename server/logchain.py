"""The run log's proof of itself: a keyed hash chain, a signed head, and the check of both.

Each row's ``hash`` is HMAC-SHA256, under a key kept outside the database, over the
previous row's hash and the row's own fields: editing, deleting, inserting or reordering a
row breaks the chain, and re-computing the chain after an edit needs the key. What the
chain cannot show by itself is a cut-off tail (the last rows deleted); for that the
console signs its head (row count, last hash, time) on request, to be recorded elsewhere
(an auditor's notebook, another system) and checked against the log later: a log that no
longer reaches a recorded head was truncated or rewritten. The console also keeps such a
head itself, in a file beside the database (``<db>.head``), signed after every commit with
where the keyed chain starts: at start (and offline, ``manway log verify``) a log that no
longer reaches it was cut, and one whose keyed chain now starts later was downgraded to
unkeyed SHA-256 hashes; both name the first bad row.

The key comes from the settings (``MANWAY_LOG_KEY``) or a key file (``MANWAY_LOG_KEY_FILE``,
by default the database's path plus ``.key``), created with mode 0600 at first start. A log
written before the chain was keyed keeps its SHA-256 rows; the first keyed row
(``chain_keyed``) links to them and the check reports where the keyed part begins.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import os
import secrets
import sqlite3
from pathlib import Path

from manway.twin.errors import UnavailableError

GENESIS = "0" * 64
KEY_BYTES = 32
HEAD_CONTEXT = "manway-log-head-v1"
STATE_CONTEXT = "manway-log-state-v1"  # the head file's signature


def key_file_for(db_path: str) -> Path:
    return Path(str(db_path) + ".key")


def load_key(db_path: str, key: str | None = None, key_file: str | None = None, *, create: bool = True) -> bytes:
    """The chain's key: ``key`` itself, else the key file's contents, else a new key written
    to a new key file (only when ``create``: a log that already has keyed rows never gets a
    new key silently)."""
    if key:
        return key.encode()
    path = Path(key_file) if key_file else key_file_for(db_path)
    if path.exists():
        text = path.read_text().strip()
        if len(text) < 32:
            raise UnavailableError(f"the run log's key file {path} holds {len(text)} characters; at least 32 expected")
        return text.encode()
    if not create:
        raise UnavailableError(f"the run log has keyed rows but its key file {path} is missing: restore it or "
                               "set MANWAY_LOG_KEY (a new key would make every row fail its check)")
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(secrets.token_hex(KEY_BYTES) + "\n")
    return path.read_text().strip().encode()


def _fields(prev: str, rid: int, ts: float, kind: str, run_id: int | None, name: str, payload: str) -> bytes:
    return json.dumps([prev, rid, repr(ts), kind, run_id, name, payload], separators=(",", ":")).encode()


def row_mac(key: bytes, prev: str, rid: int, ts: float, kind: str, run_id: int | None, name: str,
            payload: str) -> str:
    """A keyed row's ``hash``: HMAC-SHA256 (hex) of the previous hash and the row's fields."""
    return hmac.new(key, _fields(prev, rid, ts, kind, run_id, name, payload), hashlib.sha256).hexdigest()


def legacy_hash(prev: str, rid: int, ts: float, kind: str, run_id: int | None, name: str, payload: str) -> str:
    """The ``hash`` of a row written before the chain was keyed (SHA-256, no key)."""
    return hashlib.sha256(_fields(prev, rid, ts, kind, run_id, name, payload)).hexdigest()


def sign_head(key: bytes, rows: int, head_hash: str, time_s: float) -> str:
    """The head's signature: HMAC-SHA256 of (rows, last hash, time [s since the epoch])."""
    text = json.dumps([HEAD_CONTEXT, int(rows), head_hash, repr(float(time_s))], separators=(",", ":"))
    return hmac.new(key, text.encode(), hashlib.sha256).hexdigest()


def head_file_for(db_path: str) -> Path:
    return Path(str(db_path) + ".head")


def sign_state(key: bytes, rows: int, head_hash: str, keyed_from: int) -> str:
    """The head file's signature: HMAC-SHA256 of (rows, last hash, first keyed row)."""
    text = json.dumps([STATE_CONTEXT, int(rows), head_hash, int(keyed_from)], separators=(",", ":"))
    return hmac.new(key, text.encode(), hashlib.sha256).hexdigest()


def write_head(path: Path, key: bytes, rows: int, head_hash: str, keyed_from: int) -> None:
    """Replace the head file atomically with the signed ``{rows, head_hash, keyed_from}``."""
    tmp = Path(str(path) + ".tmp")
    tmp.write_text(json.dumps({"rows": int(rows), "head_hash": head_hash, "keyed_from": int(keyed_from),
                               "signature": sign_state(key, rows, head_hash, keyed_from)}))
    os.replace(tmp, path)


def read_head(path: Path) -> dict | None:
    """The head file's contents, None when there is none, or ``{"unreadable": why}``."""
    try:
        return json.loads(Path(path).read_text())
    except FileNotFoundError:
        return None
    except (OSError, ValueError) as e:
        return {"unreadable": str(e)}


def _check_state(key: bytes, state: dict, rows: int | None, keyed_from: int, hashes: dict[int, str]) -> dict | None:
    """The head file against the log: None when the log still reaches it, else the reason
    and the first bad row (``rows`` None: the signature and the keyed chain's start only)."""
    if "unreadable" in state:
        return {"reason": f"the signed head file cannot be read ({state['unreadable']})", "first_bad_id": None}
    try:
        n, h, k = int(state["rows"]), str(state["head_hash"]), int(state["keyed_from"])
        ok = hmac.compare_digest(sign_state(key, n, h, k), str(state["signature"]))
    except (KeyError, TypeError, ValueError):
        ok = False
    if not ok:
        return {"reason": "the signed head file's signature is not this console's (forged or altered)",
                "first_bad_id": None}
    if keyed_from > k:
        return {"reason": f"the keyed chain should start at row {k} but the log says {keyed_from}: rows {k} to "
                          f"{keyed_from - 1} were downgraded to unkeyed SHA-256 hashes", "first_bad_id": k}
    if rows is None:
        return None
    if rows < n:
        return {"reason": f"the log has {rows} rows but its signed head had {n}: its tail was cut off (row "
                          f"{rows + 1} on)", "first_bad_id": rows + 1}
    if n > 0 and hashes.get(n) != h:
        return {"reason": f"row {n} is not the row the signed head names: the log was rewritten", "first_bad_id": n}
    return None


def _text(value, rid, what: str) -> str:
    """A TEXT column read as bytes: its UTF-8 text, or ValueError naming the row."""
    if isinstance(value, bytes):
        try:
            return value.decode("utf-8")
        except UnicodeDecodeError as e:
            raise ValueError(f"row {rid}: its {what} is not valid UTF-8 (bytes of the file were altered)") from e
    if not isinstance(value, str):
        raise ValueError(f"row {rid}: its {what} is a {type(value).__name__}, not text")
    return value


def verify(path: str, key: bytes, keyed_from: int, written: int = 0, head: dict | None = None,
           state: dict | None = None) -> dict:
    """Check the log at ``path``: the SQLite file's integrity, every row's link and HMAC
    (SHA-256 below ``keyed_from``), that ids run 1, 2, 3, ... without a gap, that it still
    holds the ``written`` rows this process committed, and, given a recorded ``head``, that
    the head is this console's and the log still reaches it, and the same of the head file
    ``state`` (:func:`read_head`: the keyed chain also starts where it did). Returns
    ``{"ok", "rows", "first_bad_id", "reason", "keyed_from"}``; never raises on a damaged file."""
    out = {"ok": False, "rows": 0, "first_bad_id": None, "reason": None, "keyed_from": keyed_from}
    try:
        db = sqlite3.connect(path)
    except sqlite3.Error as e:
        return {**out, "reason": f"the database file cannot be opened: {e}"}
    db.text_factory = bytes
    try:
        integrity = db.execute("PRAGMA integrity_check").fetchone()[0]
        if integrity not in (b"ok", "ok"):
            return {**out, "reason": f"the database file is damaged: {_text(integrity, 0, 'report')[:200]}"}
        bad = None if state is None else _check_state(key, state, None, keyed_from, {})
        if bad:  # a downgrade (or a forged head) is named before any row is read as a legacy row
            return {**out, **bad}
        prev, n = GENESIS, 0
        hashes: dict[int, str] = {}
        for rid, ts, kind, run_id, name, payload, prev_hash, h in db.execute(
                "SELECT id, ts, kind, run_id, name, payload, prev_hash, hash FROM log ORDER BY id"):
            n += 1
            bad = {**out, "rows": n, "first_bad_id": rid}
            try:
                kind, name, payload = (_text(kind, rid, "kind"), _text(name, rid, "name"),
                                       _text(payload, rid, "payload"))
                prev_hash, h = _text(prev_hash, rid, "prev_hash"), _text(h, rid, "hash")
            except ValueError as e:
                return {**bad, "reason": str(e)}
            if rid != n:
                return {**bad, "first_bad_id": n, "reason": f"row {n} is missing (the next row is {rid}): rows were "
                                                            "deleted"}
            if not isinstance(ts, float) or not (run_id is None or isinstance(run_id, int)):
                return {**bad, "reason": f"row {rid}: its time or run id has the wrong type (edited)"}
            if prev_hash != prev:
                return {**bad, "reason": f"row {rid} does not link to row {rid - 1} (rows were deleted, inserted, "
                                         "reordered or re-hashed)"}
            expect = (row_mac(key, prev, rid, ts, kind, run_id, name, payload) if rid >= keyed_from
                      else legacy_hash(prev, rid, ts, kind, run_id, name, payload))
            if not hmac.compare_digest(expect, h):
                what = "HMAC" if rid >= keyed_from else "SHA-256 hash"
                return {**bad, "reason": f"row {rid}: its {what} does not match its contents (edited, or re-hashed "
                                         "without the key)"}
            if rid == keyed_from and keyed_from > 1 and name != "chain_keyed":
                return {**bad, "reason": f"row {rid} should start the keyed chain and does not"}
            prev = h
            if (head is not None and rid == head.get("rows")) or (state is not None and rid == state.get("rows")):
                hashes[rid] = h
    except sqlite3.Error as e:
        return {**out, "reason": f"the database file is damaged: {e}"}
    finally:
        db.close()
    out = {**out, "rows": n}
    if n < written:
        return {**out, "first_bad_id": n + 1,
                "reason": f"the log ends at row {n} but this console committed {written} rows: its tail was cut off"}
    if state is not None:
        bad = _check_state(key, state, n, keyed_from, hashes)
        if bad:
            return {**out, **bad}
    if head is not None:
        reason = _check_head(key, head, n, hashes)
        if reason:
            return {**out, "reason": reason}
    return {**out, "ok": True}


def _check_head(key: bytes, head: dict, rows: int, hashes: dict[int, str]) -> str | None:
    want = sign_head(key, head["rows"], head["head_hash"], head["time"])
    if not hmac.compare_digest(want, str(head["signature"])):
        return "the recorded head's signature is not this console's (forged, altered, or signed with another key)"
    if rows < head["rows"]:
        return (f"the log has {rows} rows but the head recorded at {head['time']:.3f} had {head['rows']}: "
                "its tail was cut off")
    if head["rows"] > 0 and hashes.get(head["rows"]) != head["head_hash"]:
        return f"row {head['rows']} is not the row the recorded head names: the log was rewritten"
    return None
