"""``manway serve``: run the console with uvicorn."""

from __future__ import annotations

import logging
import re
import sys

import uvicorn

from manway.server import memory
from manway.server.api.connections import guarded_http
from manway.server.api.main import create_app
from manway.server.settings import Settings

_TOKEN_IN_QUERY = re.compile(r"([?&](?:token|access_token)=)[^&\s\"']+", re.I)


class RedactTokens(logging.Filter):
    """Takes the token out of uvicorn's log lines: browsers cannot set headers on a WebSocket,
    so the page sends it as ``?token=`` and uvicorn logs every WebSocket's path with its
    query (``docker logs`` and journald would keep it)."""

    def filter(self, record: logging.LogRecord) -> bool:
        msg = record.getMessage()
        if "token=" in msg.lower():
            record.msg, record.args = _TOKEN_IN_QUERY.sub(r"\1<redacted>", msg), ()
        return True


def redact_tokens_in_logs() -> None:
    """Install :class:`RedactTokens` on the loggers uvicorn writes requests to (once)."""
    for name in ("uvicorn.error", "uvicorn.access"):
        log = logging.getLogger(name)
        if not any(isinstance(f, RedactTokens) for f in log.filters):
            log.addFilter(RedactTokens())


def uvicorn_config(app, settings: Settings, log_level: str = "info") -> uvicorn.Config:
    """The server's limits: WebSocket frames up to 1 MiB (larger: close 1009), 32 queued
    messages per socket, a ping every ``ws_ping_interval_s`` (5 s) that must be answered as
    soon (a socket whose reader stopped is closed), idle kept-alive connections closed after 5 s, each request's
    headers within ``header_timeout_s``, at most ``max_connections`` open
    (:mod:`server.api.connections`). No concurrency limit: uvicorn's counts idle and
    WebSocket connections and then refuses every request with 503, the e-stop included.
    Tokens in request paths are redacted from its log lines (:class:`RedactTokens`)."""
    import resource

    fds = resource.getrlimit(resource.RLIMIT_NOFILE)[0]
    cap = min(settings.max_connections, max(16, fds - 256))  # leave files for the log, the models, ...
    config = uvicorn.Config(app, host=settings.host, port=settings.port, log_level=log_level,
                            http=guarded_http(settings.header_timeout_s, cap),
                            ws_max_size=1 << 20, ws_max_queue=32, ws_ping_interval=settings.ws_ping_interval_s,
                            ws_ping_timeout=settings.ws_ping_interval_s,
                            timeout_keep_alive=5, backlog=4096,
                            timeout_graceful_shutdown=5)  # long polls, sockets: never hold a shutdown
    redact_tokens_in_logs()  # after the Config: it sets uvicorn's logging up
    return config


def set_priority(nice: int) -> str:
    """The process's nice value (before any thread is started: they inherit it); what it got."""
    import os

    try:
        os.setpriority(os.PRIO_PROCESS, 0, nice)
        return f"Console priority: nice {nice}"
    except (PermissionError, OSError):
        return (f"Console priority: nice {os.getpriority(os.PRIO_PROCESS, 0)} (nice {nice} needs root or "
                "CAP_SYS_NICE)")


def raise_fd_limit() -> int:
    """Raise the soft limit on open files to the hard one (connections are files); returns it."""
    import resource

    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if soft < hard:
        resource.setrlimit(resource.RLIMIT_NOFILE, (hard, hard))
    return resource.getrlimit(resource.RLIMIT_NOFILE)[0]


def banner(settings: Settings, token: str) -> list[str]:
    """What ``manway serve`` prints at start. The token only when it was generated here (the
    operator has no other way to learn it); one set by ``MANWAY_TOKEN`` is never printed, so
    logs that are kept (``docker logs``, journald) do not hold it."""
    url = f"http://{settings.host}:{settings.port}/"
    if settings.token:
        return [f"Manway console: {url}",
                "Command token: the one set by MANWAY_TOKEN (not printed; the page asks for it)"]
    return [f"Manway console: {url}",
            f"Command token (generated; set MANWAY_TOKEN to fix it): {token}",
            f"Open it with the token: {url}#token={token} "
            "(the page keeps the token for its tab and takes it out of the address bar)"]


def serve(host: str | None = None, port: int | None = None, viser_port: int | None = None) -> int:
    overrides = {k: v for k, v in (("host", host), ("port", port), ("viser_port", viser_port)) if v is not None}
    settings = Settings(**overrides)
    sys.setswitchinterval(0.001)  # hand the GIL over faster: an e-stop never waits 5 ms for it
    if settings.nice:
        print(set_priority(settings.nice), flush=True)
    raise_fd_limit()
    memory.limit_arenas()  # before the app's threads: freed memory stays in few arenas
    app = create_app(settings)
    for line in banner(settings, app.state.token):
        print(line, flush=True)
    uvicorn.Server(uvicorn_config(app, settings)).run()
    return 0
