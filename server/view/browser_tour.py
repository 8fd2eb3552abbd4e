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


# --- the job's tour: a two-segment install from the page -------------------------------------------
def _step(job: dict, action: str, segment: int | None) -> int:
    return next(s["index"] for s in job["progress"]["procedure"]["steps"]
                if s["action"] == action and s["segment"] == segment)


def _job_shots(page, out_dir: Path | None, name: str, sizes=((1600, 1000), (1024, 768)),
               check: Callable | None = None) -> None:
    """The procedure view (the job's section scrolled into sight) at each size: a screenshot
    ``{name}-{w}x{h}.png`` and ``check(page, label)`` there; the page back at its first size."""
    first = page.viewport_size
    for w, h in sizes:
        page.set_viewport_size({"width": w, "height": h})
        page.wait_for_timeout(300)
        page.locator("#job").scroll_into_view_if_needed()
        shot(page, out_dir, f"{name}-{w}x{h}.png")
        if check is not None:
            check(page, f"{name} at {w}x{h}")
    page.set_viewport_size(first)


DEEP_M = 0.15  # how far past the man-way's front face the tour stops segment 2's INSERT [m]


def job_tour(page, get: Callable[[str], dict], out_dir: Path | None = None, check: Callable | None = None,
             timeout_s: float = 900.0) -> dict:
    """Drive a two-segment install job from the operator page (logged in, in command, the
    console IDLE on a two-segment site) like an operator: the hold before INSERT set on the
    page, the job started there, segment 1's hold approved, segment 2's hold approved and the
    robot e-stopped from the page during segment 2's INSERT deep in the man-way, the stop released and the job resumed
    from the page, to its end. ``get(path)``: the REST API's answer (JSON) to read where the
    console stands. Screenshots of the procedure view (``out_dir``, when given) at 1600 x 1000
    and 1024 x 768 on the hold, at the stop and at the end; ``check(page, label)`` runs at
    each. What the page showed on the way, for a test to assert."""
    seen: dict = {}
    job = lambda: get("/api/job")  # noqa: E731
    wait_for("the job's start control", lambda: page.locator("#job-manways input").count() > 0
             and page.is_enabled("#job-start"), 60, page)
    seen["manways"] = page.inner_text("#job-manways")
    seen["start_label"] = page.inner_text("#job-start")
    if not page.is_checked("#hold-insert"):
        page.click("#hold-insert")
    wait_for("the hold before INSERT set", lambda: get("/api/task")["holds"]["before_insert"], 20, page)
    page.click("#job-start")
    j = wait_for("the job running", lambda: (lambda j: j if j["state"] in ("running", "holding") else None)(job()),
                 60, page)
    ins0, ins1 = _step(j, "INSERT", 0), _step(j, "INSERT", 1)
    seen["steps"] = [(s["action"], s["segment"], s["manway"]) for s in j["progress"]["procedure"]["steps"]]

    seen["replanned"] = []

    def replan_if_no_passage(j: dict) -> bool:
        """INSERT found no verified passage in its planner's budget (the fallback's 5 s of wall
        time, short on a loaded host) and nothing moved: the operator resumes from the page
        (the machine's resume plans it again), at most four times per tour."""
        if j["state"] != "stopped" or "no verified passage" not in j["reason"] or len(seen["replanned"]) >= 4:
            return False
        wait_for("the resume offered after a planning stop", lambda: page.is_enabled("#job-resume"), 120, page, 0.2)
        seen["replanned"].append(j["reason"][:160])
        page.click("#job-resume")
        wait_for("the job resumed", lambda: job()["state"] != "stopped", 60, page, 0.1)
        return True

    def holding_at(k: int):
        j = job()
        if replan_if_no_passage(j):
            return None
        assert j["state"] not in ("stopped", "cancelled", "done"), (j["state"], j["reason"])
        return j if j["state"] == "holding" and j["current"] == k else None

    wait_for("the hold before segment 1's INSERT", lambda: holding_at(ins0), timeout_s, page, 0.5)
    li = f"#job-steps li[data-step='{ins0}']"
    wait_for("the held step on the page", lambda: page.get_attribute(li, "data-state") == "holding", 10, page)
    seen["hold_state"], seen["hold_step"] = page.inner_text("#job-state"), page.inner_text(li)
    seen["holds"] = page.inner_text("#job-holds")
    seen["done_before_hold"] = page.locator("#job-steps li[data-state='done']").count()
    seen["history_before"] = page.inner_text(f"#job-steps li[data-step='{ins0}'] .hist")
    _job_shots(page, out_dir, "job-hold", check=check)
    page.click("#approve")
    j = wait_for("the hold before segment 2's INSERT", lambda: holding_at(ins1), timeout_s, page, 0.5)
    seen["in_place_at_second_hold"] = [s["segment"] for s in j["segments_in_place"]]
    page.click("#approve")
    # the stop deep in the man-way (as tests/server/api/test_job.py: the machine's resume re-plans INSERT
    # from there; a stop just after INSERT began, near home, is resumed with the policy, which needs home)
    wait_for("segment 2's dam deep in the man-way", lambda: (lambda t: t["state"] == "INSERT" and (
        t.get("situation") or {}).get("past_front_face_m", -1) > DEEP_M)(get("/api/task")), 120, page, 0.02)
    page.click("#estop")
    j = wait_for("the job stopped", lambda: (lambda j: j if j["state"] == "stopped" else None)(job()), 60, page)
    seen["stopped_job"] = j
    here = "#job-steps li.stop-here"
    wait_for("the stop marked on the page", lambda: page.locator(here).count() == 1, 10, page)
    seen["stop_step"], seen["stop_state"] = page.inner_text(here), page.inner_text("#job-state")
    seen["stop_data_step"] = int(page.get_attribute(here, "data-step"))
    seen["resume_disabled_in_estop"] = page.is_disabled("#job-resume")
    _job_shots(page, out_dir, "job-stopped", check=check)
    wait_for("Reset allowed", lambda: page.is_enabled("#reset"), 30, page)
    page.click("#reset")
    wait_for("the resume offered on the page", lambda: page.is_enabled("#job-resume"), 180, page, 0.2)
    seen["resume_offer"] = job()["resume"]
    page.click("#job-resume")
    wait_for("the job resumed", lambda: job()["state"] in ("running", "holding", "done"), 60, page, 0.1)
    def ended():
        j = job()
        if replan_if_no_passage(j):
            return None
        return j if j["state"] in ("done", "stopped", "cancelled") else None

    j = wait_for("the job's end", ended, timeout_s, page, 0.5)
    seen["final_job"] = j
    t = get("/api/task")
    seen["final_task"] = {k: t.get(k) for k in ("state", "fault_reason", "phase", "recovered", "interrupted")}
    wait_for("every step done on the page", lambda: page.locator("#job-steps li[data-state='done']").count()
             == len(j["progress"]["steps"]) or j["state"] != "done", 10, page)
    seen["final_states"] = [page.get_attribute(f"#job-steps li[data-step='{k}']", "data-state")
                            for k in range(len(j["progress"]["steps"]))]
    seen["final_state_text"], seen["final_count"] = page.inner_text("#job-state"), page.inner_text("#job-count")
    seen["history_after"] = page.inner_text(f"#job-steps li[data-step='{ins0}'] .hist")
    _job_shots(page, out_dir, "job-done", check=check)
    return seen


