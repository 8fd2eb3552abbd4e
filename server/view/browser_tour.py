"""Drive the operator page in headless Chromium like an operator (the browser test and its
screenshots, ``MANWAY_SCREENSHOTS=docs``). Debian's chromium, driven by Playwright; never a
downloaded browser."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--no-first-run", "--disable-quic",
        "--use-gl=swiftshader", "--enable-unsafe-swiftshader"]


def wait_for(what: str, fn: Callable[[], object], timeout_s: float, page=None, every_s: float = 0.05):
    """Poll ``fn`` until it returns something true; that value, or AssertionError naming ``what``."""
    t0, last = time.time(), None
    while time.time() - t0 < timeout_s:
        last = fn()
        if last:
            return last
        if page is not None:
            page.wait_for_timeout(every_s * 1000)
        else:
            time.sleep(every_s)
    raise AssertionError(f"{what} never happened in {timeout_s:.0f} s; last {last!r}")


def wait_text(page, selector: str, want: set[str], timeout_s: float) -> str:
    """Until the element's text is one of ``want``; that text."""
    return wait_for(f"{selector} showing {want}",
                    lambda: (lambda t: t if t in want else None)(page.inner_text(selector).strip()), timeout_s, page)


def dismiss_notices(page) -> None:
    """Close the 3D view's notices (viser warns of software WebGL in headless Chromium),
    which would cover the scene in the screenshots."""
    buttons = page.frame_locator("#viser").locator(".mantine-Notification-closeButton >> visible=true")
    for k in range(buttons.count()):
        buttons.nth(k).click(timeout=2000)


def shot(page, out_dir: Path | None, name: str, full_page: bool = False) -> None:
    """A screenshot ``out_dir/name`` when screenshots are asked for."""
    if out_dir is not None:
        page.screenshot(path=str(out_dir / name), full_page=full_page)


BACKGROUND_RGB = (21, 25, 30)  # the 3D view's background (server.view.viewer.DARK)


def scene_drawn(png: bytes) -> tuple[float, float, float]:
    """Of a screenshot of the 3D view: the shares of its pixels that are its dark background
    (and the floor grid near it), near white (viser's page before the scene arrives) and far
    from both (the twin's meshes)."""
    import io

    import numpy as np
    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.int16)
    diff = np.abs(img - np.array(BACKGROUND_RGB, np.int16)).sum(-1)
    white = (img.min(-1) >= 235).mean()
    return float((diff <= 12).mean()), float(white), float(((diff > 120) & (img.min(-1) < 235)).mean())


def first_render_s(page, url: str, timeout_s: float = 60.0, every_s: float = 0.25) -> float:
    """Seconds from asking ``page`` for ``url`` until its 3D view shows the scene: some of the
    view its dark background (viser's canvas drawn; at least 5 %: the compartment may fill
    much of a close framing), at most a quarter of it white (not viser's empty page) and at
    least 3 % of it the twin's meshes."""
    t0 = time.perf_counter()
    page.goto(url)
    view = page.locator("#viser")
    last = (0.0, 0.0, 0.0)
    while time.perf_counter() - t0 < timeout_s:
        try:
            last = scene_drawn(view.screenshot(timeout=5000, animations="disabled"))
        except Exception:  # noqa: BLE001 - the frame not laid out yet
            last = (0.0, 0.0, 0.0)
        bg, white, meshes = last
        if bg >= 0.05 and white <= 0.25 and meshes >= 0.03:
            return time.perf_counter() - t0
        page.wait_for_timeout(every_s * 1000)
    raise AssertionError(f"the 3D view drew no scene in {timeout_s:.0f} s (last: background {last[0]:.0%}, "
                         f"white {last[1]:.0%}, meshes {last[2]:.0%})")
