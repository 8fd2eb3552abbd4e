"""A past run replayed in the live 3D view: the robot at one of its recorded samples, drawn
apart from the live robot (violet, translucent, labelled REPLAY), and back to live.

Any logged-in station may replay (it moves nothing; every station's view shows it, labelled);
without the 3D view it is 404."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Path, Request

from manway.server.api import schemas as s
from manway.server.api.deps import READ_ERRORS, TOKEN, Svc, errors
from manway.twin.errors import NotFoundError

RunId = Annotated[int, Path(ge=1, le=2**63 - 1)]
router = APIRouter(prefix="/api", tags=["view"], dependencies=TOKEN, responses=READ_ERRORS)


def _viewer(request: Request):
    viewer = getattr(request.app.state, "viewer", None)
    if viewer is None:
        raise NotFoundError("the console runs without its 3D view (viewer off): nothing to replay in")
    return viewer


@router.post("/runs/{run_id}/replay", response_model=s.ReplayOut, responses=errors(404))
def post_replay(run_id: RunId, body: s.ReplayIn, svc: Svc, request: Request) -> s.ReplayOut:
    """Show run ``run_id``'s robot at trajectory sample ``sample`` in the 3D view, with its
    TCP path up to it (422 naming the range when the run has no such sample)."""
    viewer = _viewer(request)
    m = svc.replay_moment(run_id, body.sample)
    viewer.show_replay(run_id, m.t_s, m.qpos, m.tcp_w, m.path_w)
    return s.ReplayOut(run_id=run_id, sample=body.sample, t_s=m.t_s, phase=m.phase,
                       tcp_w_m=tuple(float(v) for v in m.tcp_w))


@router.post("/replay/end", response_model=s.ReplayOut, responses=errors(404))
def post_replay_end(request: Request) -> s.ReplayOut:
    """Back to the live robot alone in the 3D view."""
    _viewer(request).clear_replay()
    return s.ReplayOut(run_id=None, sample=None, t_s=None, phase=None, tcp_w_m=None)