def tour_job(out_dir: Path, site: str = "testbed_two", timeout_s: float = 900.0) -> dict:
    """``manway tour job``: a console of ``site`` served here (a fresh log in a temporary
    folder, lockstep), the job's tour (:func:`job_tour`) in Debian's chromium, its
    screenshots in ``out_dir``. What the page showed."""
    import os
    import socket
    import subprocess
    import sys
    import tempfile

    import httpx
    from playwright.sync_api import sync_playwright

    def port() -> int:
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            return s.getsockname()[1]

    out_dir.mkdir(parents=True, exist_ok=True)
    token, p = "tour-token-" + os.urandom(8).hex(), port()
    url, auth = f"http://127.0.0.1:{p}", {"Authorization": f"Bearer {token}"}
    with tempfile.TemporaryDirectory() as tmp:
        env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"), "MANWAY_TOKEN": token,
               "MANWAY_DB_PATH": f"{tmp}/runs.sqlite3", "MANWAY_SITE": site, "MANWAY_STOP_PORT": str(port()),
               "MANWAY_LOCKSTEP": "true", "MANWAY_REALTIME_FACTOR": "0"}
        with open(f"{tmp}/serve.log", "w") as log:
            proc = subprocess.Popen([sys.executable, "-m", "manway.cli", "serve", "--port", str(p)], env=env,
                                    stdout=log, stderr=subprocess.STDOUT)
        try:
            wait_for("the console up", lambda: _up(url), 180, every_s=0.2)
            with sync_playwright() as pw:
                b = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS)
                page = b.new_page(viewport={"width": 1600, "height": 1000})
                page.goto(f"{url}/#token={token}&station=tour")
                wait_text(page, "#command-text", {"in command: tour (this station)"}, 60)
                seen = job_tour(page, lambda path: httpx.get(url + path, headers=auth, timeout=30).json(), out_dir,
                                timeout_s=timeout_s)
                b.close()
        finally:
            proc.terminate()
            proc.wait(timeout=30)
    return seen


def _up(url: str) -> bool:
    import httpx

    try:
        return httpx.get(url + "/api/health", timeout=1).status_code == 200
    except httpx.HTTPError:
        return False
