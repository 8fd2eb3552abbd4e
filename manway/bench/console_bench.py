"""``manway bench console``: the 3D view's first render in a real browser, against a live
``manway serve``.

Starts the console in a subprocess on a free loopback port (a fresh run log in a temporary
folder), then ``repeats`` times (default 5) opens the operator page in a fresh browser
context of Debian's headless Chromium (no cache, no storage: a first visit; software WebGL,
as on a console without a GPU) and times, from asking for the page, until its 3D view shows
the scene (:func:`server.view.browser_tour.first_render_s`: the view's background and the
twin's meshes on a screenshot). Reports the median and p90 with the machine's load average
and core count, and, per page, when the view's page started, when viser's app script
arrived, when the view's WebSocket delivered its first scene batch (seconds from the ask).
Goal: median <= 5 s on the console's machine.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx
import numpy as np

from manway.bench.server_bench import _port

TOKEN = "bench-token"
GOAL_S = 5.0
VIEWPORT = {"width": 1600, "height": 1000}
# in the view's page, before its own scripts: when the view's WebSocket worker hands over the
# first scene batch (viser's client decodes the scene in a worker and posts it in batches)
_MARKS = """(() => {
  if (!location.pathname.startsWith('/viser')) return;
  const W = window.Worker;
  if (!W) return;
  window.Worker = function (...a) {
    const w = new W(...a);
    w.addEventListener('message', (e) => {
      if (e.data && e.data.type === 'message_batch' && window.__manwaySceneAt === undefined)
        window.__manwaySceneAt = performance.timeOrigin + performance.now();
    });
    return w;
  };
  window.Worker.prototype = W.prototype;
})();"""


def _marks(page, t_ask_ms: float) -> dict:
    """Seconds from the ask: the view's page started, its app script arrived, its first scene batch."""
    frame = page.frame(url=lambda u: "/viser/" in u)
    if frame is None:
        return {}
    got = frame.evaluate("""() => {
        const app = performance.getEntriesByType('resource').find((e) => /\\/viser\\/app\\./.test(e.name));
        return {origin: performance.timeOrigin, app: app ? performance.timeOrigin + app.responseEnd : null,
                scene: window.__manwaySceneAt ?? null};
    }""")
    s = lambda ms: None if ms is None else round((ms - t_ask_ms) / 1000, 3)  # noqa: E731
    return {"view_page_s": s(got["origin"]), "view_app_s": s(got["app"]), "scene_batch_s": s(got["scene"])}


def _start(tmp: Path) -> tuple[subprocess.Popen, str]:
    port = _port()
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"), "MANWAY_TOKEN": TOKEN,
           "MANWAY_DB_PATH": str(tmp / "runs.sqlite3"), "MANWAY_SEED": "5"}
    log = open(tmp / "serve.log", "a")
    proc = subprocess.Popen([sys.executable, "-m", "manway.cli", "serve", "--port", str(port)], env=env,
                            stdout=log, stderr=subprocess.STDOUT)
    url = f"http://127.0.0.1:{port}"
    t0 = time.time()
    while time.time() - t0 < 120:
        try:
            if httpx.get(url + "/api/health", timeout=1).status_code == 200:
                return proc, url
        except httpx.HTTPError:
            time.sleep(0.2)
        if proc.poll() is not None:
            break
    proc.kill()
    raise RuntimeError("manway serve did not answer /api/health in 120 s: "
                       + (tmp / "serve.log").read_text()[-2000:])


def bench_console(args) -> dict:
    from playwright.sync_api import sync_playwright

    from manway.server.view.browser_tour import ARGS, CHROMIUM, first_render_s

    repeats = args.repeats or 5
    if repeats < 1:
        raise ValueError(f"--repeats: expected at least 1 page to open, got {repeats}")
    if not Path(CHROMIUM).exists():
        raise RuntimeError(f"the console bench drives Debian's chromium at {CHROMIUM}: not installed "
                           "(apt-get install chromium)")
    runs: list[dict] = []
    with tempfile.TemporaryDirectory(prefix="manway-console-bench-") as tmp:
        proc, url = _start(Path(tmp))
        try:
            with sync_playwright() as p:
                browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
                try:
                    for k in range(repeats):
                        load = os.getloadavg()
                        ctx = browser.new_context(viewport=VIEWPORT)  # a first visit: no cache
                        ctx.add_init_script(_MARKS)
                        page = ctx.new_page()
                        t_ask_ms = time.time() * 1000
                        t = first_render_s(page, f"{url}/#token={TOKEN}&station=bench", timeout_s=120)
                        run = {"first_render_s": round(t, 3), "load_1m": round(load[0], 2), **_marks(page, t_ask_ms)}
                        runs.append(run)
                        print(f"console bench: page {k + 1}/{repeats}: {run}", file=sys.stderr)
                        ctx.close()
                        time.sleep(1.0)  # the console drops the page's sockets before the next
                finally:
                    browser.close()
        finally:
            proc.terminate()
            proc.wait(timeout=30)
    t = np.array([r["first_render_s"] for r in runs])
    median = float(np.median(t))
    return {"bench": "console", "pages": repeats, "viewport": VIEWPORT, "cpus": os.cpu_count(),
            "renderer": "SwiftShader (headless chromium, software WebGL)",
            "first_render_s": {"median": round(median, 3), "p90": round(float(np.percentile(t, 90)), 3),
                               "min": round(float(t.min()), 3), "max": round(float(t.max()), 3)},
            "load_1m": {"median": round(float(np.median([r["load_1m"] for r in runs])), 2),
                        "at_end": round(os.getloadavg()[0], 2)},
            "goal_s": GOAL_S, "goal_met": median <= GOAL_S, "runs": runs}
