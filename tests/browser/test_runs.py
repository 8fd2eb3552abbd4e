"""The runs page in a real browser (Debian's Chromium) against a live ``manway serve``: a past
run (a script's whole task through the hold after PERCEIVE, approved with a reason) found
with the filters, opened, replayed in the 3D view by scrubbing its timeline and from its
events, and its report shown and printed to PDF (the browser's print, and the console's PDF);
the overview inset from above in a corner of the 3D view;
axe-core finds nothing serious or critical on the console page or on the runs page; the 3D
view's own notices never cover the scene, and its first render is timed.

The tests run in order on one page and one console; the page is the station "desk 1"."""

import re
import time
from pathlib import Path

import httpx
import pytest

from manway.server.view.browser_tour import CHROMIUM, first_render_s, wait_for, wait_text
from tests.browser.test_console import AUTH, TOKEN, Service, serious, task_is

pytestmark = [pytest.mark.browser, pytest.mark.slow,
              pytest.mark.skipif(not Path(CHROMIUM).exists(), reason="Debian's chromium is not installed")]
SCRIPT = {**AUTH, "X-Manway-Station": "runs script", "X-Manway-Client": "script"}
REASON = "the compartment sits where the image shows it"


@pytest.fixture(scope="module")
def service(tmp_path_factory):
    svc = Service(tmp_path_factory.mktemp("runs"))
    # lockstep: the script's past run goes as fast as the CPU allows, and the idle console (the
    # pages below watch it and replay the run; nothing moves) steps no physics meanwhile
    svc.env.update(MANWAY_LOCKSTEP="true", MANWAY_REALTIME_FACTOR="0")
    svc.start()
    yield svc
    svc.stop()


@pytest.fixture(scope="module")
def past_run(service) -> int:
    """A whole task by a script, stopped at the hold after PERCEIVE and approved: its run id."""

    def post(path: str, body=None) -> dict:
        r = httpx.post(service.url + path, json=body, headers=SCRIPT, timeout=30)
        assert r.status_code == 200, (path, r.status_code, r.text)
        return r.json()

    post("/api/command/claim")
    post("/api/scene/reset", {"seed": 5})
    post("/api/task/holds", {"after_perceive": True, "before_insert": False})
    post("/api/task/run")
    task_is(service, lambda t: t["state"] == "HOLD", "the hold after PERCEIVE", 240)
    post("/api/task/approve", {"reason": REASON})
    t = task_is(service, lambda t: t["state"] in ("DONE", "FAULT", "ESTOP"), "the run's end", 400)
    assert t["state"] == "DONE", t
    post("/api/task/holds", {"after_perceive": False})
    post("/api/command/release")
    return t["run_id"]


@pytest.fixture(scope="module")
def page(service, past_run, browser):
    pg = browser.new_page(viewport={"width": 1600, "height": 1000}, accept_downloads=True)
    pg.goto(f"{service.url}/#token={TOKEN}&station=desk%201")
    pg.wait_for_function("window.manwayTelemetryFrames > 5", timeout=60000)
    wait_text(pg, "#command-text", {"in command: desk 1 (this station)"}, 20)
    yield pg
    pg.close()


def test_the_console_page_has_no_serious_accessibility_violation(page):
    page.frame_locator("#viser").locator("canvas").first.wait_for(timeout=60000)
    page.wait_for_timeout(1000)  # the view's own controls labelled (console.js)
    assert serious(page) == []


def test_the_3d_view_keeps_its_own_notices_out_of_sight(page):
    """viser warns of software WebGL in headless Chromium; the operator never sees it."""
    view = page.frame_locator("#viser")
    view.locator("canvas").first.wait_for(timeout=60000)
    page.wait_for_timeout(2000)
    frame = page.frame(url=re.compile(r"/viser/"))
    assert frame is not None
    shown = frame.evaluate("""() => [...document.querySelectorAll('.mantine-Notification-root')]
        .filter(n => n.getBoundingClientRect().width > 0 && getComputedStyle(n).display !== 'none').length""")
    assert shown == 0


