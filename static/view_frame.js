// Runs inside the embedded 3D view (viser's page, served by the console with this script
// first in its head). The view shares the operator page's main thread (same origin, so the
// stop key is caught inside it); on a software WebGL renderer (no GPU) its rendering would
// hold that thread for seconds and delay the stop key. There it redraws twice a second, at
// half the screen's resolution.
// viser's own notices are hidden (the first block).
"use strict";
(function () {
  // viser's own notices (its orange "software WebGL" warning, over the view for good) are kept
  // out of the operator's view: the console says what the operator needs, in its own words
  const style = document.createElement("style");
  style.textContent = ".mantine-Notification-root, .mantine-Notifications-root { display: none !important; }";
  (document.head || document.documentElement).appendChild(style);
})();
(function () {
  let renderer = "";
  try {
    const gl = document.createElement("canvas").getContext("webgl");
    const dbg = gl && gl.getExtension("WEBGL_debug_renderer_info");
    renderer = dbg ? String(gl.getParameter(dbg.UNMASKED_RENDERER_WEBGL)) : "";
  } catch (e) { renderer = ""; }
  const software = /swiftshader|llvmpipe|softpipe|software/i.test(renderer);
  window.manwayView = { renderer, software, minIntervalMs: 0 };
  if (!software) return;
  // the view redraws at most every SOFT_INTERVAL_MS
  const SOFT_INTERVAL_MS = 500;
  window.manwayView.minIntervalMs = SOFT_INTERVAL_MS;
  // and at SOFT_DPR of the screen's pixels (viser's own fixedDpr setting, read from the URL
  // when its app starts, after this script): a software frame costs about its pixel count
  const SOFT_DPR = 0.5;
  window.manwayView.dpr = SOFT_DPR;
  try {
    const u = new URL(window.location.href);
    if (!u.searchParams.has("fixedDpr")) {
      u.searchParams.set("fixedDpr", String(SOFT_DPR));
      window.history.replaceState(window.history.state, "", u.toString());
    }
  } catch (e) { /* the view keeps the screen's resolution */ }
  // One gate for every caller: the callbacks asked for before a frame that passes all run in
  // it (the 3D view's render loop among them), the others wait for the next. (Gating each
  // caller on its own, with one shared clock, let one callback through per interval: with the
  // view's several animation-frame users its render loop drew once every few seconds.)
  const raf = window.requestAnimationFrame.bind(window);
  let last = -Infinity, nextId = 1, pending = new Map(), tickId = 0;
  function tick(t) {
    tickId = 0;
    if (t - last < SOFT_INTERVAL_MS) { tickId = raf(tick); return; }
    last = t;
    const due = pending;
    pending = new Map();
    for (const cb of due.values()) {
      try { cb(t); } catch (e) { setTimeout(() => { throw e; }); }
    }
  }
  window.requestAnimationFrame = function (cb) {
    const id = nextId++;
    pending.set(id, cb);
    if (!tickId) tickId = raf(tick);
    return id;
  };
  window.cancelAnimationFrame = function (id) { pending.delete(id); };
})();
