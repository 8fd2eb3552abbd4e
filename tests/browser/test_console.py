"""The operator's page in a real browser (Debian's Chromium) against a live ``manway serve``
with the real components: the page and its 3D view, the token, offline API docs, the whole
task by clicks through both holds with their decision panels and the summary cards, the stop
key from the 3D view and from a text field mid-INSERT with the recovery after it, the
accessibility scan, and a lost link with the service coming back.

Also: the stop keys never take a key a focused control uses; the alarm list (raised,
acknowledged, back to normal); a second station told who commands, stopping but not
releasing the first's stop; a read-only tab's stop over the stop line.

The tests run in order on one page and one console (each leaves it idle); the page is the
station "desk 1", which takes command at log-in.
``MANWAY_SCREENSHOTS=docs`` writes the README's screenshots (1920 x 1080, 1600 x 1000 and 1024 x 768)."""

import os
import re
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from manway.server.view.browser_tour import CHROMIUM, dismiss_notices, shot, wait_for, wait_text

pytestmark = [pytest.mark.browser,
              pytest.mark.skipif(not Path(CHROMIUM).exists(), reason="Debian's chromium is not installed")]
TOKEN = "browser-test-token-123456"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
DESK1 = {**AUTH, "X-Manway-Station": "desk 1", "X-Manway-Client": "page"}  # the page's station
SCREENS = Path(os.environ["MANWAY_SCREENSHOTS"]) if os.environ.get("MANWAY_SCREENSHOTS") else None


def free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Service:
    """``manway serve`` in a subprocess on a fixed port, stopped and started again at will."""

    def __init__(self, tmp: Path):
        self.tmp, self.port = tmp, free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.env = {**os.environ, "MUJOCO_GL": "egl", "MANWAY_TOKEN": TOKEN, "MANWAY_REALTIME_FACTOR": "4",
                    "MANWAY_DB_PATH": str(tmp / "runs.sqlite3"), "MANWAY_SEED": "5",
                    "MANWAY_STOP_PORT": str(free_port())}  # a port of its own: the console's + 1 may be taken
        self.proc = None

    def start(self) -> None:
        log = open(self.tmp / "serve.log", "a")
        self.proc = subprocess.Popen([sys.executable, "-m", "manway.cli", "serve", "--port", str(self.port)],
                                     env=self.env, stdout=log, stderr=subprocess.STDOUT)
        for _ in range(900):
            try:
                if httpx.get(self.url + "/api/health", timeout=1).status_code == 200:
                    return
            except httpx.HTTPError:
                time.sleep(0.1)
        self.proc.kill()
        raise AssertionError((self.tmp / "serve.log").read_text()[-3000:])

    def stop(self) -> None:
        self.proc.terminate()
        self.proc.wait(timeout=30)

    def task(self) -> dict:
        return httpx.get(self.url + "/api/task", timeout=30).json()  # a read bound, not a timing goal

    def post(self, path: str, body=None) -> httpx.Response:
        return httpx.post(self.url + path, json=body, headers=AUTH, timeout=10)


@pytest.fixture(scope="module")
def service(tmp_path_factory):
    svc = Service(tmp_path_factory.mktemp("browser"))
    svc.start()
    yield svc
    svc.stop()


@pytest.fixture(scope="module")
def page(service, browser):
    pg = browser.new_page(viewport={"width": 1600, "height": 1000})
    pg.goto(f"{service.url}/#token={TOKEN}&station=desk%201")
    yield pg
    pg.close()


def serious(page, **context) -> list:
    """axe-core's serious and critical violations on the page (its 3D view included)."""
    from axe_playwright_python.sync_playwright import Axe

    res = Axe().run(page, **context)
    return [(v["id"], v["impact"], [n["target"] for n in v["nodes"]][:3]) for v in res.response["violations"]
            if v["impact"] in ("serious", "critical")]


def task_is(service, pred, what: str, timeout_s: float = 120) -> dict:
    return wait_for(what, lambda: (lambda t: t if pred(t) else None)(service.task()), timeout_s, every_s=0.02)


