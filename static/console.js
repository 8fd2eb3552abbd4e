// Manway operator console. Everything goes through the same REST and WebSocket API (and
// token) as scripts; the task's state comes from the telemetry socket, the full task
// (results, what is allowed, the recoveries) from GET /api/task when that state changes.
import * as F from "/static/format.js";

const PHASES = ["PERCEIVE", "PLAN_BASE", "NAVIGATE", "PICK", "INSERT", "ATTACH", "RETRACT"];
const RUNNING = new Set(PHASES);
const STALL_S = 2.0; // no telemetry for this long on an open socket: the link is stalled (frames come at 50 Hz)
const $ = (id) => document.getElementById(id);
const S = {
  token: sessionStorage.getItem("manway-token") || "", tokenOk: null,
  station: sessionStorage.getItem("manway-station") || "", command: null, alarmsVersion: -1, alarms: [],
  task: null, frame: null, frameAt: 0, linkUp: false, everUp: false, lostAt: null,
  serviceStarted: null, lastSeq: 0, taskKey: "", history: null, expected: {}, clockOffset: 0,
  fetching: false, refetch: false, camBusy: false, camAt: 0, keySeq: 0, lastStop: 0, stopPort: null,
};
window.manway = S;
window.manwayTelemetryFrames = 0;

// --- the API ------------------------------------------------------------------------------
function headers(idem) {
  const h = { "Content-Type": "application/json", "X-Manway-Client": "page" };
  if (S.token) h.Authorization = "Bearer " + S.token;
  if (S.station) h["X-Manway-Station"] = S.station;
  if (idem) h["Idempotency-Key"] = `ui-${Date.now()}-${S.keySeq++}`;
  return h;
}
async function api(method, path, body, idem = false) {
  try {
    const r = await fetch(path, { method, headers: headers(idem), body: body === undefined ? undefined : JSON.stringify(body) });
    let data = null;
    try { data = await r.json(); } catch (e) { data = null; }
    return { ok: r.ok, status: r.status, data, why: r.ok ? null : F.refusal(data, r.status) + F.context(data) };
  } catch (e) {
    return { ok: false, status: 0, data: null, why: "no answer: the link to the console is down" };
  }
}
const serverNow = () => Date.now() / 1000 + S.clockOffset;

function why(id, text, bad = false) {
  const el = $(id);
  el.textContent = text || "";
  el.classList.toggle("bad", !!bad);
}
function announce(text) { $("announce").textContent = ""; setTimeout(() => { $("announce").textContent = text; }, 30); }

function addTimeline(text, cls, t) {
  const li = document.createElement("li");
  const time = document.createElement("time");
  time.textContent = F.clock(t || serverNow());
  li.append(time, document.createTextNode(" " + text));
  if (cls) li.className = cls;
  $("timeline").prepend(li);
  while ($("timeline").children.length > 200) $("timeline").lastChild.remove();
}

// --- the stop -----------------------------------------------------------------------------
// Each press goes two ways at once: POST /api/estop, and the stop line (its own port and
// process, docs/stop-path.md) as a simple CORS POST (text/plain: no preflight), with the
// token in the body when the page has one (recorded, not needed). Whichever arrives first
// stops the robot; the other is harmless.
async function refreshStopLine() {
  const r = await api("GET", "/api/health");
  if (r.ok) S.stopPort = r.data.stop_line ? r.data.stop_line.port : null;
  if (r.ok && r.data.site) {
    const el = document.getElementById("site-name");
    if (el) el.textContent = `site: ${r.data.site.name} (man-way ${r.data.site.manway})`;
  }
}
async function lineStop() {
  if (!S.stopPort) return { ok: false, status: 0, data: null, via: "line" };
  try {
    const r = await fetch(`${location.protocol}//${location.hostname}:${S.stopPort}/estop`, {
      method: "POST", mode: "cors", cache: "no-store", headers: { "Content-Type": "text/plain" },
      body: new URLSearchParams({ ...(S.token ? { token: S.token } : {}), ...(S.station ? { station: S.station } : {}) }).toString(),
    });
    let data = null;
    try { data = await r.json(); } catch (e) { data = null; }
    return { ok: r.ok, status: r.status, data, via: "line" };
  } catch (e) {
    return { ok: false, status: 0, data: null, via: "line" };
  }
}
function firstOk(promises) {  // the first answer that is ok, else the first path's (the console's) failure
  return new Promise((resolve) => {
    const got = [];
    promises.forEach((p, i) => p.then((x) => {
      got[i] = x;
      if (x.ok) resolve(x);
      else if (got.filter(Boolean).length === promises.length) resolve(got[0]);
    }));
  });
}
async function estop(source) {
  const now = performance.now();
  if (now - S.lastStop < 150) return; // one stop per press
  S.lastStop = now;
  const reply = $("estop-reply");
  reply.textContent = "E-STOP sent…";
  reply.classList.remove("hidden");
  const r = await firstOk([api("POST", "/api/estop").then((x) => ({ ...x, via: "api" })), lineStop()]);
  const took = performance.now() - now;
  if (r.ok && r.via === "line") {
    renderHeader({ state: "ESTOP", phase: S.task && S.task.phase });
    reply.textContent = `STOPPED (stop line): latched ${F.num(r.data.receive_to_latch_ms, 2)} ms after the line received ` +
      `the stop (answered in ${F.num(took, 0)} ms). Reset releases it; nothing moves until you choose.`;
  } else if (r.ok) {
    renderHeader({ state: r.data.state, phase: S.task && S.task.phase });
    reply.textContent = `STOPPED: zero-velocity commands ${F.num(r.data.latency_ms, 1)} ms after the console received the stop ` +
      `(answered in ${F.num(took, 0)} ms). Reset releases it; nothing moves until you choose.`;
  }
  if (r.ok) {
    $("estop").classList.add("latched");
    addTimeline(`E-STOP (${source}): the robot is stopped.`, "bad");
    announce("E-STOP: the robot is stopped");
    refreshTask();
  } else if (r.status === 0) {
    reply.textContent = "E-STOP NOT DELIVERED: the link to the console is lost. Use the robot's hardware stop.";
    announce("E-STOP not delivered: the link is lost");
  } else {
    reply.textContent = `E-STOP REFUSED (${r.status}): ${r.why}. ${r.status === 401 ? "Enter the token (header, right)." : ""}`;
    announce("E-STOP refused");
  }
}
// The stop keys (explained on the page, #keys-hint): Esc and Pause from anywhere, the 3D view
// included; Space only where no control has the focus (Shift+Space: anywhere). A key a focused
// control uses is never taken: Space and Enter on a button, a checkbox or a field do what the
// control does, and Esc in an open dialog closes the dialog.
const CONTROLS = "button, input, select, textarea, summary, a[href], [role=button], [role=checkbox], [role=switch], " +
  "[role=slider], [role=tab], [role=menuitem], [role=textbox], [contenteditable='true'], [contenteditable='']";
