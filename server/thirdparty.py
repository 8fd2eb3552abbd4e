"""The private surfaces of viser and uvicorn that the console relies on, all in this module.

Neither library has a public API for these jobs (read in viser 1.1.1 and uvicorn 0.58.0):

- **viser** has no handshake hook and no way to close its own HTTP page. The public
  ``ViserServer.on_client_connect`` runs after viser's own callback has queued the scene for
  the new client, and its ``ClientHandle`` carries no request headers; the ``websockets``
  server that viser starts is kept in a local variable of its thread, and its
  ``process_request`` (viser's file server) answers any Host. So the 3D view
  (``server/view/viewer.py``) puts a callback *first* in ``WebsockServer._client_connect_cb``
  (before the client's message producers start: nothing is sent yet), reads the handshake's
  headers from ``WebsockServer._live_connections``, and finds viser's ``websockets`` server
  among the live objects by the port it listens on to replace its ``process_request``.
- **uvicorn** bounds neither the time a connection may take to send its headers nor the
  number of open connections in a way that spares the e-stop (``limit_concurrency`` answers
  every request 503). ``Config(http=...)`` takes a protocol class (public), and
  ``server/api/connections.py`` subclasses ``HttpToolsProtocol`` (the private module
  ``uvicorn.protocols.http.httptools_impl``), using its ``connections``, ``loop``,
  ``transport``, ``cycle`` and the hooks named in :data:`UVICORN_HOOKS`.

:func:`check_viser` and :func:`check_uvicorn` look for every one of those pieces and raise
:class:`UnavailableError` naming what is missing and the versions this was written against;
the viewer and the server call them as they start, so a newer viser or uvicorn that moves any
of it stops the console with that message instead of leaving the view's guard or the
connection limits silently off. ``tests/server/test_thirdparty.py`` runs both checks and the
behaviour they protect, so such an upgrade fails there first (``make test-latest``).
"""

from __future__ import annotations

import gc
import inspect
from importlib.metadata import version
from typing import Any

from manway.twin.errors import UnavailableError

# the versions these private surfaces were read from (constraints.txt pins the same)
WRITTEN_FOR = {"viser": "1.1.1", "uvicorn": "0.58.0", "websockets": "16.1.1"}
UVICORN_HOOKS = ("connection_made", "connection_lost", "on_headers_complete", "on_response_complete",
                 "handle_websocket_upgrade")


def _missing(lib: str, what: list[str]) -> None:
    if what:
        raise UnavailableError(
            f"{lib} {version(lib)} lacks the private {', '.join(what)} that manway.server.thirdparty "
            f"relies on (written for {lib} {WRITTEN_FOR[lib]}): pin {lib}=={WRITTEN_FOR[lib]} or port "
            "server/thirdparty.py to the new version")


# --- viser ------------------------------------------------------------------------------------
def check_viser(server: Any) -> None:
    """That ``server`` (a started ``viser.ViserServer``) has the private pieces used here."""
    ws = getattr(server, "_websock_server", None)
    missing = []
    if ws is None:
        missing.append("ViserServer._websock_server")
    else:
        if not isinstance(getattr(ws, "_client_connect_cb", None), list):
            missing.append("WebsockServer._client_connect_cb (a list)")
        if not isinstance(getattr(ws, "_live_connections", None), dict):
            missing.append("WebsockServer._live_connections (a dict)")
    _missing("viser", missing)


def on_connect_first(server: Any, callback) -> None:
    """Run ``callback(connection)`` (may be async) for each new viser client before viser's own
    connection callbacks, i.e. before anything is queued for it."""
    check_viser(server)
    server._websock_server._client_connect_cb.insert(0, callback)


def handshake_of(server: Any, client_id: int):
    """The ``websockets`` connection of viser client ``client_id`` (its ``.request`` holds the
    handshake's headers; ``.close()`` ends it), or None if it is gone."""
    return server._websock_server._live_connections.get(client_id)


def viser_http_server(port: int):
    """The ``websockets.asyncio.server.Server`` that viser listens with on ``port``."""
    from websockets.asyncio.server import Server

    # issubclass(type(o), ...), not isinstance: isinstance reads each object's __class__, and some
    # warn when read (torch.distributed.reduce_op, a FutureWarning on every `manway serve`)
    found = [o for o in gc.get_objects() if issubclass(type(o), Server)
             and any(s.getsockname()[1] == port for s in (o.server.sockets if o.server else ()))]
    if len(found) != 1:
        raise UnavailableError(f"the viser server on port {port} was not found among the live websockets servers "
                               f"({len(found)} candidates; written for websockets {WRITTEN_FOR['websockets']}): "
                               "its HTTP page cannot be closed")
    if not hasattr(found[0], "process_request"):
        _missing("websockets", ["Server.process_request"])
    return found[0]


# --- uvicorn ----------------------------------------------------------------------------------
def http_protocol_base() -> type:
    """uvicorn's httptools protocol class, after :func:`check_uvicorn`."""
    check_uvicorn()
    from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol

    return HttpToolsProtocol


def check_uvicorn() -> None:
    """That uvicorn's httptools protocol has the hooks and state ``connections.py`` uses."""
    try:
        from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol
    except ImportError as e:
        raise UnavailableError(f"uvicorn {version('uvicorn')}: uvicorn.protocols.http.httptools_impl."
                               f"HttpToolsProtocol is gone ({e}; written for uvicorn {WRITTEN_FOR['uvicorn']})") from e
    missing = [f"HttpToolsProtocol.{h}" for h in UVICORN_HOOKS if not callable(getattr(HttpToolsProtocol, h, None))]
    src = inspect.getsource(HttpToolsProtocol)  # the state it keeps, by the names connections.py reads
    missing += [f"HttpToolsProtocol.{a}" for a in ("connections", "loop", "transport", "cycle")
                if f"self.{a} =" not in src and f"self.{a}: " not in src]
    if "response_complete" not in src:
        missing.append("RequestResponseCycle.response_complete")
    _missing("uvicorn", missing)