def test_the_page_comes_up_live_with_its_3d_view_and_keeps_no_token_in_the_address(service, page):
    page.wait_for_function("window.manwayTelemetryFrames > 20", timeout=30000)  # live telemetry
    assert "token" not in page.url and "token" not in page.evaluate("location.href + JSON.stringify(history.state)")
    assert page.evaluate("sessionStorage.getItem('manway-token')") == TOKEN  # kept for this tab only
    wait_text(page, "#link", {"link: live"}, 10)
    assert "p-ok" in page.get_attribute("#link", "class") and page.inner_text("#token-open") == "desk 1: token: ok"
    wait_text(page, "#command-text", {"in command: desk 1 (this station)"}, 10)  # it took command at log-in
    assert page.inner_text("#task-state") == "IDLE"
    view = page.frame_locator("#viser")
    view.locator("canvas").first.wait_for(timeout=30000)
    view.get_by_text("Control panel").first.wait_for(timeout=30000)  # the server's GUI (docked, minimized) arrived
    wait_for("the 3D view's client", lambda: httpx.get(service.url + "/api/viewer").json()["clients"] >= 1, 30)
    assert page.locator("#cam-color").evaluate("img => img.naturalWidth") == 1280
    dismiss_notices(page)


def test_without_a_token_the_page_watches_but_never_shows_a_green_live(service, browser):
    pg = browser.new_page(viewport={"width": 1024, "height": 768})
    try:
        pg.goto(service.url + "/")
        pg.wait_for_function("window.manwayTelemetryFrames > 5", timeout=30000)
        wait_text(pg, "#link", {"link: live, read-only"}, 10)
        assert "p-ok" not in pg.get_attribute("#link", "class")
        assert pg.inner_text("#token-open") == "log in (watching only)"
        banner = pg.inner_text("#banner")
        assert "can stop the robot" in banner and "not command" in banner and pg.is_disabled("#run-all")
        assert pg.is_enabled("#estop") and "with or without a log-in" in pg.get_attribute("#estop", "title")
        pg.click("#estop")  # any station may stop (the stop line needs no token); releasing needs it
        wait_for("the stop on the line", lambda: "STOPPED (stop line)" in pg.inner_text("#estop-reply"), 10, pg)
        task_is(service, lambda t: t["state"] == "ESTOP", "ESTOP", 10)
        wait_text(pg, "#task-state", {"ESTOP"}, 10)
        assert httpx.post(service.url + "/api/reset", timeout=10).status_code == 401
        refused = httpx.post(service.url + "/api/reset", headers=AUTH, timeout=10)  # a script, not in command
        assert refused.status_code == 409 and refused.json()["in_command"]["station"] == "desk 1"
        assert httpx.post(service.url + "/api/reset", headers=DESK1, timeout=10).status_code == 200
    finally:
        pg.close()


def test_the_api_docs_load_with_the_browser_offline(service, browser):
    """An air-gapped plant network: every request off this host fails; /docs and /redoc
    still render (their assets come from the console, not a CDN)."""
    ctx = browser.new_context()
    outside = []

    def only_here(route):
        if route.request.url.startswith(service.url):
            return route.continue_()
        outside.append(route.request.url)
        return route.abort()

    ctx.route("**/*", only_here)
    pg = ctx.new_page()
    try:
        pg.goto(service.url + "/docs")
        pg.locator(".swagger-ui .info .title").get_by_text("Manway operator console").wait_for(timeout=20000)
        assert pg.locator(".opblock").count() > 20  # the operations rendered from /openapi.json
        pg.goto(service.url + "/redoc")
        pg.locator("h1").get_by_text("Manway operator console").wait_for(timeout=30000)
        assert outside == []
    finally:
        ctx.close()


