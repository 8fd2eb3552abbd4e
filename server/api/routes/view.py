"""The live view for the operator page: the 3D view's address and the camera images."""

from __future__ import annotations

import io
import time

import numpy as np
from fastapi import APIRouter, Request
from fastapi.responses import Response
from PIL import Image

from server.api.deps import READ

router = APIRouter(prefix="/api", tags=["view"], dependencies=READ)


@router.get("/viewer")
def get_viewer(request: Request) -> dict:
    """Where the live 3D view (viser) is served on this origin, and how many browsers show it."""
    viewer = getattr(request.app.state, "viewer", None)
    if viewer is None:
        return {"enabled": False, "path": None, "clients": 0}
    return {"enabled": True, "path": "/viser/", "clients": viewer.clients()}


FRAME_REUSE_S = 0.25  # the colour and depth images of one refresh come from one render


def _frame(request: Request):
    """A frame rendered off the sim lock, shared by the requests of the next quarter second."""
    state = request.app.state
    last = getattr(state, "camera_frame", None)
    now = time.monotonic()
    if last is not None and now - last[0] < FRAME_REUSE_S:
        return last[1]
    frame = state.console.sim.render_rgbd()
    state.camera_frame = (now, frame)
    return frame


def _image(img: np.ndarray, fmt: str) -> Response:
    """``img`` encoded as ``"JPEG"`` (quality 85) or ``"PNG"``, not to be cached."""
    buf = io.BytesIO()
    Image.fromarray(img).save(buf, format=fmt, **({"quality": 85} if fmt == "JPEG" else {}))
    return Response(buf.getvalue(), media_type=f"image/{fmt.lower()}", headers={"Cache-Control": "no-store"})


@router.get("/camera/color.jpg", response_class=Response)
def get_color(request: Request) -> Response:
    """The D435i colour image now (1280 x 720 JPEG)."""
    return _image(_frame(request).color, "JPEG")


@router.get("/camera/depth.png", response_class=Response)
def get_depth(request: Request) -> Response:
    """The D435i depth image now, 0-3 m mapped to grey levels (holes black), PNG."""
    depth = _frame(request).depth
    grey = np.where(depth > 0, 255 - np.clip(depth / 3.0, 0, 1) * 235, 0).astype(np.uint8)
    return _image(grey, "PNG")


@router.get("/camera/perceived.jpg", response_class=Response, responses={404: {"description": "no PERCEIVE result"}})
def get_perceived(request: Request) -> Response:
    """The colour image now with the compartment drawn where PERCEIVE estimated it (the
    hold after PERCEIVE: where the dots miss the compartment, the estimate is off)."""
    from server.view.overlay import draw_model
    from twin.errors import NotFoundError
    from twin.transforms import make_transform

    res = request.app.state.console.machine.results.get("PERCEIVE") or {}
    if not res.get("position_m"):
        raise NotFoundError("no perceived compartment in this run (PERCEIVE has no result)")
    frame = _frame(request)
    t_wc = make_transform(np.array(res["position_m"]), np.array(res["quat_wxyz"]))
    return _image(draw_model(frame.color, frame.k_color, frame.t_world_color, t_wc), "JPEG")
