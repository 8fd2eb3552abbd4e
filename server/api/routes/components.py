"""Which trained models and planners are loaded, and why any is missing."""

from __future__ import annotations

from fastapi import APIRouter

from manway.server.api import schemas as s
from manway.server.api.deps import READ, READ_ERRORS, Svc

router = APIRouter(prefix="/api", tags=["components"], dependencies=READ, responses=READ_ERRORS)


@router.get("/components", response_model=dict[str, s.ComponentOut])
def get_components(svc: Svc) -> dict:
    """perception, base_placement, navigation, pick, policy: loaded, or why not; and
    stop_line: the stop on its own path, up or why not."""
    out = svc.components.status()
    line = svc.stop_line_status()
    if line is None:
        out["stop_line"] = {"available": False, "reason": "not served (MANWAY_STOP_PORT=0); POST /api/estop stops"}
    else:
        out["stop_line"] = {"available": line["state"] == "up",
                            "reason": f"{line['state']}: POST http://{line['host']}:{line['port']}/estop, pid "
                                      f"{line['pid']}, {line['restarts']} restarts"
                                      + (f", last {line['last_exit']}" if line["last_exit"] else "")}
    return out