def test_the_whole_task_by_clicks_through_both_holds_with_their_decision_panels(service, page):
    page.check("#hold-perceive")
    page.check("#hold-insert")
    task_is(service, lambda t: t["holds"] == {"after_perceive": True, "before_insert": True}, "both holds set", 5)
    page.click("#run-all")
    # after PERCEIVE: the perceived compartment over the camera image, the fit against its threshold
    wait_for("the hold after PERCEIVE", lambda: "after PERCEIVE" in page.inner_text("#decision-title"), 120, page)
    assert page.inner_text("#task-state") == "HOLD" and "held" in page.get_attribute("#phase-PERCEIVE", "class")
    page.wait_for_function("document.getElementById('decision-image').naturalWidth === 1280", timeout=20000)
    facts = page.inner_text("#decision-facts")
    assert re.search(r"compartment\s+−?\d+\.\d{3} m, −?\d+\.\d{3} m, −?\d+\.\d°", facts), facts
    assert re.search(r"fitness\s+[01]\.\d\d \(needs ≥ 0\.70\)", facts), facts
    assert re.search(r"nominal\s+2\.600 m, 0\.000 m, 0\.0°", facts), facts  # the layout's, to compare with
    assert re.search(r"deviation\s+\d+ mm, −?\d+\.\d° \(the layout allows ±250 mm per axis, ±10°\)", facts), facts
    assert re.search(r"Approve starts\s+PLAN_BASE, NAVIGATE, PICK \(up to the hold before INSERT\)", facts), facts
    dismiss_notices(page)
    assert serious(page) == []  # the decision panel open
    shot(page, SCREENS, "console_hold.png")
    page.fill("#decision-reason", "the drawn compartment matches the image")
    page.click("#approve")
    # before INSERT: the verified path (drawn in 3D), its minimum clearance and duration
    wait_for("the hold before INSERT", lambda: "before INSERT" in page.inner_text("#decision-title"), 120, page)
    facts = page.inner_text("#decision-facts")
    assert re.search(r"min clearance\s+\d+ mm \(margin 10 mm\)", facts) and re.search(r"duration\s+\d+\.\d s", facts)
    assert re.search(r"Approve starts\s+INSERT: the arm carries the dam into the man-way along this verified path, "
                     r"then ATTACH, RETRACT, about \d+\.\d s", facts), facts
    assert "points" not in facts and ".pt" not in facts  # no counts or file names to decide on
    page.click("#approve")
    wait_for("the clearance gauge", lambda: page.is_visible("#gauge"), 60, page)
    page.wait_for_timeout(600)
    shot(page, SCREENS, "console_insert.png")
    wait_text(page, "#task-state", {"DONE"}, 180)
    page.wait_for_timeout(1500)  # the last result card and the history
    cards = page.inner_text("#cards")
    assert re.search(r"compartment\s+−?\d+\.\d{3} m, −?\d+\.\d{3} m, −?\d+\.\d°", cards), cards
    assert re.search(r"fitness\s+[01]\.\d\d \(ok, ≥ 0\.7\)", cards)
    assert re.search(r"reached within\s+\d+\.\d mm / \d+\.\d\d°", cards)
    assert re.search(r"min clearance\s+\d+ mm \(margin 10 mm\)", cards)
    assert re.search(r"planner\s+passage_dagger, the policy alone", cards), cards
    assert not re.search(r"\d\.\d{5,}", cards)  # no 16-digit floats (the raw data is behind its toggle)
    timeline = page.inner_text("#timeline")
    assert re.search(r"\d\d:\d\d:\d\d The operator approved after PERCEIVE \(the drawn compartment matches", timeline)
    assert "PERCEIVE finished in" in timeline and "The task is done." in timeline
    table = {r[0]: r[1:] for r in page.eval_on_selector_all(
        "#metrics tbody tr", "rows => rows.map(r => [...r.children].map(c => c.textContent))")}
    assert table["Task success"][:2] == ["yes", "1/1 (100.0 %)"], table
    assert table["Perception error rate, translation"][0].endswith(" %")
    events = httpx.get(service.url + "/api/log", params={"kind": "event", "limit": 1000}).json()
    decisions = [(e["payload"]["point"], e["payload"]["decision"], e["payload"]["reason"]) for e in events
                 if e["name"] == "decision"]
    assert decisions == [("after PERCEIVE", "approve", "the drawn compartment matches the image"),
                         ("before INSERT", "approve", "")]
    shot(page, SCREENS, "console_done.png", full_page=True)
    page.uncheck("#hold-perceive")
    page.uncheck("#hold-insert")
    page.click("#reset")
    wait_text(page, "#task-state", {"IDLE"}, 10)


def stop_during_insert(service, page, press, inside: bool) -> None:
    """Once INSERT moves the arm (``inside``: with the dam in the man-way), ``press()`` the
    stop key; the page must show ESTOP and STOPPED from the stop's reply, and the arm must
    stay where it stopped, the dam held."""
    task_is(service, lambda t: t["state"] == "INSERT" and t["busy"] and (t["situation"]["arm_in_manway"] or not inside)
            and httpx.get(service.url + "/api/state").json()["arm_moving"], "INSERT moving the arm", 180)
    press()
    wait_text(page, "#task-state", {"ESTOP"}, 10)
    wait_for("the stop's own reply (the console's or the stop line's, whichever came first)",
             lambda: page.inner_text("#estop-reply").startswith(("STOPPED: zero-velocity commands",
                                                                 "STOPPED (stop line): latched")), 10, page)
    time.sleep(0.5)
    s0 = httpx.get(service.url + "/api/state").json()
    time.sleep(0.5)
    s1 = httpx.get(service.url + "/api/state").json()
    assert s1["stopped"] and max(abs(v) for v in s1["qdot"]) < 0.01
    assert max(abs(a - b) for a, b in zip(s0["q"], s1["q"], strict=True)) < 1e-4  # it stays where it stopped
    assert s1["dam_state"] == "held"
    assert service.task()["interrupted"]["phase"] == "INSERT"