function usesSpace(ev) {
  const t = ev.target;
  return !!(t && t.closest && t.closest(CONTROLS));
}
function inOpenDialog(ev) {
  const doc = (ev.target && ev.target.ownerDocument) || document;
  return !!(doc.querySelector("dialog[open], [role=dialog][aria-modal=true]") || document.querySelector("dialog[open]"));
}
function stopKey(ev) {
  if (ev.key === "Pause" || ev.code === "Pause") return "Pause";
  if (ev.key === "Escape" || ev.code === "Escape") return inOpenDialog(ev) ? null : "Esc";
  if (ev.key === " " || ev.code === "Space") return ev.shiftKey || !usesSpace(ev) ? "Space" : null;
  return null;
}
function onKey(ev) {
  const which = stopKey(ev);
  if (!which) return;
  ev.preventDefault();
  ev.stopPropagation();
  if (ev.repeat) return;
  estop(which);
}
window.addEventListener("keydown", onKey, true);
window.manwayOnKey = onKey; // the runs view's report frame catches the stop keys with it

// --- telemetry: the link, the robot, the task's state -------------------------------------
let ws = null;
function connect() {
  const proto = location.protocol === "https:" ? "wss:" : "ws:";
  ws = new WebSocket(`${proto}//${location.host}/ws/telemetry` + (S.token ? `?token=${encodeURIComponent(S.token)}` : ""));
  ws.onopen = () => {
    const wasLost = S.everUp && !S.linkUp;
    S.linkUp = true; S.everUp = true;
    if (wasLost) linkBack();
    renderLink();
  };
  ws.onmessage = (ev) => { try { onFrame(JSON.parse(ev.data)); } catch (e) { console.error(e); } };
  ws.onclose = () => {
    const was = S.linkUp || !S.everUp;
    S.linkUp = false;
    if (was) linkLost();
    setTimeout(connect, 1000);
  };
}
function linkLost() {
  S.lostAt = S.lostAt || performance.now();
  document.body.classList.add("link-lost");
  renderLink();
  renderBanner();
  announce("Link lost: a stop from this page cannot be delivered");
  renderButtons();
}
function linkBack() {
  const gone = S.lostAt ? (performance.now() - S.lostAt) / 1000 : 0;
  S.lostAt = null;
  document.body.classList.remove("link-lost");
  renderBanner();
  notice(`The link is back (${F.num(gone, 1)} s without it).`, "link", 15);
  refreshTask();
  refreshHistory();
}
// Notices are passing information (alarms are in the alarm list): each expires after ttl_s, or
// clears with its cause (clearNotice(cause)); the operator may close it.
let noticeTimer = null;
function notice(text, cause = "", ttl_s = 30) {
  const n = $("notice");
  $("notice-text").textContent = `${F.clock(serverNow())}  ${text}`;
  n.dataset.cause = cause;
  n.classList.remove("hidden");
  clearTimeout(noticeTimer);
  noticeTimer = setTimeout(() => clearNotice(), ttl_s * 1000);
}
function clearNotice(cause) {
  const n = $("notice");
  if (cause !== undefined && n.dataset.cause !== cause) return;
  n.classList.add("hidden");
  n.dataset.cause = "";
}

function renderBanner() {
  const b = $("banner");
  const age = S.frameAt ? (performance.now() - S.frameAt) / 1000 : null;
  if (!S.linkUp && S.everUp) {
    b.className = "banner";
    b.textContent = `LINK LOST: a stop from this page cannot be delivered. Use the robot's hardware stop. ` +
      `Last data ${age === null ? "never" : F.num(age, 1) + " s ago"}; reconnecting…`;
  } else if (S.linkUp && age !== null && age > STALL_S) {
    b.className = "banner";
    b.textContent = `LINK STALLED: no data for ${F.num(age, 1)} s; a stop from this page may not be delivered.`;
  } else if (!S.everUp && age === null && performance.now() > 4000) {
    b.className = "banner";
    b.textContent = "NO LINK: the console does not answer; a stop from this page cannot be delivered.";
  } else if (S.linkUp && !S.token) {
    b.className = "banner b-warn";
    b.textContent = "Watching only (no log-in): this page can stop the robot (E-STOP, over the stop line) but not command it. " +
      "Log in (header, right) with a station name and the token to command.";
  } else if (S.linkUp && S.tokenOk === false) {
    b.className = "banner b-warn";
    b.textContent = "The token was refused: this page can stop the robot (E-STOP, over the stop line) but not command it. Enter the right token.";
  } else { b.className = "banner hidden"; b.textContent = ""; }
  const stale = !S.linkUp || (age !== null && age > STALL_S);
  document.body.classList.toggle("stale-data", stale);
  $("task-stale").textContent = stale && S.everUp ? `last known ${age === null ? "" : F.num(age, 0) + " s ago"}` : "";
  $("telemetry").classList.toggle("stale", stale);
  $("telemetry-age").textContent = age === null ? "" : (stale ? `values ${F.num(age, 1)} s old` : "live");
}
function renderLink() {
  const l = $("link");
  if (!S.linkUp) { l.className = "pill p-bad"; l.textContent = S.everUp ? "link: lost" : "link: connecting"; }
  else if (S.tokenOk) { l.className = "pill p-ok"; l.textContent = "link: live"; }
  else { l.className = "pill p-warn"; l.textContent = "link: live, read-only"; }
  const t = $("token-open");
  const who = S.station ? `${S.station}: ` : "";
  if (!S.token) { t.className = "pill p-warn"; t.textContent = "log in (watching only)"; }
  else if (S.tokenOk === null) { t.className = "pill p-wait"; t.textContent = `${who}token: checking`; }
  else if (S.tokenOk) { t.className = "pill p-ok"; t.textContent = `${who}token: ok`; }
  else { t.className = "pill p-bad"; t.textContent = `${who}token: refused`; }
}