def test_the_overview_inset_shows_the_cell_from_above_in_a_corner_of_the_3d_view(page):
    loaded = "(() => { const i = document.getElementById('overview-img'); return i.complete ? i.naturalWidth : 0; })()"
    wait_for("the overview image", lambda: page.evaluate(loaded) == 360, 30, page)  # the console's 360 x 240 render
    inset, view = page.locator("#overview").bounding_box(), page.locator("#viser").bounding_box()
    assert view["x"] <= inset["x"] and inset["x"] + inset["width"] <= view["x"] + view["width"]
    assert view["y"] <= inset["y"] and inset["y"] + inset["height"] <= view["y"] + view["height"]
    assert inset["width"] * inset["height"] < 0.15 * view["width"] * view["height"]  # an inset: the view stays the view


def test_a_past_run_is_found_with_the_filters_and_opened(page, past_run):
    page.click("#view-runs")
    row = page.locator(f"#runs tbody tr[data-run='{past_run}']")
    row.wait_for(timeout=20000)
    assert re.search(r"DONE\s+\S+.*runs script \(script\)", row.inner_text()), row.inner_text()
    page.select_option("#f-outcome", "FAULT")  # no faulted run: the list says so
    wait_for("the empty list", lambda: page.inner_text("#runs-count") == "No run matches these filters.", 10, page)
    assert page.locator("#runs tbody tr").count() == 0
    page.select_option("#f-outcome", "DONE")
    wait_for("the run back", lambda: page.locator(f"#runs tbody tr[data-run='{past_run}']").count() == 1, 10, page)
    page.select_option("#f-station", "runs script")
    page.wait_for_timeout(500)
    assert page.locator("#runs tbody tr").count() == 1
    page.click(f"#runs tbody tr[data-run='{past_run}'] button")
    wait_text(page, "#run-title", {f"Run {past_run}: DONE"}, 20)
    assert "by runs script" in page.inner_text("#run-outcome")
    assert re.search(r"; (\d+) recorded samples\.", page.inner_text("#run-outcome"))
    assert serious(page) == []  # the runs page, a run open


def shown(page) -> dict | None:
    """The console's answer to the page's last replay request (the moment the 3D view shows)."""
    return page.evaluate("window.manwayRuns.shown || null")


def test_the_run_is_replayed_in_the_3d_view_by_scrubbing_its_timeline(service, page, past_run):
    n = int(page.get_attribute("#replay-slider", "max")) + 1
    tl = httpx.get(f"{service.url}/api/runs/{past_run}/timeline", timeout=10).json()
    assert n == len(tl["t_s"]) > 20
    wait_for("the first moment shown", lambda: (shown(page) or {}).get("sample") == 0, 20, page)
    assert "REPLAY run" in page.inner_text("#replay-badge") and "NOT LIVE" in page.inner_text("#replay-badge")
    page.focus("#replay-slider")  # the keyboard scrubs
    page.keyboard.press("End")
    wait_for("the last moment shown", lambda: (shown(page) or {}).get("sample") == n - 1, 20, page)
    last = shown(page)
    assert last["t_s"] == pytest.approx(tl["t_s"][-1], abs=1e-6) and last["phase"] == tl["phases"][-1]
    box = page.locator("#replay-slider").bounding_box()  # the mouse scrubs: a drag to about a third
    page.mouse.move(box["x"] + box["width"] * 0.9, box["y"] + box["height"] / 2)
    page.mouse.down()
    page.mouse.move(box["x"] + box["width"] * 0.33, box["y"] + box["height"] / 2, steps=8)
    page.mouse.up()
    wait_for("the dragged-to moment", lambda: (s := shown(page)) and s["sample"] == int(
        page.input_value("#replay-slider")), 20, page)
    mid = shown(page)
    assert 0.2 * n < mid["sample"] < 0.5 * n and 0 < mid["t_s"] < last["t_s"]
    assert mid["phase"] == tl["phases"][mid["sample"]] and mid["phase"] in page.inner_text("#replay-time")
    # the events on the axis: the approval goes to its moment
    marks = page.locator("#replay-events button")
    assert marks.count() == len(tl["marks"]) >= 3
    k = next(i for i, m in enumerate(tl["marks"]) if m["kind"] == "decision")
    assert REASON in marks.nth(k).inner_text()
    marks.nth(k).click()
    want = tl["marks"][k]["sample"]
    wait_for("the decision's moment", lambda: (shown(page) or {}).get("sample") == want, 20, page)
    page.click("#replay-play")  # play runs forward from there
    wait_for("playing forward", lambda: (shown(page) or {}).get("sample", 0) > want, 20, page)
    page.click("#replay-play")
    assert page.get_attribute("#replay-play", "aria-pressed") == "false"
    page.click("#replay-live")
    wait_for("back to live", lambda: page.is_hidden("#replay-badge"), 10, page)


