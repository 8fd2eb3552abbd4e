"""Command ownership: one station holds command, the others watch.

A station takes command when nobody holds it (:meth:`CommandSeat.claim`, or implicitly with
its first command: a script that never heard of stations keeps working), hands it over by
request and grant (:meth:`request`, :meth:`grant`), gives it up (:meth:`release`), or
another station takes it over without a grant (:meth:`take`, with a reason: logged as a
take-over). Every change is a ``command`` row of the run log naming both stations.

What needs command: every command that can move the robot or change the task, releasing a
stop (``reset``) included. What never does: the stop itself (any station, any client, with
or without the token), reading, and asking for command. Who latched the current stop is
kept (:attr:`stop_by`), so a script can see that it would release an operator's stop.
"""

from __future__ import annotations

import threading
import time

from manway.server.actor import Actor
from manway.twin.errors import StateError


class CommandSeat:
    def __init__(self, log_row):
        """``log_row(name, payload)``: writes one ``command`` row (queued, never failing)."""
        self._row = log_row
        self._lock = threading.Lock()
        self.holder: Actor | None = None
        self.since: float | None = None
        self.request_by: Actor | None = None
        self.request_at: float | None = None
        self.stop_by: dict | None = None  # who latched the stop now in force: station, client, via, at

    # --- what the routes ask ------------------------------------------------------------
    def status(self) -> dict:
        with self._lock:
            return {"holder": None if self.holder is None else self.holder.to_dict(), "since": self.since,
                    "request": None if self.request_by is None else {**self.request_by.to_dict(),
                                                                      "at": self.request_at},
                    "stop_by": self.stop_by}

    def words(self) -> str:
        """Who commands, in words (the 409s say it)."""
        h = self.holder
        return "nobody holds command" if h is None else f"{h.words()} holds command"

    def check(self, actor: Actor, what: str) -> None:
        """``actor`` may command (taking command when nobody holds it); StateError saying who
        holds command and how to get it otherwise."""
        with self._lock:
            if self.holder is None:
                self._set(actor)
                implicit = True
            elif self.holder == actor:
                return
            else:
                raise StateError(f"cannot {what}: {self.holder.words()} holds command; this is {actor.words()}. "
                                 "Ask for it (POST /api/command/request, granted by that station) or take it over "
                                 "(POST /api/command/take, logged)")
        if implicit:
            self._row("command_claimed", {"station": actor.station, "client": actor.client, "implicit": True,
                                          "with": what})

    def claim(self, actor: Actor) -> dict:
        """Take command when nobody holds it (or ``actor`` already does); StateError otherwise."""
        with self._lock:
            if self.holder is not None and self.holder != actor:
                raise StateError(f"cannot take command: {self.holder.words()} holds it; ask for it "
                                 "(POST /api/command/request) or take it over (POST /api/command/take)")
            again = self.holder == actor
            self._set(actor)
        if not again:
            self._row("command_claimed", {"station": actor.station, "client": actor.client, "implicit": False})
        return self.status()

    def request(self, actor: Actor) -> dict:
        """Ask the holder for command (it is ``actor``'s at once when nobody holds it)."""
        with self._lock:
            holder = self.holder
            if holder is not None and holder != actor:
                self.request_by, self.request_at = actor, time.time()
        if holder is None:
            return self.claim(actor)
        if holder != actor:
            self._row("command_requested", {"station": actor.station, "client": actor.client,
                                            "holder": holder.to_dict()})
        return self.status()

    def grant(self, actor: Actor) -> dict:
        """The holder hands command to the station that asked for it."""
        with self._lock:
            if self.holder != actor:
                raise StateError(f"cannot grant command: {self.words()}; only the holder grants it")
            if self.request_by is None:
                raise StateError("cannot grant command: no station has asked for it")
            to = self.request_by
            self._set(to)
        self._row("command_granted", {"from": actor.to_dict(), "to": to.to_dict()})
        return self.status()

    def release(self, actor: Actor) -> dict:
        with self._lock:
            if self.holder != actor:
                raise StateError(f"cannot release command: {self.words()}")
            self.holder, self.since, self.request_by, self.request_at = None, None, None, None
        self._row("command_released", actor.to_dict())
        return self.status()

    def take(self, actor: Actor, reason: str) -> dict:
        """Take command without a grant: logged as a take-over, naming the station it was taken from."""
        with self._lock:
            before = self.holder
            self._set(actor)
        self._row("command_taken", {"station": actor.station, "client": actor.client, "reason": reason,
                                    "from": None if before is None else before.to_dict()})
        return self.status()

    def stopped(self, by: dict) -> None:
        """A stop latched (``by``: station, client, via); the first stop of a latch is kept."""
        with self._lock:
            if self.stop_by is None:
                self.stop_by = {**by, "at": time.time()}

    def released(self) -> None:
        with self._lock:
            self.stop_by = None

    def _set(self, actor: Actor) -> None:  # under the lock
        self.holder, self.since = actor, time.time()
        if self.request_by == actor:
            self.request_by, self.request_at = None, None