function onFrame(f) {
  window.manwayTelemetryFrames += 1;
  S.frame = f; S.frameAt = performance.now();
  S.clockOffset = f.wall_t - Date.now() / 1000;
  if (S.serviceStarted !== null && f.service_started !== S.serviceStarted) serviceRestarted(f);
  S.serviceStarted = f.service_started;
  const t = f.task;
  const key = [t.state, t.busy, t.phase, t.hold, t.run_id, t.fault_reason].join("|");
  if (key !== S.taskKey) { S.taskKey = key; renderHeader(t); refreshTask(); }
  let fresh = false;
  for (const e of f.events || []) {
    if (e.seq <= S.lastSeq) continue;
    S.lastSeq = e.seq;
    const [text, cls] = F.sentence(e);
    addTimeline(text, cls, e.t);
    if (["result", "hold", "decision", "recovery", "scene"].includes(e.type)) fresh = true;
    if (e.type === "result" || e.type === "scene") refreshCamera(true);
  }
  if (fresh) refreshTask();
  if (t.state === "DONE" || t.state === "FAULT") refreshHistoryOnce(t.run_id + t.state);
  renderGauge(f);
  if (f.command) renderCommand(f.command);
  if (f.alarms && f.alarms.version !== S.alarmsVersion) { S.alarmsVersion = f.alarms.version; refreshAlarms(); }
  if (f.alarms) renderAlarmPill(f.alarms);
  scheduleTelemetry();
}
let telemetryQueued = false;
function scheduleTelemetry() {
  if (telemetryQueued) return;
  telemetryQueued = true;
  setTimeout(() => { telemetryQueued = false; renderTelemetry(S.frame); }, 100);
}
function renderTelemetry(f) {
  if (!f) return;
  const deg = (a) => a.map((v) => F.num(v * 180 / Math.PI, 1)).join(", ");
  const rows = [
    ["motion", f.stopped ? "STOPPED (e-stop latched)" : (f.arm_moving ? "arm moving" : "still")],
    ["dam", { held: "held by the gripper", on_stand: "on its stand", attached: "on the seat", loose: "dropped" }[f.dam.state] || f.dam.state],
    ["gripper", `${f.gripper.vacuum_on ? "vacuum on" : "vacuum off"}, ${f.gripper.sealed ? "sealed" : "no seal"}, ${F.num(f.gripper.vacuum_kpa, 0)} kPa`],
    ["base in W: x, y, yaw", `${F.m(f.base_pose_w.x_m)}, ${F.m(f.base_pose_w.y_m)}, ${F.deg(f.base_pose_w.yaw_deg)}`],
    ["TCP in W: x, y, z", f.tcp_pose_w.position_m.map((v) => F.num(v, 3)).join(", ") + " m"],
    ["joints [°]", deg(f.q)],
    ["joint speeds [°/s]", deg(f.qdot)],
    ["simulated time", F.sec(f.time_s)],
  ];
  const tb = $("telemetry").tBodies[0];
  if (tb.rows.length !== rows.length) {
    tb.innerHTML = "";
    for (const [k] of rows) { const tr = tb.insertRow(); const th = document.createElement("th"); th.scope = "row"; th.textContent = k; tr.append(th); tr.insertCell(); }
  }
  rows.forEach(([, v], i) => { tb.rows[i].cells[1].textContent = v; });
}

function renderGauge(f) {
  const c = f.clearance || {};
  const g = $("gauge");
  const state = f.task.state;
  const near = c.now && (["INSERT", "RETRACT", "RECOVERY", "ATTACH"].includes(state) ||
    (["STOPPED", "ESTOP", "FAULT", "HOLD"].includes(state) && c.now.m < 0.3));
  if (!near) { g.classList.add("hidden"); return; }
  g.classList.remove("hidden");
  const v = c.now.m * 1000, verify = c.verify_margin_m * 1000, train = c.training_margin_m * 1000, top = 50;
  $("gauge-mm").textContent = v >= 299 ? "> 300" : F.num(v, 0);
  const fill = $("gauge-fill");
  fill.style.width = `${Math.max(0, Math.min(100, 100 * v / top))}%`;
  g.querySelector(".t-verify").style.left = `${100 * verify / top}%`;
  g.querySelector(".t-train").style.left = `${100 * train / top}%`;
  $("gauge-verify").style.left = `${100 * verify / top}%`; $("gauge-verify").textContent = F.num(verify, 0);
  $("gauge-train").style.left = `${100 * train / top}%`; $("gauge-train").textContent = F.num(train, 0);
  const cls = v < verify ? "g-bad" : (v < train ? "g-warn" : "g-ok");
  g.classList.remove("g-ok", "g-warn", "g-bad");
  g.classList.add(cls);
  const words = { "g-bad": `ALARM: under the ${F.num(verify, 0)} mm verification margin`,
    "g-warn": `warning: under the ${F.num(train, 0)} mm training margin`, "g-ok": "clear of both margins" }[cls];
  $("gauge-state").textContent = words;
  g.setAttribute("aria-valuenow", String(Math.round(Math.min(v, top))));
  g.setAttribute("aria-valuetext", `${F.num(v, 0)} mm, ${words}`);
  if (cls === "g-bad" && S.gaugeWas !== "g-bad") announce(`Man-way clearance alarm: ${F.num(v, 0)} millimetres`);
  S.gaugeWas = cls;
}

function serviceRestarted(f) {
  notice(`The service restarted at ${F.clock(f.service_started)}: the scene was reset (a new twin)` +
    `${f.task.fault_reason ? "; " + f.task.fault_reason : ""}. The 3D view reconnects by itself.`, "restart", 60);
  addTimeline("The service restarted; the scene was reset.", "warn", f.service_started);
  announce("The service restarted; the scene was reset");
  S.lastSeq = 0;
  refreshTask(); refreshHistory(); refreshCamera(true);
  setTimeout(checkViewer, 8000);
}

// --- the task: state, phases, decisions, recoveries, results ------------------------------
async function refreshTask() {
  if (S.fetching) { S.refetch = true; return; }
  S.fetching = true;
  const r = await api("GET", "/api/task");
  S.fetching = false;
  if (r.ok) { S.task = r.data; renderTask(r.data); }
  if (S.refetch) { S.refetch = false; refreshTask(); }
}

