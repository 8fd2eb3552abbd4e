// Runs inside the embedded 3D view (viser's page, served by the console with this script
// first in its head). The view shares the operator page's main thread (same origin, so the
// stop key is caught inside it); on a software WebGL renderer (no GPU) its rendering would
// hold that thread for seconds and delay the stop key. There it redraws twice a second.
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
  const raf = window.requestAnimationFrame.bind(window);
  let last = 0;
  window.requestAnimationFrame = function (cb) {
    return raf(function tick(t) {
      if (t - last < SOFT_INTERVAL_MS) return raf(tick);
      last = t;
      cb(t);
    });
  };
})();
