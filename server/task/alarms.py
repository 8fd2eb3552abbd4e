"""The alarm list (NUREG-0700 §4 style): each alarm has a priority, the time it was raised,
the data behind it, its acknowledgement (who, when) and its return to normal (when its
condition cleared). An alarm leaves the list once it is both acknowledged and back to
normal; the run log keeps its raise, acknowledgement and clearing (``event`` rows
``alarm_raised``, ``alarm_acknowledged``, ``alarm_cleared``).

Alarms are conditions that need the operator (an e-stop latched, a fault, the clearance
under its margin, a dropped dam, the stop line or the run log failing); the timeline's
events are what happened, and the page's notices are passing information. The conditions
are read from the console every ``period_s`` (:meth:`AlarmList.evaluate` with the active
conditions).
"""

from __future__ import annotations

import itertools
import threading
import time
from collections.abc import Callable

from manway.twin.errors import NotFoundError

PRIORITIES = {1: "high", 2: "medium", 3: "low"}
KEPT = 200  # alarms kept after they left the list (acknowledged and back to normal)


class AlarmList:
    def __init__(self, conditions: Callable[[], dict[str, dict]], log_row: Callable[[str, dict], None],
                 period_s: float = 0.2, clear_after_s: float = 2.0):
        """``conditions()``: the active conditions now, by key: ``{"priority", "text", "data"}``;
        ``log_row(name, payload)``: one run-log event row (queued). Against chattering: a
        condition clears only once it has been gone ``clear_after_s``, and one that comes
        back while its alarm is still in the list (not yet acknowledged) raises that alarm
        again (``returns`` counts it) instead of a new one."""
        self._conditions, self._row, self.period_s, self.clear_after_s = conditions, log_row, period_s, clear_after_s
        self._gone_since: dict[str, float] = {}
        self._lock = threading.Lock()
        self._ids = itertools.count(1)
        self._alarms: dict[int, dict] = {}  # in the list
        self._active: dict[str, int] = {}  # condition key -> alarm id while it is active
        self._gone: list[dict] = []
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.version = 0  # bumped by every change (telemetry sends the list when it changes)

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="manway-alarms", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)

    def _run(self) -> None:
        while not self._stop.wait(self.period_s):
            try:
                self.evaluate(self._conditions())
            except Exception:  # noqa: BLE001  (a condition read during a restart: next period)
                continue

    def evaluate(self, active: dict[str, dict]) -> None:
        """Raise an alarm for each new condition, clear those whose condition went."""
        now = time.time()
        rows = []
        with self._lock:
            for key, c in active.items():
                self._gone_since.pop(key, None)
                if key not in self._active:
                    back = next((a for a in self._alarms.values() if a["key"] == key and not a["active"]), None)
                    if back is not None:  # it came back before it was acknowledged: the same alarm again
                        back["active"], back["cleared"] = True, None
                        back["returns"] = back.get("returns", 0) + 1
                        self._active[key] = back["id"]
                        rows.append(("alarm_raised", {"id": back["id"], "key": key, "again": back["returns"]}))
                        continue
                if key in self._active:
                    a = self._alarms[self._active[key]]
                    if c.get("priority", a["priority"]) < a["priority"]:  # it got worse
                        a["priority"], a["text"], a["data"] = c["priority"], c["text"], c.get("data") or {}
                        self.version += 1
                    continue
                aid = next(self._ids)
                a = {"id": aid, "key": key, "priority": int(c.get("priority", 2)), "text": c["text"],
                     "data": dict(c.get("data") or {}), "raised": now, "active": True, "cleared": None,
                     "acknowledged": None, "acknowledged_by": None, "returns": 0}
                self._alarms[aid] = a
                self._active[key] = aid
                rows.append(("alarm_raised", {k: a[k] for k in ("id", "key", "priority", "text", "data")}))
            for key in [k for k in self._active if k not in active]:
                if now - self._gone_since.setdefault(key, now) < self.clear_after_s:
                    continue  # not gone long enough: no chattering
                self._gone_since.pop(key, None)
                a = self._alarms[self._active.pop(key)]
                a["active"], a["cleared"] = False, now
                rows.append(("alarm_cleared", {"id": a["id"], "key": key, "after_s": now - a["raised"]}))
                self._drop_if_done(a)
            if rows:
                self.version += 1
        for name, payload in rows:
            self._row(name, payload)

    def acknowledge(self, alarm_id: int, by: dict) -> dict:
        """The operator has seen alarm ``alarm_id``; NotFoundError when it is not in the list."""
        with self._lock:
            a = self._alarms.get(alarm_id)
            if a is None:
                raise NotFoundError(f"no alarm {alarm_id} in the list (it may have been acknowledged and cleared); "
                                    f"the list has {sorted(self._alarms) or 'none'}")
            first = a["acknowledged"] is None
            if first:
                a["acknowledged"], a["acknowledged_by"] = time.time(), by
                self.version += 1
            out = dict(a)
            self._drop_if_done(a)
        if first:
            self._row("alarm_acknowledged", {"id": alarm_id, "key": out["key"], "by": by})
        return out

    def _drop_if_done(self, a: dict) -> None:  # under the lock
        if not a["active"] and a["acknowledged"] is not None:
            self._alarms.pop(a["id"], None)
            self._gone.append(a)
            del self._gone[:-KEPT]

    def listing(self, include_gone: bool = False) -> list[dict]:
        """The list: highest priority first, then the newest; with ``include_gone`` the ones
        that left it too (newest first)."""
        with self._lock:
            now = sorted((dict(a) for a in self._alarms.values()), key=lambda a: (a["priority"], -a["raised"]))
            gone = [dict(a) for a in reversed(self._gone)] if include_gone else []
        return now + gone

    def summary(self) -> dict:
        with self._lock:
            alarms = list(self._alarms.values())
            return {"version": self.version, "in_list": len(alarms),
                    "unacknowledged": sum(a["acknowledged"] is None for a in alarms),
                    "active": sum(a["active"] for a in alarms),
                    "highest": min((a["priority"] for a in alarms if a["active"] or a["acknowledged"] is None),
                                   default=None)}
