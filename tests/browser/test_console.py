"""The operator's page in a real browser against a live ``manway serve``: the whole task by
clicks, the Table 4 metrics, e-stop during INSERT, the 3D view loaded."""

import os
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from server.view.browser_tour import ARGS, CHROMIUM, estop_during, run_task

pytestmark = pytest.mark.skipif(not Path(CHROMIUM).exists(), reason="Debian's chromium is not installed")
TOKEN = "browser-test-token-123456"


def free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("browser")
    port, vport = free_port(), free_port()
    env = {**os.environ, "MUJOCO_GL": "egl", "MANWAY_TOKEN": TOKEN, "MANWAY_REALTIME_FACTOR": "4",
           "MANWAY_DB_PATH": str(tmp / "runs.sqlite3"), "MANWAY_SEED": "5"}
    log = open(tmp / "serve.log", "w")
    proc = subprocess.Popen([sys.executable, "-m", "manway_cli", "serve", "--port", str(port),
                             "--viser-port", str(vport)], env=env, stdout=log, stderr=subprocess.STDOUT)
    url = f"http://127.0.0.1:{port}"
    for _ in range(600):
        try:
            if httpx.get(url + "/api/health", timeout=1).status_code == 200:
                break
        except httpx.HTTPError:
            time.sleep(0.1)
    else:
        proc.kill()
        raise AssertionError((tmp / "serve.log").read_text()[-3000:])
    yield url, tmp
    proc.terminate()
    proc.wait(timeout=20)


@pytest.fixture(scope="module")
def page(server):
    from playwright.sync_api import sync_playwright

    url, tmp = server
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        pg = browser.new_page(viewport={"width": 1600, "height": 1000})
        pg.goto(f"{url}/?token={TOKEN}")
        yield pg
        browser.close()


def test_the_page_and_the_3d_view_load(server, page):
    url, _ = server
    page.wait_for_function("window.manwayTelemetryFrames > 20", timeout=30000)  # live telemetry
    assert page.inner_text("#task-state") == "IDLE"
    frame = page.frame_locator("#viser")
    frame.locator("canvas").first.wait_for(timeout=30000)
    # the server's scene messages arrived: its GUI, built with the scene, shows every layer
    frame.get_by_text("Layers").first.wait_for(timeout=30000)
    for layer in ("robot", "compartment", "dam", "depth cloud", "IRM heat map", "planned path"):
        assert frame.get_by_text(layer, exact=True).count() >= 1, layer
    t0 = time.time()
    while httpx.get(url + "/api/viewer").json()["clients"] < 1 and time.time() - t0 < 30:
        time.sleep(0.2)
    assert httpx.get(url + "/api/viewer").json()["clients"] >= 1  # the viewer streamed to the page
    assert page.locator("#cam-color").evaluate("img => img.naturalWidth") == 1280


def test_whole_task_by_clicks_then_estop_during_insert(server, page, tmp_path):
    """The whole task by clicks to DONE with Table 4 filled in, then a second run with the
    e-stop pressed (Space) while INSERT carries the dam: ESTOP latched, motion stopped."""
    url, _ = server
    out = Path(os.environ.get("MANWAY_SCREENSHOTS", tmp_path))
    assert httpx.get(url + "/api/components").json()["policy"]["available"]
    seen = run_task(page, out, timeout_s=300)
    assert (out / "console_insert.png").exists()
    assert seen["final"] == "DONE", seen["fault"]
    table = seen["table4"]  # row -> [current run, run history, paper]
    for row in ("Perception error rate, translation", "Perception error rate, orientation",
                "Navigation error rate, translation", "Navigation error rate, orientation"):
        assert table[row][0].endswith(" %") and table[row][1].endswith(" %"), (row, table[row])
    assert table["Trajectory success"][:2] == ["yes", "1/1 (100.0 %)"]
    assert table["Task success"][:2] == ["yes", "1/1 (100.0 %)"]
    assert estop_during(page, "INSERT", timeout_s=300) == "ESTOP"
    time.sleep(1.0)
    s = httpx.get(url + "/api/state").json()
    assert s["stopped"] and max(abs(v) for v in s["qdot"]) < 0.01
    assert max(abs(v) for v in s["base_twist"].values()) < 1e-6
    time.sleep(1.0)
    later = httpx.get(url + "/api/state").json()
    assert max(abs(a - b) for a, b in zip(s["q"], later["q"], strict=True)) < 1e-4  # the arm stays where it stopped
    assert later["dam_state"] == "held"  # stopped inside the man-way, the dam still held
    page.screenshot(path=str(out / "console_estop.png"))