// the one state-to-colour table (static/palette.json, ISA-101): grey and calm in normal
// operation, colour only for the abnormal; header, phase list, cards and the 3D view use it
const LEVELS = { normal: 1, active: 1, attention: 1, alarm: 1, stale: 1 };
let PALETTE = { states: {} };
async function loadPalette() {
  try {
    PALETTE = await (await fetch("/static/palette.json")).json();
    const root = document.documentElement.style;
    for (const [level, c] of Object.entries(PALETTE.levels || {})) {
      for (const [k, v] of Object.entries(c)) root.setProperty(`--${level}-${k}`, v);
    }
    if (S.task) renderTask(S.task);
  } catch (e) { /* the CSS's own copies of the table stand */ }
}
function level(state) {
  const l = (PALETTE.states || {})[state] || (RUNNING.has(state) ? "active" : (["ESTOP", "FAULT"].includes(state) ? "alarm" :
    (["HOLD", "STOPPED"].includes(state) ? "attention" : "normal")));
  return LEVELS[l] ? l : "normal";
}
function stateClass(state) {
  return `s-${state} lv-${level(state)}`;
}
function renderHeader(t) {
  const box = $("state-box");
  box.className = `state ${stateClass(t.state)}`;
  $("task-state").textContent = t.state;
  const phase = t.phase && !RUNNING.has(t.state) && t.state !== "IDLE" && t.state !== "DONE" ? `in ${t.phase}` :
    (RUNNING.has(t.state) ? (t.busy ? "running" : "finished") : "");
  // (a FAULT or an e-stop is not "stopped by the operator": the header and the panel agree)
  $("task-phase").textContent = t.state === "HOLD" && t.hold ? `${t.hold.point || t.hold}` : phase;
  $("estop").classList.toggle("latched", t.state === "ESTOP");
  if (t.state !== "ESTOP" && S.task && S.task.state === "ESTOP") $("estop-reply").classList.add("hidden");
}

let lastState = null;
function renderTask(t) {
  renderHeader(t);
  if (t.state !== lastState) {
    if (["ESTOP", "FAULT", "HOLD", "STOPPED", "DONE"].includes(t.state)) {
      announce(`${t.state}${t.fault_reason ? ": " + t.fault_reason : ""}`);
    }
    if (t.state !== "ESTOP") $("estop-reply").classList.add("hidden");
    lastState = t.state;
  }
  renderPhases(t);
  renderButtons();
  renderDecision(t);
  renderStopped(t);
  renderCards(t);
  renderMetrics(t);
  if (!S.holdsPending) { // the server's holds, unless the operator is changing them now
    $("hold-perceive").checked = !!(t.holds || {}).after_perceive;
    $("hold-insert").checked = !!(t.holds || {}).before_insert;
  }
  if (t.recoveries_planning) setTimeout(refreshTask, 400);
  if (t.busy) refreshCamera(false);
}

function phaseStatus(t, p) {
  const it = t.interrupted || {};
  if (t.phase === p && t.busy && t.state === p) return "active";
  if (t.phase === p && t.state === "HOLD") return "held";
  if (it.phase === p && !it.finished && ["FAULT", "STOPPED", "ESTOP", "RECOVERY"].includes(t.state)) {
    return t.state === "FAULT" || it.cause === "e-stop" ? "failed" : "stopped";
  }
  if (t.results && t.results[p]) return "done";
  return "pending";
}
const PHASE_LEVEL = { done: "normal", active: "active", held: "attention", failed: "alarm", stopped: "attention", pending: "normal" };
const MARKS = { done: "✓", active: "▶", held: "❚❚", failed: "✕", stopped: "■", pending: "·" };
const WORDS = { done: "done", active: "running", held: "on hold", failed: "interrupted", stopped: "stopped by the operator", pending: "not run" };
function renderPhases(t) {
  const ol = $("phases");
  if (!ol.children.length) {
    for (const p of PHASES) {
      const li = document.createElement("li");
      li.id = "phase-" + p;
      li.innerHTML = '<span class="mark" aria-hidden="true"></span><span class="name"></span><span class="time"></span><div class="bar" aria-hidden="true"><div></div></div>';
      li.querySelector(".name").textContent = p;
      ol.append(li);
    }
  }
  for (const p of PHASES) {
    const li = $("phase-" + p);
    const st = phaseStatus(t, p);
    li.className = `${st} lv-${PHASE_LEVEL[st]}`;
    li.querySelector(".mark").textContent = MARKS[st];
    const r = (t.results || {})[p];
    const exp = S.expected[p];
    const time = li.querySelector(".time");
    time.dataset.started = st === "active" ? (t.phase_started || "") : "";
    time.textContent = r && st === "done" ? F.sec(r.wall_s) : (st === "active" ? "" : (exp ? `~${F.sec(exp)}` : ""));
    li.querySelector(".bar").style.display = st === "active" ? "" : "none";
    li.setAttribute("aria-label", `${p}: ${WORDS[st]}${r && st === "done" ? ", took " + F.sec(r.wall_s) : ""}`);
  }
  tickClocks();
}
function tickClocks() {
  if (S.everUp && !S.linkUp) return; // the link is lost: the clocks stand at the last known values
  const now = S.frame ? S.frame.wall_t + (performance.now() - S.frameAt) / 1000 : serverNow();
  let total = 0, expected = 0;
  for (const p of PHASES) {
    const el = document.querySelector(`#phase-${p} .time`);
    if (!el) continue;
    const r = S.task && (S.task.results || {})[p];
    if (r) total += r.wall_s || 0;
    expected += S.expected[p] || 0;
    if (!el.dataset.started) continue;
    const el_s = Math.max(0, now - Number(el.dataset.started));
    const exp = S.expected[p];
    total += el_s;
    el.textContent = exp ? `${F.sec(el_s)} / ~${F.sec(exp)}` : F.sec(el_s);
    el.parentElement.querySelector(".bar > div").style.width = exp ? `${Math.min(100, 100 * el_s / exp)}%` : "0";
  }
  const t = S.task;
  $("run-clock").textContent = t && t.run_id ? `run ${t.run_id}: ${F.sec(total, 0)}${expected ? ` of ~${F.sec(expected, 0)}` : ""}` : "";
}

function allowedWhy(cmd) {
  if (!S.linkUp) return "the link to the console is down";
  if (!S.token) return "no token: enter it (header, right)";
  if (S.tokenOk === false) return "the token was refused";
  const c = S.command;
  if (c && c.holder && !mine(c.holder)) return `${c.holder.station} (${c.holder.client}) holds command: request it (header)`;
  const a = S.task && S.task.allowed;
  if (!a) return "waiting for the console";
  return a[cmd] === undefined ? null : a[cmd];
}
function renderButtons() {
  for (const b of document.querySelectorAll("button[data-cmd]")) {
    const w = allowedWhy(b.dataset.cmd);
    b.disabled = w !== null;
    b.title = w || "";
  }
  const hw = allowedWhy("holds");
  for (const id of ["hold-perceive", "hold-insert"]) { $(id).disabled = hw !== null; $(id).title = hw || ""; }
  const t = S.task;
  const nxt = t && t.next_phase;
  $("step").textContent = nxt ? `Next phase: ${nxt}` : "Next phase";
  if (t && t.allowed && ["STOPPED", "FAULT"].includes(t.state) && t.allowed.reset) why("why-task", `Reset: ${t.allowed.reset}`);
  else if (t && !["STOPPED", "FAULT"].includes(t.state) && $("why-task").dataset.auto) why("why-task", "");
  $("why-task").dataset.auto = t && t.allowed && ["STOPPED", "FAULT"].includes(t.state) && t.allowed.reset ? "1" : "";
}

