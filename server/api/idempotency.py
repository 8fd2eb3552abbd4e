"""Idempotency keys for motion commands: a retried command runs once.

The first request with a key runs and its outcome (status and body, errors included) is
stored in the run log's database before it is answered; every later request with the same
key, concurrent or after a restart, gets the stored outcome without running again. Reusing
a key for a different command is refused (422).
"""

from __future__ import annotations

import hashlib
import json
import re
import threading
from collections.abc import Callable

from pydantic import BaseModel

from manway.server.api.errors import body_for
from manway.server.runlog import RunLog
from manway.twin.errors import InvalidInputError, ManwayError

KEY_RE = re.compile(r"^[A-Za-z0-9._:\-]{1,128}$")


def fingerprint(scope: str, payload) -> str:
    return hashlib.sha256(json.dumps([scope, payload], sort_keys=True, default=str).encode()).hexdigest()


class Idempotency:
    def __init__(self, log: RunLog):
        self.log = log
        self._mu = threading.Lock()
        self._locks: dict[str, threading.Lock] = {}
        self.executions = 0
        self.context = None  # a callable: a 409 body with the state and who commands now (server/api/errors.py)

    def execute(self, key: str, scope: str, payload, fn: Callable[[], dict | BaseModel]) -> tuple[int, dict, bool]:
        """Run ``fn`` once per ``key``: (status, body, replayed)."""
        if not KEY_RE.match(key or ""):
            raise InvalidInputError("Idempotency-Key must be 1-128 characters of A-Z a-z 0-9 . _ : -, "
                                    f"got {key!r}")
        fp = fingerprint(scope, payload)
        with self._mu:
            lock = self._locks.setdefault(key, threading.Lock())
        try:
            return self._execute(lock, key, scope, fp, fn)
        finally:
            with self._mu:  # the outcome is stored: later requests find it in the log
                if self._locks.get(key) is lock:
                    del self._locks[key]

    def _execute(self, lock: threading.Lock, key: str, scope: str, fp: str, fn) -> tuple[int, dict, bool]:
        with lock:
            hit = self.log.get_idempotent(key)
            if hit is not None:
                h_scope, h_fp, status, body = hit
                if (h_scope, h_fp) != (scope, fp):
                    raise InvalidInputError(f"Idempotency-Key {key!r} was used for a different command ({h_scope})")
                self.log.record("event", "idempotent_replay", {"key": key, "scope": scope, "status": status})
                return status, body, True
            try:
                out = fn()
                status, body = 200, out.model_dump(mode="json") if isinstance(out, BaseModel) else out
            except ManwayError as e:
                status, body = body_for(e)
            self.executions += 1
            self.log.put_idempotent(key, scope, fp, status, body)
            return status, body, False
