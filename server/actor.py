"""Who caused a command: the station (named by its operator, or a script's name) and the
client kind (``page`` or ``script``), as a request declares it with the ``X-Manway-Station``
and ``X-Manway-Client`` headers.

The run log names the actor of every row (:meth:`server.runlog.RunLog` ``actor`` hook):
the request's, while one is served (a context variable, copied into the thread pool), else
the actor whose command set the automation going (a run's transitions), else the console
itself. A request without the headers is the script at its peer address
(``script@127.0.0.1``). The station is an agreement between token holders, not a second
credential: the token is what admits a command.
"""

from __future__ import annotations

import re
from contextvars import ContextVar
from dataclasses import dataclass

from manway.twin.errors import InvalidInputError

STATION_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9 ._:@-]{0,39}$")
CLIENTS = ("page", "script")


@dataclass(frozen=True)
class Actor:
    station: str
    client: str  # "page" | "script" | "service"

    def to_dict(self) -> dict:
        return {"station": self.station, "client": self.client}

    def words(self) -> str:
        return f"station {self.station!r} ({self.client})"


CONSOLE = Actor("console", "service")
_current: ContextVar[Actor | None] = ContextVar("manway_actor", default=None)


def parse(station: str | None, client: str | None, peer: str | None) -> Actor:
    """The actor a request declares; InvalidInputError naming what is expected otherwise."""
    kind = (client or "script").strip().lower()
    if kind not in CLIENTS:
        raise InvalidInputError(f"X-Manway-Client must be one of {', '.join(CLIENTS)}, got {client!r}")
    if station is None or not station.strip():
        return Actor(f"{kind}@{peer or 'unknown'}", kind)
    name = station.strip()
    if not STATION_RE.match(name):
        raise InvalidInputError("X-Manway-Station must be 1-40 characters of letters, digits, space and . _ : @ -, "
                                f"starting with a letter or digit; got {name[:60]!r}")
    return Actor(name, kind)


def current() -> Actor | None:
    return _current.get()


def use(actor: Actor | None):
    """Make ``actor`` the current one (this context); the token to :func:`restore`."""
    return _current.set(actor)


def restore(token) -> None:
    _current.reset(token)