function fact(dl, label, value, cls) {
  const dt = document.createElement("dt"); dt.textContent = label;
  const dd = document.createElement("dd"); dd.textContent = value; if (cls) dd.className = cls;
  dl.append(dt, dd);
}
let decisionShown = null;
function renderDecision(t) {
  const box = $("decision");
  const hold = t.hold;
  if (!hold) { box.classList.add("hidden"); decisionShown = null; return; }
  box.classList.remove("hidden");
  const key = `${hold.point}|${hold.since}`;
  if (key === decisionShown) return;
  decisionShown = key;
  $("decision-title").textContent = `Hold ${hold.point}: your decision`;
  const d = hold.details || {};
  $("decision-summary").textContent = Object.keys(d).length ? "" : hold.summary;
  const dl = $("decision-facts"); dl.innerHTML = "";
  const fig = $("decision-figure");
  if (hold.point === "after PERCEIVE") {
    fig.classList.remove("hidden");
    $("decision-image").src = `/api/camera/perceived.jpg?t=${Date.now()}`;
    if (d.x_m !== undefined) fact(dl, "compartment", `${F.m(d.x_m)}, ${F.m(d.y_m)}, ${F.deg(d.yaw_deg)}`);
    if (d.nominal_x_m !== undefined) {
      fact(dl, "nominal", `${F.m(d.nominal_x_m)}, ${F.m(d.nominal_y_m)}, ${F.deg(d.nominal_yaw_deg)}`);
      const off = Math.abs(d.deviation_deg) > d.limit_deg || d.deviation_m > Math.SQRT2 * d.limit_m;
      fact(dl, "deviation", `${F.mm(d.deviation_m, 0)}, ${F.deg(d.deviation_deg)} (the layout allows ±${F.mm(d.limit_m, 0)} ` +
        `per axis, ±${F.num(d.limit_deg, 0)}°)`, off ? "alarm" : "");
    }
    if (d.fitness !== undefined) {
      const ok = d.min_fitness === null || d.fitness >= d.min_fitness;
      fact(dl, "fitness", `${F.num(d.fitness, 2)} (needs ≥ ${F.num(d.min_fitness, 2)})`, ok ? "good" : "alarm");
    }
    if (d.rmse_m !== undefined) fact(dl, "fit RMSE", `${F.mm(d.rmse_m)} (at most ${F.mm(d.max_rmse_m, 0)})`);
    if (d.method) fact(dl, "method", `${d.method}, ${d.frames} frame(s)${d.fused_frames ? `, fused ${d.fused_frames}` : ""}`);
  } else {
    fig.classList.add("hidden");
    if (d.min_clearance_m !== undefined) {
      fact(dl, "min clearance", `${F.mm(d.min_clearance_m, 0)} (margin ${F.mm(d.margin_m, 0)})`,
        d.min_clearance_m >= 0.015 ? "good" : "alarm");
      fact(dl, "duration", F.sec(d.duration_s));
      fact(dl, "headroom", `${F.mm(d.min_clearance_m - d.margin_m, 0)} above the ${F.mm(d.margin_m, 0)} limit`);
      fact(dl, "path", "verified against the scene now; drawn pale blue in the 3D view");
      fact(dl, "planner", d.method_used ? d.method_used : "the passage policy");
    }
  }
  if (d.approve_starts) {
    fact(dl, "Approve starts", `${d.approve_starts}${d.approve_duration_s != null ? `, about ${F.sec(d.approve_duration_s)}` : ""}`);
  }
  $("decision-reason").value = "";
  why("why-decision", "");
}

function renderStopped(t) {
  const box = $("stopped");
  const it = t.interrupted;
  const show = ["STOPPED", "FAULT", "ESTOP"].includes(t.state) && (it || t.state === "FAULT");
  if (!show) { box.classList.add("hidden"); return; }
  box.classList.remove("hidden");
  box.classList.toggle("s-bad", t.state !== "STOPPED");
  const cause = it ? ({ "e-stop": "by the E-STOP", operator: "by the operator", fault: "by a fault", link: "by a lost link" }[it.cause] || "") : "";
  const head = t.state === "FAULT" ? "FAULT" : (t.state === "ESTOP" ? "E-STOP" : "Stopped");
  $("stopped-title").textContent = it && it.phase
    ? `${head}: ${it.phase} ${it.finished ? "finished, then stopped" : "interrupted"} ${cause}` : `${head} ${cause}`;
  $("stopped-where").textContent = t.fault_reason || "";
  const dl = $("stopped-facts"); dl.innerHTML = "";
  const s = t.situation || {};
  fact(dl, "arm", s.arm_in_manway ? `in the man-way (${F.mm(s.past_front_face_m, 0)} past its front face)` : (s.arm || "–"),
    s.arm_in_manway ? "alarm" : "");
  fact(dl, "dam", s.dam_text || "–", s.dam === "loose" ? "alarm" : "");
  fact(dl, "vacuum", s.vacuum_on ? `on${s.sealed ? ", sealed" : ", no seal"}` : "off");
  if (it && it.at) fact(dl, "at", F.clock(it.at));
  const next = $("stopped-next");
  const box2 = $("recoveries"); box2.innerHTML = "";
  if (t.state === "ESTOP") {
    next.textContent = "Reset releases the stop (nothing moves); then choose a verified way on below.";
  } else if (t.recoveries_planning) {
    next.textContent = "Checking the recoveries (each path verified against the scene now)…";
  } else {
    next.textContent = "Only verified recoveries are offered; each path is verified again before it moves.";
  }
  for (const o of t.recoveries || []) {
    const div = document.createElement("div"); div.className = "offer";
    const b = document.createElement("button");
    b.textContent = o.recommended ? `${o.label} (recommended)` : o.label;
    b.dataset.cmd = o.action; b.className = o.recommended ? "primary" : "";
    b.addEventListener("click", () => recover(o.action, o.label));
    const small = document.createElement("small");
    const d = o.detail || {};
    small.textContent = o.available
      ? [d.how, d.duration_s !== undefined ? F.sec(d.duration_s) : null,
         d.min_clearance_m !== undefined && d.min_clearance_m !== null ? `min clearance ${F.mm(d.min_clearance_m, 0)}` : null]
        .filter(Boolean).join(", ")
      : `not available: ${o.why}`;
    div.append(b, small);
    if (o.recommended && o.because) {
      const rec = document.createElement("small"); rec.className = "because"; rec.textContent = `recommended: ${o.because}`;
      div.append(rec);
      div.classList.add("recommended");
    }
    box2.append(div);
  }
  renderButtons();
}

