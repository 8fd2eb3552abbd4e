"""The camera images of the operator page: one render shared by every request that
arrives while it is being made, encoded once per format.

Forty browsers refreshing at once used to make forty renders' worth of frames, copies and
encoders live at the same time (about 580 MB, most of it kept by the allocator after);
now they wait for the one render in progress (or take the last one, if it is younger than
``max_age_s``) and share its encoded bytes.
"""

from __future__ import annotations

import io
import threading
import time

import numpy as np
from PIL import Image


def encode(img: np.ndarray, fmt: str) -> bytes:
    """``img`` as ``"JPEG"`` (quality 85) or ``"PNG"`` bytes."""
    buf = io.BytesIO()
    Image.fromarray(img).save(buf, format=fmt, **({"quality": 85} if fmt == "JPEG" else {}))
    return buf.getvalue()


def depth_grey(depth: np.ndarray) -> np.ndarray:
    """Depth [m] as grey levels: 0-3 m from white to dark grey, holes black (uint8)."""
    return np.where(depth > 0, 255 - np.clip(depth / 3.0, 0, 1) * 235, 0).astype(np.uint8)


class CameraImages:
    """``color_jpeg()`` and ``depth_png()`` of the simulation's camera, shared (see the module)."""

    def __init__(self, sim, max_age_s: float = 0.1):
        self.sim, self.max_age_s = sim, max_age_s
        self._cv = threading.Condition()
        self._frame = None
        self._t = -1e9
        self._gen = 0
        self._busy = False
        self._encoded: dict[str, bytes] = {}  # of generation self._gen only
        self._encode_lock = threading.Lock()
        self.renders = 0

    def _latest(self):
        with self._cv:
            while True:
                if self._frame is not None and time.monotonic() - self._t <= self.max_age_s:
                    return self._frame, self._gen
                if not self._busy:
                    self._busy = True
                    break
                self._cv.wait(timeout=30.0)
        try:
            frame = self.sim.render_rgbd()  # off the sim lock, on the twin's render thread
        finally:
            with self._cv:
                self._busy = False
                self._cv.notify_all()
        with self._cv:
            self._frame, self._t, self._gen = frame, time.monotonic(), self._gen + 1
            self._encoded = {}
            self.renders += 1
            return frame, self._gen

    def _image(self, kind: str) -> bytes:
        frame, gen = self._latest()
        with self._encode_lock:  # one encoder at a time; the others take its bytes
            if gen == self._gen and kind in self._encoded:
                return self._encoded[kind]
            data = encode(frame.color, "JPEG") if kind == "color" else encode(depth_grey(frame.depth), "PNG")
            if gen == self._gen:
                self._encoded[kind] = data
            return data

    def frame(self):
        """The shared frame itself (:class:`twin.camera.RGBDFrame`), for images drawn on it."""
        return self._latest()[0]

    def color_jpeg(self) -> bytes:
        return self._image("color")

    def depth_png(self) -> bytes:
        return self._image("depth")
