"""Drive the operator page in headless Chromium like an operator: the browser test and
``manway screenshots`` both use this. Debian's chromium, driven by Playwright."""

from __future__ import annotations

import time
from pathlib import Path

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--no-first-run", "--disable-quic",
        "--use-gl=swiftshader", "--enable-unsafe-swiftshader"]


def wait_text(page, selector: str, want: set[str], timeout_s: float) -> str:
    t0 = time.time()
    text = ""
    while time.time() - t0 < timeout_s:
        text = page.inner_text(selector).strip()
        if text in want:
            return text
        page.wait_for_timeout(100)
    raise AssertionError(f"{selector} never showed {want}; last {text!r}")


def dismiss_notices(page) -> None:
    """Close the 3D view's notices (viser warns of software WebGL in headless Chromium),
    which would cover the scene in the screenshots."""
    buttons = page.frame_locator("#viser").locator(".mantine-Notification-closeButton")
    for k in range(buttons.count()):
        buttons.nth(k).click(timeout=2000)


def run_task(page, out_dir: Path | None, timeout_s: float = 600) -> dict:
    """Click 'Run whole task', screenshot during INSERT and at DONE (the whole page, with
    the results and the Table 4 metrics); returns what was seen."""
    seen = {}
    dismiss_notices(page)
    page.click("#run-all")
    state = wait_text(page, "#task-state", {"INSERT", "FAULT", "DONE"}, timeout_s)
    seen["reached"] = state
    if state == "INSERT" and out_dir is not None:
        page.wait_for_timeout(800)
        page.screenshot(path=str(out_dir / "console_insert.png"))
    seen["final"] = wait_text(page, "#task-state", {"DONE", "FAULT", "ESTOP"}, timeout_s)
    page.wait_for_timeout(1500)  # the results and the metrics table refresh every second
    if out_dir is not None:
        page.screenshot(path=str(out_dir / f"console_{seen['final'].lower()}.png"), full_page=True)
    seen["metrics"] = page.inner_text("#metrics")
    seen["table4"] = {r[0]: r[1:] for r in page.eval_on_selector_all(
        "#metrics tbody tr", "rows => rows.map(r => [...r.children].map(c => c.textContent))")}
    seen["fault"] = page.inner_text("#fault")
    return seen


def estop_during(page, phase: str = "INSERT", timeout_s: float = 600) -> str:
    """Reset, run again, press Space during ``phase`` once the telemetry shows the arm
    moving (so the stop interrupts a motion); returns the state shown after."""
    page.click("#reset")
    page.wait_for_timeout(500)
    page.click("#scene-reset")
    page.wait_for_timeout(1000)
    page.click("#run-all")
    wait_text(page, "#task-state", {phase}, timeout_s)
    t0 = time.time()
    while "arm moving" not in page.inner_text("#telemetry") and time.time() - t0 < 30:
        if page.inner_text("#task-state").strip() != phase:
            raise AssertionError(f"{phase} ended before the arm moved")
        page.wait_for_timeout(20)
    page.keyboard.press("Space")
    return wait_text(page, "#task-state", {"ESTOP"}, 10)