function renderCards(t) {
  const box = $("cards");
  box.innerHTML = "";
  const res = t.results || {};
  const it = t.interrupted;
  let any = false;
  for (const p of PHASES) {
    const r = res[p];
    const stopped = it && it.phase === p && !it.finished && ["FAULT", "STOPPED", "ESTOP", "RECOVERY"].includes(t.state);
    if (!r && !stopped) continue;
    any = true;
    const card = document.createElement("article");
    card.className = "card" + (stopped ? " failed" : "");
    card.setAttribute("aria-label", `${p} result`);
    const h = document.createElement("h3");
    h.innerHTML = "<span></span><span class='sub'></span>";
    h.children[0].textContent = p;
    h.children[1].textContent = stopped ? "interrupted" : (r.resumed ? "resumed" : "done");
    card.append(h);
    const dl = document.createElement("dl");
    if (stopped) fact(dl, "stopped", it.reason || t.fault_reason || "");
    if (r && !stopped) for (const [k, v] of F.card(p, r)) fact(dl, k, v);
    card.append(dl);
    if (r) {
      const det = document.createElement("details");
      const sum = document.createElement("summary"); sum.textContent = "raw data";
      const pre = document.createElement("pre"); pre.textContent = F.raw(r);
      det.append(sum, pre); card.append(det);
    }
    box.append(card);
  }
  for (const rec of t.recovered || []) {
    any = true;
    const card = document.createElement("article");
    card.className = "card" + (rec.ok ? "" : " failed");
    const h = document.createElement("h3");
    h.textContent = `Recovery: ${rec.action === "put_back" ? "dam put back" : rec.action}`;
    const dl = document.createElement("dl");
    if (rec.ok) {
      fact(dl, "done", rec.action === "retract" ? "the arm is home" : "the dam is on its stand, the arm home");
      if (rec.duration_s !== undefined) fact(dl, "motion", F.sec(rec.duration_s));
      if (rec.min_clearance_m !== undefined && rec.min_clearance_m !== null) fact(dl, "min clearance", F.mm(rec.min_clearance_m, 0));
    } else fact(dl, "failed", rec.error);
    card.append(h, dl);
    box.append(card);
  }
  if (!any) box.innerHTML = '<p class="hint">No phase has finished in this run yet.</p>';
}

function share(ks) { return !ks || !ks[1] ? "–" : `${ks[0]}/${ks[1]} (${F.num(100 * ks[0] / ks[1], 1)} %)`; }
function renderMetrics(t) {
  const r = t.results || {};
  const per = (r.PERCEIVE || {}).error_rate_pct || {};
  const nav = (r.NAVIGATE || {}).error_rate_pct || {};
  const ins = r.INSERT || {};
  const h = S.history || {};
  const operator = t.state === "STOPPED" && String(t.fault_reason || "").startsWith("stopped by the operator");
  const runTask = t.state === "DONE" ? "yes" : (operator ? "stopped by the operator" :
    (["FAULT", "ESTOP", "STOPPED"].includes(t.state) ? "no" : "–"));
  const rows = [
    ["Perception error rate, translation", F.pct(per.translation_pct), F.pct(h.perception_translation_pct), "4.66 %"],
    ["Perception error rate, orientation", F.pct(per.orientation_pct), F.pct(h.perception_orientation_pct), "2.16 %"],
    ["Navigation error rate, translation", F.pct(nav.translation_pct), F.pct(h.navigation_translation_pct), "0.95 %"],
    ["Navigation error rate, orientation", F.pct(nav.orientation_pct), F.pct(h.navigation_orientation_pct), "4.49 %"],
    ["Trajectory success", ins.verification ? (ins.verification.collision_free ? "yes" : "no") :
      (t.state === "FAULT" && String(t.fault_reason || "").startsWith("INSERT") ? "no" : "–"), share(h.trajectory_success), "100 %"],
    ["Task success", runTask, share(h.task_success), "92.0 %"],
    ["Stopped by the operator (not in task success)", operator ? "yes" : "–",
      h.operator_stopped === undefined ? "–" : String(h.operator_stopped), "–"],
  ];
  const tb = $("metrics").tBodies[0];
  tb.innerHTML = "";
  for (const row of rows) {
    const tr = tb.insertRow();
    row.forEach((c, i) => {
      const cell = i === 0 ? document.createElement("th") : document.createElement("td");
      if (i === 0) cell.scope = "row";
      cell.textContent = c; tr.append(cell);
    });
  }
}

async function refreshHistory() {
  const r = await api("GET", "/api/metrics");
  if (!r.ok) return;
  S.history = r.data.table4;
  S.expected = Object.fromEntries(Object.entries(r.data.phase_wall_s || {}).map(([k, v]) => [k, v.mean]));
  if (S.task) { renderMetrics(S.task); renderPhases(S.task); }
}
let historyKey = null;
function refreshHistoryOnce(key) { if (key !== historyKey) { historyKey = key; setTimeout(refreshHistory, 300); } }

