// Manway operator console: everything goes through the same REST/WebSocket API as scripts.
"use strict";
const PHASES = ["PERCEIVE", "PLAN_BASE", "NAVIGATE", "PICK", "INSERT", "ATTACH", "RETRACT"];
const $ = (id) => document.getElementById(id);
const params = new URLSearchParams(location.search);
if (params.get("token")) sessionStorage.setItem("manway-token", params.get("token"));
$("token").value = sessionStorage.getItem("manway-token") || "";
$("token").addEventListener("change", () => sessionStorage.setItem("manway-token", $("token").value.trim()));
let task = { state: "?", results: {} };
let lastEvent = 0;
let keySeq = 0;

function headers(idem) {
  const h = { "Content-Type": "application/json" };
  const t = $("token").value.trim();
  if (t) h["Authorization"] = "Bearer " + t;
  if (idem) h["Idempotency-Key"] = "ui-" + Date.now() + "-" + (keySeq++);
  return h;
}

async function api(method, path, body, idem = false) {
  const r = await fetch(path, { method, headers: headers(idem), body: body === undefined ? undefined : JSON.stringify(body) });
  let data = null;
  try { data = await r.json(); } catch (e) { data = null; }
  if (!r.ok) {
    const msg = (data && data.detail) ? (typeof data.detail === "string" ? data.detail : JSON.stringify(data.detail)) : r.statusText;
    addTimeline(`${method} ${path}: ${r.status} ${msg}`, "bad");
    throw new Error(msg);
  }
  return data;
}

function addTimeline(text, cls) {
  const li = document.createElement("li");
  li.textContent = new Date().toLocaleTimeString() + "  " + text;
  if (cls) li.className = cls;
  $("timeline").prepend(li);
  while ($("timeline").children.length > 200) $("timeline").lastChild.remove();
}

// --- task panel ------------------------------------------------------------------------
function buildPhases() {
  for (const p of PHASES) {
    const li = document.createElement("li");
    li.id = "phase-" + p;
    const name = document.createElement("span");
    name.textContent = p;
    const b = document.createElement("button");
    b.textContent = "run";
    b.dataset.phase = p;
    b.addEventListener("click", () => api("POST", `/api/task/phases/${p}`, undefined, true).catch(() => {}));
    li.append(name, b);
    $("phases").append(li);
  }
}

function renderTask(t) {
  task = t;
  $("task-state").textContent = t.state;
  const idx = PHASES.indexOf(t.state);
  for (const p of PHASES) {
    const li = $("phase-" + p);
    li.className = "";
    if (t.results && t.results[p]) li.className = "done";
    if (p === t.state && t.busy) li.className = "active";
  }
  if (t.state === "FAULT" && t.fault_reason) {
    $("fault").textContent = "FAULT: " + t.fault_reason;
    $("fault").classList.remove("hidden");
  } else { $("fault").classList.add("hidden"); }
  $("estop").classList.toggle("latched", t.state === "ESTOP");
  renderHold(t);
  renderResults(t.results || {});
  renderMetrics(t);
  void idx;
}

function renderHold(t) {
  const hold = t.hold || null;
  if (hold) {
    $("hold-text").textContent = `HOLD at ${hold.point}: ${hold.summary || "awaiting approval"}`;
    $("hold-box").classList.remove("hidden");
  } else { $("hold-box").classList.add("hidden"); }
}

function fmt(v) {
  if (typeof v === "number") return Math.abs(v) >= 100 || Number.isInteger(v) ? String(v) : v.toPrecision(4);
  return JSON.stringify(v);
}

function renderResults(results) {
  const box = $("results");
  box.innerHTML = "";
  for (const p of PHASES) {
    if (!results[p]) continue;
    const div = document.createElement("div");
    div.className = "result";
    const h = document.createElement("h4");
    h.textContent = p;
    const pre = document.createElement("pre");
    const lines = [];
    for (const [k, v] of Object.entries(results[p])) {
      if (Array.isArray(v) && v.length > 12) lines.push(`${k}: [${v.length} items]`);
      else lines.push(`${k}: ${fmt(v)}`);
    }
    pre.textContent = lines.join("\n");
    div.append(h, pre);
    box.append(div);
  }
}

let history = null;  // Table 4 over the run history (GET /api/metrics -> table4)
function pct(v) { return v === undefined || v === null ? "–" : Number(v).toFixed(2) + " %"; }
function share(ks) {
  if (!ks || !ks[1]) return "–";
  return `${ks[0]}/${ks[1]} (${(100 * ks[0] / ks[1]).toFixed(1)} %)`;
}
function renderMetrics(t) {
  const r = t.results || {};
  const per = (r.PERCEIVE || {}).error_rate_pct || {};
  const nav = (r.NAVIGATE || {}).error_rate_pct || {};
  const ins = r.INSERT || {};
  const h = history || {};
  const rows = [
    ["Perception error rate, translation", pct(per.translation_pct), pct(h.perception_translation_pct), "4.66 %"],
    ["Perception error rate, orientation", pct(per.orientation_pct), pct(h.perception_orientation_pct), "2.16 %"],
    ["Navigation error rate, translation", pct(nav.translation_pct), pct(h.navigation_translation_pct), "0.95 %"],
    ["Navigation error rate, orientation", pct(nav.orientation_pct), pct(h.navigation_orientation_pct), "4.49 %"],
    ["Trajectory success", ins.verification ? (ins.verification.collision_free ? "yes" : "no") :
      (t.state === "FAULT" && t.fault_reason && t.fault_reason.startsWith("INSERT") ? "no" : "–"),
      share(h.trajectory_success), "100 %"],
    ["Task success", t.state === "DONE" ? "yes" : (t.state === "FAULT" || t.state === "ESTOP" ? "no" : "–"),
      share(h.task_success), "92.0 %"],
  ];
  const tb = $("metrics").querySelector("tbody");
  tb.innerHTML = "";
  for (const row of rows) {
    const tr = document.createElement("tr");
    for (const c of row) { const td = document.createElement("td"); td.textContent = c; tr.append(td); }
    tb.append(tr);
  }
}

