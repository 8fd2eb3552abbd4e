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
