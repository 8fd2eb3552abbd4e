"""The private surfaces of viser and uvicorn (``manway.server.thirdparty``): present in the
versions installed, pinned where they were read, and a missing piece is named. What they are
used for is tested where it is used: tests/server/view/test_viewer.py (the viser port closed
to all but the console) and tests/server/api/test_connections.py (the headers deadline and
the connection cap)."""

import contextlib
import io
import re
import warnings
from pathlib import Path

import pytest
import viser

from manway.server import thirdparty
from manway.server.api.connections import guarded_http
from manway.twin.errors import UnavailableError

ROOT = Path(__file__).resolve().parents[2]


def test_the_surfaces_were_read_from_the_versions_the_lock_pins():
    """A new viser, uvicorn or websockets in constraints.txt (make lock) must come with a
    reading of server/thirdparty.py against it: this fails until WRITTEN_FOR says so."""
    pins = dict(re.findall(r"^([A-Za-z0-9_.-]+)==(\S+)$", (ROOT / "constraints.txt").read_text(), re.M))
    for lib, ver in thirdparty.WRITTEN_FOR.items():
        assert pins.get(lib) == ver, f"constraints.txt pins {lib}=={pins.get(lib)}; thirdparty.py was read from {ver}"


def test_uvicorns_protocol_has_every_hook_and_field_the_guard_uses():
    thirdparty.check_uvicorn()
    cls = guarded_http(1.0, 10)
    assert cls.__mro__[1] is thirdparty.http_protocol_base()  # uvicorn's own class, subclassed once
    for hook in thirdparty.UVICORN_HOOKS:  # each one the guard overrides (and calls through super())
        assert hook in vars(cls), hook


def test_a_started_viser_server_has_its_connection_table_and_a_findable_websockets_server():
    with contextlib.redirect_stdout(io.StringIO()):
        server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        thirdparty.check_viser(server)
        ws = thirdparty.viser_http_server(server.get_port())
        assert callable(ws.process_request)  # viser's file server, which the view replaces
        assert thirdparty.handshake_of(server, 12345) is None  # no such client
        calls = []
        thirdparty.on_connect_first(server, calls.append)
        assert server._websock_server._client_connect_cb[0] == calls.append
    finally:
        server.stop()


def test_finding_viser_s_server_reads_no_other_objects_attributes():
    """The search goes through every live object; torch's deprecated ``reduce_op`` warns when its
    ``__class__`` is read, which isinstance does: `manway serve` printed a FutureWarning."""
    import torch.distributed  # noqa: F401  (its deprecated reduce_op among the live objects)

    with contextlib.redirect_stdout(io.StringIO()):
        server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            thirdparty.viser_http_server(server.get_port())
    finally:
        server.stop()


def test_a_missing_piece_is_named_with_the_version_it_was_read_from():
    class NotViser:
        _websock_server = type("Ws", (), {"_client_connect_cb": (), "_live_connections": {}})()

    with pytest.raises(UnavailableError, match=r"_client_connect_cb \(a list\).*written for viser 1\.1\.1"):
        thirdparty.check_viser(NotViser())
    with pytest.raises(UnavailableError, match="ViserServer._websock_server"):
        thirdparty.check_viser(object())
    with pytest.raises(UnavailableError, match="was not found"):
        thirdparty.viser_http_server(1)  # nothing of viser's listens there