// --- telemetry --------------------------------------------------------------------------
function renderTelemetry(f) {
  const deg = (a) => a.map((v) => (v * 180 / Math.PI).toFixed(1)).join(", ");
  const rows = [
    ["sim time", f.time_s.toFixed(2) + " s"],
    ["joints [deg]", deg(f.q)],
    ["joint speed [deg/s]", deg(f.qdot)],
    ["TCP in W [m]", f.tcp_pose_w.position_m.map((v) => v.toFixed(3)).join(", ")],
    ["base in W: x, y [m], yaw [deg]", `${f.base_pose_w.x_m.toFixed(3)}, ${f.base_pose_w.y_m.toFixed(3)}, ${f.base_pose_w.yaw_deg.toFixed(1)}`],
    ["gripper", `${f.gripper.vacuum_on ? "vacuum on" : "off"}, ${f.gripper.sealed ? "sealed" : "no seal"}, ${f.gripper.vacuum_kpa.toFixed(0)} kPa`],
    ["dam", f.dam.state],
    ["motion", f.stopped ? "STOPPED" : (f.arm_moving ? "arm moving" : "still")],
  ];
  const tb = $("telemetry");
  tb.innerHTML = "";
  for (const [k, v] of rows) {
    const tr = document.createElement("tr");
    tr.innerHTML = "<td></td><td></td>";
    tr.children[0].textContent = k;
    tr.children[1].textContent = v;
    tb.append(tr);
  }
  if (f.task.state !== task.state || f.task.busy !== task.busy) refreshTask();
  for (const e of f.events || []) {
    if (e.seq > lastEvent) {
      lastEvent = e.seq;
      const { seq, t, type, ...rest } = e;
      addTimeline(`${type || "event"} ${JSON.stringify(rest).slice(0, 160)}`);
    }
  }
  window.manwayTelemetryFrames = (window.manwayTelemetryFrames || 0) + 1;
}

function connectTelemetry() {
  const proto = location.protocol === "https:" ? "wss" : "ws";
  const t = $("token").value.trim();
  const ws = new WebSocket(`${proto}://${location.host}/ws/telemetry` + (t ? `?token=${encodeURIComponent(t)}` : ""));
  ws.onopen = () => { $("conn").textContent = "live"; $("conn").className = "pill ok"; };
  ws.onmessage = (ev) => { try { renderTelemetry(JSON.parse(ev.data)); } catch (e) { console.error(e); } };
  ws.onclose = () => { $("conn").textContent = "disconnected"; $("conn").className = "pill bad"; setTimeout(connectTelemetry, 1000); };
}

async function refreshTask() {
  try { renderTask(await api("GET", "/api/task")); } catch (e) { /* shown in the timeline */ }
}

async function refreshHistory() {
  try { history = (await api("GET", "/api/metrics")).table4; renderMetrics(task); } catch (e) { /* shown */ }
}

function refreshCamera() {
  const s = Date.now();
  $("cam-color").src = `/api/camera/color.jpg?t=${s}`;
  $("cam-depth").src = `/api/camera/depth.png?t=${s}`;
}

async function setupViewer() {
  try {
    const v = await api("GET", "/api/viewer");
    if (v.enabled) {
      $("viser").src = `${location.protocol}//${location.hostname}:${v.port}/`;
      $("viewer-status").textContent = `viser on port ${v.port}`;
    } else { $("viewer-status").textContent = "3D view disabled"; }
  } catch (e) { $("viewer-status").textContent = "3D view unavailable"; }
}

async function estop() {
  try { await api("POST", "/api/estop"); addTimeline("E-STOP sent", "bad"); } catch (e) { /* shown */ }
  refreshTask();
}

function wire() {
  buildPhases();
  $("estop").addEventListener("click", estop);
  document.addEventListener("keydown", (ev) => {
    if ((ev.code === "Space" || ev.code === "Escape") && ev.target.tagName !== "INPUT") { ev.preventDefault(); estop(); }
  });
  $("run-all").addEventListener("click", () => api("POST", "/api/task/run", undefined, true).then(renderTask).catch(() => {}));
  $("step").addEventListener("click", () => api("POST", "/api/task/step", undefined, true).then(renderTask).catch(() => {}));
  $("abort").addEventListener("click", () => api("POST", "/api/task/abort").then(renderTask).catch(() => {}));
  $("reset").addEventListener("click", () => api("POST", "/api/reset").then(renderTask).catch(() => {}));
  $("scene-reset").addEventListener("click", () =>
    api("POST", "/api/scene/reset", { seed: Number($("seed").value) }).then(() => { refreshCamera(); refreshTask(); }).catch(() => {}));
  $("cam-refresh").addEventListener("click", refreshCamera);
  const holds = () => api("POST", "/api/task/holds", { after_perceive: $("hold-perceive").checked, before_insert: $("hold-insert").checked }).catch(() => {});
  $("hold-perceive").addEventListener("change", holds);
  $("hold-insert").addEventListener("change", holds);
  $("approve").addEventListener("click", () => api("POST", "/api/task/approve").then(renderTask).catch(() => {}));
  $("refuse").addEventListener("click", () => api("POST", "/api/task/refuse").then(renderTask).catch(() => {}));
  connectTelemetry();
  setupViewer();
  refreshTask();
  refreshHistory();
  refreshCamera();
  setInterval(refreshHistory, 3000);
  setInterval(refreshTask, 1000);
}
wire();
