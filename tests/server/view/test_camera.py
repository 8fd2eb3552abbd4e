"""The page's camera images: real renders, shared by requests made at the same moment."""

import io
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from PIL import Image


def test_parallel_requests_share_one_render_and_its_bytes(client):
    camera = client.app.state.camera
    n = client.app.state.settings.reads_per_client  # more at once from one address get 429 (test_limits)
    with ThreadPoolExecutor(n) as pool:
        images = list(pool.map(lambda i: client.get(f"/api/camera/color.jpg?i={i}"), range(n)))
    assert n >= 8 and all(r.status_code == 200 and r.headers["content-type"] == "image/jpeg" for r in images)
    assert camera.renders <= 3  # not a frame per request alive at once
    assert len({r.content for r in images}) <= camera.renders
    img = np.asarray(Image.open(io.BytesIO(images[0].content)))
    assert img.shape == (720, 1280, 3) and img.std() > 5  # a real scene, not a blank frame


def test_depth_is_grey_levels_with_holes_black_and_a_later_request_renders_anew(client):
    import time

    camera = client.app.state.camera
    depth = np.asarray(Image.open(io.BytesIO(client.get("/api/camera/depth.png").content)))
    assert depth.shape == (720, 1280) and depth.dtype == np.uint8 and depth.max() <= 255 and (depth > 0).any()
    n = camera.renders
    time.sleep(camera.max_age_s + 0.05)
    client.get("/api/camera/color.jpg")
    assert camera.renders == n + 1
