"""The live view for the operator page: the 3D view's address and the camera images."""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.responses import Response

from manway.server.api import schemas as s
from manway.server.api.deps import READ, READ_ERRORS

router = APIRouter(prefix="/api", tags=["view"], dependencies=READ, responses=READ_ERRORS)


@router.get("/viewer", response_model=s.ViewerOut)
def get_viewer(request: Request) -> dict:
    """Where the live 3D view (viser) is served on this origin, and how many browsers show it."""
    viewer = getattr(request.app.state, "viewer", None)
    if viewer is None:
        return {"enabled": False, "path": None, "clients": 0}
    return {"enabled": True, "path": "/viser/", "clients": viewer.clients()}


def _image(data: bytes, media_type: str) -> Response:
    return Response(data, media_type=media_type, headers={"Cache-Control": "no-store"})


@router.get("/camera/color.jpg", response_class=Response,
            responses={200: {"content": {"image/jpeg": {"schema": {"type": "string", "format": "binary"}}}}})
def get_color(request: Request) -> Response:
    """The D435i colour image now (1280 x 720 JPEG; requests at the same moment share one render)."""
    return _image(request.app.state.camera.color_jpeg(), "image/jpeg")


@router.get("/camera/depth.png", response_class=Response,
            responses={200: {"content": {"image/png": {"schema": {"type": "string", "format": "binary"}}}}})
def get_depth(request: Request) -> Response:
    """The D435i depth image now, 0-3 m mapped to grey levels (holes black), PNG."""
    return _image(request.app.state.camera.depth_png(), "image/png")


@router.get("/camera/overview.jpg", response_class=Response,
            responses={200: {"content": {"image/jpeg": {"schema": {"type": "string", "format": "binary"}}}}})
def get_overview(request: Request) -> Response:
    """The cell seen from straight above now (360 x 240 JPEG, MuJoCo's render): the robot,
    the dam's stand and the man-way, the compartment's wall across the top; the page's
    overview inset beside the 3D view (requests within 0.5 s share one render)."""
    return _image(request.app.state.overview.jpeg(), "image/jpeg")


@router.get("/camera/perceived.jpg", response_class=Response,
            responses={200: {"content": {"image/jpeg": {"schema": {"type": "string", "format": "binary"}}}},
                       404: {"model": s.ErrorOut}})
def get_perceived(request: Request) -> Response:
    """The colour image now with the compartment drawn where PERCEIVE estimated it (the
    hold after PERCEIVE: where the dots miss the compartment, the estimate is off); 404
    before PERCEIVE has a result in this run."""
    from manway.server.task.models import Phase
    from manway.server.view.camera import encode
    from manway.server.view.overlay import draw_model
    from manway.twin.errors import NotFoundError

    res = request.app.state.console.machine.results.get(Phase.PERCEIVE)
    if res is None:
        raise NotFoundError("no perceived compartment in this run (PERCEIVE has no result)")
    frame = request.app.state.camera.frame()
    drawn = draw_model(frame.color, frame.k_color, frame.t_world_color, res.pose_w.transform())
    return _image(encode(drawn, "JPEG"), "image/jpeg")
