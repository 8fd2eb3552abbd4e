"""The live view for the operator page: the 3D view's address and the camera images."""

from __future__ import annotations

import io

import numpy as np
from fastapi import APIRouter, Request
from fastapi.responses import Response
from PIL import Image

from server.api import schemas as s
from server.api.deps import READ, READ_ERRORS

router = APIRouter(prefix="/api", tags=["view"], dependencies=READ, responses=READ_ERRORS)


@router.get("/viewer", response_model=s.ViewerOut)
def get_viewer(request: Request) -> dict:
    """Where the live 3D view (viser) listens, and how many browsers are connected."""
    viewer = getattr(request.app.state, "viewer", None)
    if viewer is None:
        return {"enabled": False, "port": None, "clients": 0}
    return {"enabled": True, "port": viewer.port, "clients": viewer.clients()}


def _frame(request: Request):
    return request.app.state.console.sim.render_rgbd()  # rendered off the sim lock


def _image(img: np.ndarray, fmt: str) -> Response:
    """``img`` encoded as ``"JPEG"`` (quality 85) or ``"PNG"``, not to be cached."""
    buf = io.BytesIO()
    Image.fromarray(img).save(buf, format=fmt, **({"quality": 85} if fmt == "JPEG" else {}))
    return Response(buf.getvalue(), media_type=f"image/{fmt.lower()}", headers={"Cache-Control": "no-store"})


@router.get("/camera/color.jpg", response_class=Response,
            responses={200: {"content": {"image/jpeg": {"schema": {"type": "string", "format": "binary"}}}}})
def get_color(request: Request) -> Response:
    """The D435i colour image now (1280 x 720 JPEG)."""
    return _image(_frame(request).color, "JPEG")


@router.get("/camera/depth.png", response_class=Response,
            responses={200: {"content": {"image/png": {"schema": {"type": "string", "format": "binary"}}}}})
def get_depth(request: Request) -> Response:
    """The D435i depth image now, 0-3 m mapped to grey levels (holes black), PNG."""
    depth = _frame(request).depth
    grey = np.where(depth > 0, 255 - np.clip(depth / 3.0, 0, 1) * 235, 0).astype(np.uint8)
    return _image(grey, "PNG")