// --- camera and 3D view ---------------------------------------------------------------------
function refreshCamera(force) {
  const now = performance.now();
  if (S.camBusy || (!force && now - S.camAt < 2000)) return;
  S.camBusy = true; S.camAt = now;
  const s = Date.now();
  let left = 3;
  const done = () => { if (--left === 0) { S.camBusy = false; $("cam-age").textContent = `at ${F.clock(serverNow())}`; } };
  for (const [id, url] of [["cam-color", "/api/camera/color.jpg"], ["cam-depth", "/api/camera/depth.png"],
    ["overview-img", "/api/camera/overview.jpg"]]) {  // the overview inset: the robot in the cell from above
    const img = $(id);
    img.onload = done; img.onerror = done;
    img.src = `${url}?t=${s}`;
  }
}
const VIEW_PATH = "/viser/";  // server/api/viewer_proxy.py PAGE
async function setupViewer() {
  const frame = $("viser");
  frame.addEventListener("load", () => {
    try {
      // same origin: the stop key is caught inside the 3D view too, before the view sees it
      frame.contentWindow.addEventListener("keydown", onKey, true);
      labelViewButtons(frame.contentDocument);
      const view = frame.contentWindow.manwayView || {};
      $("viewer-status").textContent = view.software
        ? "software rendering: redrawn twice a second at half resolution; the stop key works inside it"
        : "the stop key works inside it";
    } catch (e) { /* another origin: the stop key works outside the view only */ }
  });
  // the view's page starts at once (its client takes seconds to start): /api/viewer only says
  // whether the view is there, and the page is dropped when it is not
  const local = ["127.0.0.1", "localhost", "::1", "[::1]"].includes(location.hostname);
  const wsProto = location.protocol === "https:" ? "wss:" : "ws:";
  const query = S.token && !local ? `?websocket=${encodeURIComponent(`${wsProto}//${location.host}/viser?token=${S.token}`)}` : "";
  frame.src = VIEW_PATH + query;
  const r = await api("GET", "/api/viewer");
  if (!r.ok || !r.data.enabled) { frame.src = "about:blank"; $("viewer-status").textContent = "3D view disabled"; return; }
  if (r.data.path !== VIEW_PATH) frame.src = r.data.path + query;
}
function labelViewButtons(doc) {
  // the viser client's icon-only buttons get names (screen readers; the accessibility check)
  const label = () => {
    for (const b of doc.querySelectorAll("button:not([aria-label])")) {
      if ((b.textContent || "").trim() || b.title) continue;
      b.setAttribute("aria-label", b.className.includes("Notification-closeButton") ? "Close this notice" : "3D view control");
    }
  };
  label();
  new doc.defaultView.MutationObserver(label).observe(doc.body, { childList: true, subtree: true });
}
async function checkViewer() {
  const r = await api("GET", "/api/viewer");
  if (r.ok && r.data.enabled && r.data.clients < 1) $("viser").src = $("viser").src; // reconnect the view's client
}

// --- who commands ---------------------------------------------------------------------------
// One station holds command (server/task/command_seat.py); this page is a station named at
// log-in. The others watch (and may stop); they ask for command, the holder grants it, or they
// take it over (logged, with a reason).
function mine(h) { return !!h && !!S.station && h.station === S.station && h.client === "page"; }
function renderCommand(c) {
  const before = JSON.stringify(S.command);
  S.command = c;
  const text = $("command-text"), act = $("command-act"), grant = $("command-grant");
  const box = $("command-box");
  const h = c.holder;
  let words, cls = "normal";
  act.classList.add("hidden"); grant.classList.add("hidden");
  if (!h) {
    words = "in command: nobody";
    if (S.tokenOk && S.station) { act.textContent = "Take command"; act.dataset.act = "claim"; act.classList.remove("hidden"); }
  } else if (mine(h)) {
    words = `in command: ${h.station} (this station)`;
    if (c.request) {
      cls = "attention";
      words += ` — ${c.request.station} asks for command`;
      grant.textContent = `Grant to ${c.request.station}`; grant.classList.remove("hidden");
    }
  } else {
    words = `in command: ${h.station} (${h.client}) — this station watches`;
    if (S.tokenOk && S.station) {
      const asked = c.request && c.request.station === S.station;
      act.textContent = asked ? "Take over…" : "Request command";
      act.dataset.act = asked ? "take" : "request";
      act.classList.remove("hidden");
    }
  }
  text.textContent = words;
  box.className = `command lv-${cls}`;
  if (JSON.stringify(c) !== before) renderButtons();
}
async function commandAct(what) {
  let r;
  if (what === "take") {
    const reason = window.prompt(`Take command from ${S.command && S.command.holder ? S.command.holder.station : "the holder"} ` +
      "without a grant? The take-over is logged with your reason.", "");
    if (!reason) return;
    r = await api("POST", "/api/command/take", { reason });
  } else {
    r = await api("POST", `/api/command/${what}`);
  }
  if (r.ok) renderCommand(r.data);
  why("why-command", r.ok ? "" : `Refused: ${r.why}`, !r.ok);
}

// --- alarms -----------------------------------------------------------------------------------
// The alarm list (server/task/alarms.py): priority, time, what and the data behind it,
// acknowledgement and return to normal. Events are in the timeline; notices pass.
const PRIO = { 1: "HIGH", 2: "MEDIUM", 3: "LOW" };
async function refreshAlarms() {
  const r = await api("GET", "/api/alarms");
  if (!r.ok) return;
  const known = new Set(S.alarms.map((a) => a.id));
  for (const a of r.data) if (!known.has(a.id) && a.active) announce(`Alarm, ${PRIO[a.priority] || ""} priority: ${a.text}`);
  S.alarms = r.data; renderAlarms();
}
function renderAlarmPill(sum) {
  const p = $("alarm-pill");
  const n = sum.unacknowledged, act = sum.active;
  p.textContent = !sum.in_list ? "alarms: none" : `alarms: ${act} active${n ? `, ${n} unacknowledged` : ""}`;
  p.className = `pill ${!sum.in_list ? "lv-normal" : (sum.highest === 1 ? "lv-alarm" : "lv-attention")}${n ? " unacked" : ""}`;
}
function renderAlarms() {
  // Rows are kept by alarm id and rebuilt only where the alarm changed: a table rebuilt on
  // every change elsewhere in the list took the Acknowledge button from under the
  // operator's pointer (the click landed on a detached row).
  const tb = $("alarms").tBodies[0];
  $("alarms-empty").classList.toggle("hidden", S.alarms.length > 0);
  const old = new Map([...tb.rows].map((tr) => [tr.dataset.id, tr]));
  const rows = S.alarms.map((a) => {
    const sig = JSON.stringify([a.key, a.priority, a.text, a.data, a.raised, a.active, a.cleared, a.acknowledged,
      a.acknowledged_by]);
    const tr = old.get(String(a.id));
    return tr && tr.dataset.sig === sig ? tr : alarmRow(a, sig);
  });
  const same = rows.length === tb.rows.length && rows.every((tr, i) => tb.rows[i] === tr);
  if (!same) tb.replaceChildren(...rows);
  renderButtons();
}
function alarmRow(a, sig) {
  const tr = document.createElement("tr");
  tr.className = `alarm lv-${a.active ? (a.priority === 1 ? "alarm" : "attention") : "normal"}${a.acknowledged ? "" : " unacked"}` +
    (a.active ? " active" : " cleared");
  tr.dataset.key = a.key; tr.dataset.id = String(a.id); tr.dataset.sig = sig;
  const cells = [PRIO[a.priority] || a.priority, F.clock(a.raised), null,
    a.active ? "active" : `back to normal ${F.clock(a.cleared)}`];  // the acknowledgement joins the last
  cells.forEach((v, i) => {
    const td = tr.insertCell();
    if (i !== 2) { td.textContent = v; return; }
    const det = document.createElement("details");
    const sum = document.createElement("summary"); sum.textContent = a.text;
    const pre = document.createElement("pre"); pre.textContent = F.raw(a.data);
    det.append(sum, pre); td.append(det);
  });
  const td = tr.lastChild;  // the state, then the acknowledgement below it
  const ack = document.createElement("div");
  if (a.acknowledged) {
    ack.textContent = `ack ${F.clock(a.acknowledged)}${a.acknowledged_by ? " by " + a.acknowledged_by.station : ""}`;
    td.append(ack);
  } else {
    const b = document.createElement("button");
    b.textContent = "Acknowledge"; b.dataset.cmd = "ack"; b.className = "ack";
    b.addEventListener("click", async () => {
      const r = await api("POST", `/api/alarms/${a.id}/ack`);
      why("why-alarms", r.ok ? "" : `Refused: ${r.why}`, !r.ok);
      refreshAlarms();
    });
    td.append(ack); ack.append(b);
  }
  return tr;
}