def pdf_facts(data: bytes) -> tuple[int, str]:
    """A PDF's page count and its document title (its Info dictionary, literal or UTF-16)."""
    assert data.startswith(b"%PDF-") and data.rstrip().endswith(b"%%EOF")
    pages = len(re.findall(rb"/Type\s*/Page(?![s\w])", data))
    m = re.search(rb"/Title\s*(\((?:\\.|[^\\)])*\)|<[0-9A-Fa-f]+>)", data)
    assert m, "the PDF has no title"
    raw = m.group(1)
    if raw.startswith(b"<"):
        b = bytes.fromhex(raw[1:-1].decode())
        title = b[2:].decode("utf-16-be") if b.startswith(b"\xfe\xff") else b.decode("latin-1")
    else:
        title = re.sub(rb"\\(.)", rb"\1", raw[1:-1]).decode("latin-1")
        if title.startswith("\xfe\xff"):
            title = title[2:].encode("latin-1").decode("utf-16-be")
    return pages, title


def test_the_report_is_shown_and_printed_to_pdf(service, browser, page, past_run):
    page.click("#report-show")
    frame = page.frame_locator("#report-frame")
    frame.locator("h1").wait_for(timeout=20000)
    assert frame.locator("h1").inner_text() == f"Manway run {past_run} report: DONE"
    text = frame.locator("body").inner_text()
    assert REASON in text and "runs script" in text and "Run log verification" in text
    # the console's PDF, as the page's button saves it
    with page.expect_download(timeout=60000) as dl:
        page.click("#report-pdf")
    data = open(dl.value.path(), "rb").read()
    pages, title = pdf_facts(data)
    assert pages >= 1 and title == f"Manway run {past_run} report: DONE"
    assert dl.value.suggested_filename == f"manway-run-{past_run}.pdf"
    # the browser's print of the HTML report (its print CSS), to PDF
    pg = browser.new_page()
    try:
        pg.goto(f"{service.url}/api/runs/{past_run}/report")
        pg.emulate_media(media="print")
        data = pg.pdf(format="A4")
    finally:
        pg.close()
    pages, title = pdf_facts(data)
    assert pages >= 1 and title == f"Manway run {past_run} report: DONE"
    assert serious(page) == []  # the runs page with its report open


def test_the_first_render_of_the_3d_view(service, browser):
    """A fresh page's 3D view draws the scene (its background and the twin's meshes): the
    time from the page's load is printed, not asserted (the goal is <= 5 s on the console's
    machine; a test on a loaded, shared runner only checks that it draws)."""
    pg = browser.new_page(viewport={"width": 1600, "height": 1000})
    try:
        t = first_render_s(pg, f"{service.url}/#token={TOKEN}&station=desk%203", timeout_s=120)
        print(f"first render of the 3D view: {t:.1f} s")
        assert t < 120
    finally:
        pg.close()
    time.sleep(0.1)