def js_click(page, selector: str) -> None:
    """The button's own click handler, without moving the keyboard focus."""
    page.eval_on_selector(selector, "b => b.click()")


def test_the_stop_key_from_the_3d_view_and_a_text_field_mid_insert_then_a_verified_recovery(service, page):
    page.fill("#seed", "7")
    page.click("#scene-reset")
    task_is(service, lambda t: t["state"] == "IDLE" and t["run_id"] is None, "the new scene", 10)
    page.fill("#seed", str(2**31))  # refused by the server: the reason beside the action, in words
    page.click("#scene-reset")
    # "sent: waiting for the console…" shows while the request is out; then the refusal in words
    wait_for("the refusal", lambda: page.inner_text("#why-scene").startswith("Refused"), 10, page)
    assert page.inner_text("#why-scene") == "Refused: seed: Input should be less than or equal to 2147483647"
    page.fill("#seed", "7")
    page.click("#run-all")
    # the focus in the embedded 3D view, after orbiting it
    box = page.locator("#viser").bounding_box()
    page.mouse.move(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
    page.mouse.down()
    page.mouse.move(box["x"] + box["width"] / 2 + 60, box["y"] + box["height"] / 2 + 20, steps=5)
    page.mouse.up()
    assert page.evaluate("document.activeElement.id") == "viser"
    stop_during_insert(service, page, lambda: page.keyboard.press("Space"), inside=True)
    assert service.task()["situation"]["arm_in_manway"]
    # Reset releases the latch and keeps the run where it stopped; ending it is refused, in words
    page.click("#reset")
    wait_text(page, "#task-state", {"STOPPED"}, 10)
    wait_for("the recoveries", lambda: page.locator("#recoveries button").count() == 3, 30, page)
    assert "failed" in page.get_attribute("#phase-INSERT", "class")
    facts = page.inner_text("#stopped-facts")
    assert re.search(r"arm\s+in the man-way \(\d+ mm past its front face\)", facts) and "held by the gripper" in facts
    assert page.is_disabled("#reset") and "the arm is in the man-way with the dam held" in page.inner_text("#why-task")
    assert page.is_disabled("#recoveries button[data-cmd=put_back]")
    assert serious(page) == []  # the recovery panel open
    shot(page, SCREENS, "console_stopped.png")
    page.set_viewport_size({"width": 1024, "height": 768})
    page.wait_for_timeout(500)
    shot(page, SCREENS, "console_stopped_1024.png")
    page.set_viewport_size({"width": 1600, "height": 1000})
    # back out along the reversed verified path: the arm home, the dam still held
    page.click("#recoveries button[data-cmd=retract]")
    t = task_is(service, lambda t: t["state"] == "STOPPED" and not t["busy"] and t["situation"]["arm_home"],
                "the arm home", 120)
    assert t["situation"]["dam"] == "held" and not t["situation"]["arm_in_manway"]
    # INSERT again from home (re-planned), stopped with the focus in a text field
    wait_for("the resume", lambda: page.is_enabled("#recoveries button[data-cmd=resume]"), 30, page)
    page.focus("#seed")
    js_click(page, "#recoveries button[data-cmd=resume]")
    stop_during_insert(service, page, lambda: page.keyboard.press("Escape"), inside=False)
    assert page.evaluate("document.activeElement.id") == "seed"
    page.click("#reset")
    wait_text(page, "#task-state", {"STOPPED"}, 10)
    t = service.task()
    if not t["situation"]["arm_home"]:
        wait_for("the way back", lambda: page.is_enabled("#recoveries button[data-cmd=retract]"), 30, page)
        page.click("#recoveries button[data-cmd=retract]")
        task_is(service, lambda t: t["state"] == "STOPPED" and not t["busy"] and t["situation"]["arm_home"],
                "the arm home", 120)
    wait_for("putting the dam back", lambda: page.is_enabled("#recoveries button[data-cmd=put_back]"), 30, page)
    page.click("#recoveries button[data-cmd=put_back]")
    t = task_is(service, lambda t: t["state"] == "STOPPED" and not t["busy"] and t["situation"]["dam"] == "on_stand",
                "the dam on its stand", 120)
    assert t["situation"]["arm_home"] and [r["action"] for r in t["recovered"]][-1] == "put_back"
    wait_for("Reset allowed", lambda: page.is_enabled("#reset"), 10, page)
    page.click("#reset")
    wait_text(page, "#task-state", {"IDLE"}, 10)


def test_keys_on_a_focused_control_do_what_it_does_and_an_alarm_is_raised_acknowledged_and_cleared(service, page):
    """Space and Enter on a focused checkbox or button, Esc in the log-in dialog: never the
    stop. Pause (no control focused) stops; the e-stop alarm is acknowledged and, after the
    reset, back to normal it leaves the list."""
    wait_text(page, "#task-state", {"IDLE"}, 10)
    page.focus("#hold-perceive")
    page.keyboard.press("Space")
    task_is(service, lambda t: t["holds"]["after_perceive"], "the hold set from the keyboard", 10)
    assert page.is_checked("#hold-perceive")
    page.keyboard.press("Space")
    task_is(service, lambda t: not t["holds"]["after_perceive"], "the hold cleared from the keyboard", 10)
    page.focus("#text-size")
    page.keyboard.press("Enter")
    wait_for("larger text", lambda: page.evaluate("document.body.classList.contains('large-text')"), 5, page)
    page.keyboard.press("Space")
    wait_for("normal text", lambda: not page.evaluate("document.body.classList.contains('large-text')"), 5, page)
    page.focus("#token-open")
    page.keyboard.press("Space")  # the button opens the log-in dialog ...
    wait_for("the log-in dialog", lambda: page.evaluate("document.getElementById('token-dialog').open"), 5, page)
    page.keyboard.press("Escape")  # ... and Esc closes it
    wait_for("the dialog closed", lambda: not page.evaluate("document.getElementById('token-dialog').open"), 5, page)
    time.sleep(0.5)
    assert service.task()["state"] == "IDLE" and page.is_hidden("#estop-reply")  # no stop from any of these keys
    page.evaluate("document.activeElement.blur()")
    page.keyboard.press("Pause")
    wait_text(page, "#task-state", {"ESTOP"}, 10)
    row = page.locator("#alarms tr.active[data-key=estop]")
    row.wait_for(timeout=10000)
    assert "HIGH" in row.inner_text() and "E-STOP latched" in row.inner_text()
    assert "unacked" in row.get_attribute("class")
    assert "unacknowledged" in page.inner_text("#alarm-pill")
    row.locator("button.ack").click()
    wait_for("acknowledged", lambda: "by desk 1" in row.inner_text(), 10, page)
    page.click("#reset")
    wait_text(page, "#task-state", {"IDLE"}, 10)
    wait_for("back to normal, out of the list", lambda: not page.locator("#alarms tr.active").count(), 10, page)
    # an alarm back to normal but not acknowledged stays (the read-only tab's stop): acknowledged, it goes
    while page.locator("#alarms button.ack").count():
        page.locator("#alarms button.ack").first.click()
        page.wait_for_timeout(300)
    wait_for("the list empty", lambda: page.inner_text("#alarm-pill") == "alarms: none", 10, page)
    assert page.locator("#alarms tbody tr").count() == 0
    names = [r["name"] for r in httpx.get(service.url + "/api/log", params={"kind": "event", "limit": 1000}).json()]
    assert {"alarm_raised", "alarm_acknowledged", "alarm_cleared"} <= set(names)


@pytest.mark.slow  # a second page and its 3D view: 25-80 s here
def test_a_second_station_is_told_who_commands_and_cannot_release_the_first_stations_stop(service, browser, page):
    pg = browser.new_page(viewport={"width": 1600, "height": 1000})
    try:
        pg.goto(f"{service.url}/#token={TOKEN}&station=desk%202")
        wait_text(pg, "#command-text", {"in command: desk 1 (page) — this station watches"}, 20)
        wait_for("the commands refused in words", lambda: pg.is_disabled("#run-all")
                 and "desk 1 (page) holds command" in pg.get_attribute("#run-all", "title"), 10, pg)
        assert pg.inner_text("#command-act") == "Request command"
        pg.evaluate("document.activeElement.blur()")
        pg.keyboard.press("Escape")  # any station stops
        wait_text(page, "#task-state", {"ESTOP"}, 10)
        wait_text(pg, "#task-state", {"ESTOP"}, 10)
        # the link may stall a moment under load ("the link to the console is down"): wait on the state
        wait_for("the reset refused, naming desk 1", lambda: pg.is_disabled("#reset")
                 and "desk 1" in pg.get_attribute("#reset", "title"), 10, pg)
        r = httpx.post(service.url + "/api/reset", headers={**AUTH, "X-Manway-Station": "desk 2",
                                                             "X-Manway-Client": "page"}, timeout=10)
        assert r.status_code == 409 and r.json()["in_command"] == {"station": "desk 1", "client": "page"}
        assert service.task()["state"] == "ESTOP"
        # desk 2 asks; desk 1 sees it and may grant (not now: it releases its stop first)
        pg.click("#command-act")
        wait_for("the request shown to desk 1", lambda: "desk 2 asks for command" in page.inner_text("#command-text"),
                 10, page)
        assert page.is_visible("#command-grant")
        stop = httpx.get(service.url + "/api/command", timeout=5).json()["stop_by"]
        assert stop["station"] == "desk 2"
        page.click("#reset")
        wait_text(page, "#task-state", {"IDLE"}, 10)
        rows = httpx.get(service.url + "/api/log", params={"kind": "command", "limit": 1000}).json()
        assert [r["payload"]["by"]["station"] for r in rows if r["name"] == "estop"][-1] == "desk 2"
        assert [r["payload"]["by"]["station"] for r in rows if r["name"] == "reset"][-1] == "desk 1"
    finally:
        pg.close()


def test_the_page_at_1024_px_still_shows_the_view_and_the_commands(service, page):
    page.set_viewport_size({"width": 1024, "height": 768})
    try:
        page.wait_for_timeout(400)
        view = page.locator("#viser").bounding_box()
        assert view["width"] >= 600 and view["height"] >= 360  # room for the view
        for sel in ("#run-all", "#estop", "#reset", "#phases", "#command-box"):
            b = page.locator(sel).bounding_box()
            assert b["x"] >= 0 and b["x"] + b["width"] <= 1024, sel
        shot(page, SCREENS, "console_1024.png")
        for w, h in ((1920, 1080), (1600, 1000)):
            page.set_viewport_size({"width": w, "height": h})
            page.wait_for_timeout(400)
            shot(page, SCREENS, f"console_{w}.png")
    finally:
        page.set_viewport_size({"width": 1600, "height": 1000})


def test_a_lost_link_shows_at_once_and_the_page_recovers_when_the_service_is_back(service, page):
    page.evaluate("window.notReloaded = true")
    service.stop()
    wait_for("the link-lost banner", lambda: "LINK LOST: a stop from this page cannot be delivered"
             in page.inner_text("#banner"), 3, page)
    assert "stale" in page.get_attribute("#telemetry", "class") and page.inner_text("#link") == "link: lost"
    marked = page.evaluate("""() => ({body: document.body.classList.contains('stale-data'),
        age: document.getElementById('task-stale').textContent,
        view: getComputedStyle(document.querySelector('.view-wrap'), '::after').content,
        cams: getComputedStyle(document.querySelector('.cams'), '::after').content})""")
    assert marked["body"] and marked["age"].startswith("last known"), marked  # every view and figure marked
    assert "STALE" in marked["view"] and "STALE" in marked["cams"], marked
    assert serious(page) == []  # marked stale, still readable (no contrast lost to the marking)
    page.click("#estop")
    wait_for("the undelivered stop", lambda: "E-STOP NOT DELIVERED" in page.inner_text("#estop-reply"), 10, page)
    shot(page, SCREENS, "console_link_lost.png")
    service.start()
    wait_for("the restart notice", lambda: "The service restarted" in page.inner_text("#notice"), 60, page)
    assert "scene was reset" in page.inner_text("#notice") and page.evaluate("window.notReloaded") is True
    wait_text(page, "#link", {"link: live"}, 20)
    wait_for("the banner gone", lambda: page.is_hidden("#banner"), 20, page)
    wait_for("the 3D view reconnected", lambda: httpx.get(service.url + "/api/viewer").json()["clients"] >= 1, 60)
    assert page.evaluate("window.notReloaded") is True  # the view came back without a page reload