// --- commands ---------------------------------------------------------------------------------
async function command(whyId, method, path, body, idem) {
  why(whyId, "sent: waiting for the console…");
  $(whyId).classList.add("pending");
  const r = await api(method, path, body, idem);
  $(whyId).classList.remove("pending");
  if (r.ok) {
    why(whyId, "");
    if (r.data && r.data.state) { S.task = { ...(S.task || {}), ...r.data }; renderTask(S.task); }
    refreshTask();
  } else {
    why(whyId, `Refused: ${r.why}`, true);
    refreshTask();
  }
  return r;
}
function recover(action, label) { command("why-recover", "POST", "/api/task/recover", { action }); addTimeline(`${label}: asked.`, ""); }

async function takeCommandIfFree() {  // at log-in: this station takes command when nobody holds it
  const r = await api("POST", "/api/command/claim");
  if (r.ok) renderCommand(r.data);
  else { const c = await api("GET", "/api/command"); if (c.ok) renderCommand(c.data); }
}
async function checkToken() {
  if (!S.token) { S.tokenOk = false; renderLink(); renderBanner(); renderButtons(); return; }
  S.tokenOk = null; renderLink();
  const r = await api("POST", "/api/auth");
  S.tokenOk = r.ok ? true : (r.status === 401 ? false : null);
  renderLink(); renderBanner(); renderButtons();
}

function wire() {
  $("estop").addEventListener("click", () => estop("button"));
  $("run-all").addEventListener("click", () => command("why-task", "POST", "/api/task/run", undefined, true));
  $("step").addEventListener("click", () => command("why-task", "POST", "/api/task/step", undefined, true));
  $("abort").addEventListener("click", () => command("why-task", "POST", "/api/task/abort"));
  $("reset").addEventListener("click", () => command("why-task", "POST", "/api/reset"));
  $("scene-reset").addEventListener("click", () => {
    const raw = $("seed").value.trim();
    const seed = Number(raw);
    if (raw === "" || !Number.isInteger(seed) || seed < 0) { why("why-scene", "The seed must be a whole number, 0 or more.", true); return; }
    command("why-scene", "POST", "/api/scene/reset", { seed }).then((r) => { if (r.ok) refreshCamera(true); });
  });
  const holds = async () => {
    S.holdsPending = (S.holdsPending || 0) + 1;
    const r = await api("POST", "/api/task/holds",
      { after_perceive: $("hold-perceive").checked, before_insert: $("hold-insert").checked });
    S.holdsPending -= 1;
    why("why-task", r.ok ? "" : `Refused: ${r.why}`, !r.ok);
    if (r.ok && !S.holdsPending) { S.task = { ...(S.task || {}), ...r.data }; renderTask(S.task); }
    else if (!r.ok) refreshTask();
  };
  $("hold-perceive").addEventListener("change", holds);
  $("hold-insert").addEventListener("change", holds);
  $("approve").addEventListener("click", () => command("why-decision", "POST", "/api/task/approve", { reason: $("decision-reason").value }));
  $("refuse").addEventListener("click", () => command("why-decision", "POST", "/api/task/refuse", { reason: $("decision-reason").value }));
  $("decision-image").addEventListener("click", (ev) => ev.target.classList.toggle("big"));
  const dialog = $("token-dialog");
  $("token-open").addEventListener("click", () => { $("token").value = S.token; $("station").value = S.station; dialog.showModal(); });
  $("token-form").addEventListener("submit", (ev) => {
    if (ev.submitter && ev.submitter.value === "save") {
      S.token = $("token").value.trim();
      S.station = $("station").value.trim();
      if (S.token) sessionStorage.setItem("manway-token", S.token); else sessionStorage.removeItem("manway-token");
      if (S.station) sessionStorage.setItem("manway-station", S.station); else sessionStorage.removeItem("manway-station");
      checkToken().then(() => { if (S.tokenOk && S.station) takeCommandIfFree(); });
    }
  });
  $("command-act").addEventListener("click", (ev) => commandAct(ev.currentTarget.dataset.act));
  $("command-grant").addEventListener("click", () => commandAct("grant"));
  $("notice-close").addEventListener("click", () => clearNotice());
  $("alarm-pill").addEventListener("click", () => { $("h-alarms").scrollIntoView(); $("alarms-box").focus(); });
  const large = () => {
    const on = localStorage.getItem("manway-large-text") === "1";
    document.body.classList.toggle("large-text", on);
    $("text-size").setAttribute("aria-pressed", String(on));
  };
  $("text-size").addEventListener("click", () => {
    localStorage.setItem("manway-large-text", localStorage.getItem("manway-large-text") === "1" ? "0" : "1");
    large();
  });
  large();
  setupViewer();  // first: the view's client is the slowest part of the page to start
  setInterval(() => { renderBanner(); tickClocks(); }, 250);
  loadPalette();
  connect();
  checkToken().then(() => {
    if (S.tokenOk && !S.station) $("token-open").click(); // log in: name this station
    else if (S.tokenOk) takeCommandIfFree();
  });
  refreshAlarms();
  refreshStopLine();
  setInterval(refreshStopLine, 30000);  // the port, should the console be restarted with another
  refreshTask();
  refreshHistory();
  refreshCamera(true);
}
wire();
