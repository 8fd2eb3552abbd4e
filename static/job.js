// The job view: the whole job (server/task/job.py) as the operator reads it. Its procedure as
// a step list (man-way, segment, what the step does), each step's state with its progress and
// time set against the run history (the median wall time of the same phase in past runs,
// GET /api/metrics), the holds in force and the one the job waits on, the step where it
// stopped and why; and the job's commands: start (kind and man-ways from the site), resume,
// cancel. The same REST API (and token, station) as scripts: GET /api/job once a second.
import * as F from "/static/format.js";

const $ = (id) => document.getElementById(id);
const J = { job: null, history: null, historyAt: 0, site: null, busy: false, lastDone: -1 };
window.manwayJob = J;
const POLL_MS = 1000;
const HISTORY_EVERY_S = 15;
const ACTIVE = new Set(["running", "holding", "stopped", "interrupted"]);
const MARK = { pending: "·", running: "▶", done: "✓", stopped: "■", failed: "✗" };
const LEVEL = { running: "lv-active", stopped: "lv-attention", failed: "lv-alarm" };

function headers(idem) {
  const S = window.manway || {};
  const h = { "Content-Type": "application/json", "X-Manway-Client": "page" };
  if (S.token) h.Authorization = "Bearer " + S.token;
  if (S.station) h["X-Manway-Station"] = S.station;
  if (idem) h["Idempotency-Key"] = `job-${Date.now()}-${Math.random().toString(36).slice(2, 8)}`;
  return h;
}
async function call(method, path, body, idem = false) {
  try {
    const r = await fetch(path, { method, headers: headers(idem), body: body === undefined ? undefined : JSON.stringify(body) });
    let data = null;
    try { data = await r.json(); } catch (e) { data = null; }
    return { ok: r.ok, status: r.status, data, why: r.ok ? null : F.refusal(data, r.status) };
  } catch (e) {
    return { ok: false, status: 0, data: null, why: "no answer: the link to the console is down" };
  }
}
function why(text, bad = false) { $("why-job").textContent = text || ""; $("why-job").classList.toggle("bad", !!bad); }
const secs = (s) => (s === null || s === undefined ? "–" : s < 100 ? `${s.toFixed(1)} s` : `${Math.round(s)} s`);
const now = () => Date.now() / 1000 + ((window.manway && window.manway.clockOffset) || 0);

// --- the start control: kind and man-ways from the site --------------------------------------------
function renderSite() {
  const box = $("job-manways");
  if (!J.site || box.dataset.site === J.site.name) return;
  box.dataset.site = J.site.name;
  box.replaceChildren();
  for (const m of J.site.manways) {
    const label = document.createElement("label");
    const input = document.createElement("input");
    input.type = "checkbox"; input.value = m; input.checked = m === J.site.manway;
    input.addEventListener("change", renderButtons);
    label.append(input, document.createTextNode(` ${m}${m === J.site.manway ? " (the job's)" : ""}`));
    box.append(label);
  }
}
function chosen() { return [...$("job-manways").querySelectorAll("input:checked")].map((i) => i.value); }

function renderButtons() {
  const j = J.job, active = j && ACTIVE.has(j.state);
  const kind = $("job-kind").value;
  $("job-start").textContent = `Start ${kind} job`;
  $("job-start").disabled = J.busy || !!active || chosen().length === 0;
  $("job-resume").disabled = J.busy || !j || !j.resume;
  $("job-cancel").disabled = J.busy || !active;
  $("job-resume").title = j && !j.resume && j.resume_why_not ? j.resume_why_not : "go on from the step where the job stopped";
}

// --- the step list -------------------------------------------------------------------------------
function historyOf(action) {
  const h = J.history && J.history[action];
  return h && h.n > 0 ? h : null;
}
function stepTime(rec) {
  if (rec.started_s === null || rec.started_s === undefined) return null;
  const end = rec.state === "running" ? now() : rec.ended_s;
  return end === null || end === undefined ? null : Math.max(0, end - rec.started_s);
}

function holdsText() {
  const t = window.manway && window.manway.task;
  const h = t && t.holds;
  if (!h) return "holds: –";
  const on = [h.after_perceive && "after PERCEIVE", h.before_insert && "before each INSERT"].filter(Boolean);
  return on.length ? `holds: ${on.join(", ")}` : "holds: none (the job runs through)";
}

function renderSummary(j, steps) {
  const p = j.progress;
  const done = p ? p.steps.filter((r) => r.state === "done").length : 0;
  const n = p ? p.steps.length : 0;
  $("job-progress").max = Math.max(1, n);
  $("job-progress").value = done;
  $("job-count").textContent = n ? `${done} of ${n} steps done` : "";
  const state = $("job-state");
  state.className = "job-state " + ({ stopped: "lv-attention", interrupted: "lv-attention", holding: "lv-attention",
    running: "lv-active", done: "lv-normal", cancelled: "lv-normal" }[j.state] || "lv-normal");
  let text;
  if (j.state === "none") text = "No job yet.";
  else {
    const cur = j.current !== null && j.current !== undefined ? steps[j.current] : null;
    const at = cur ? ` at step ${cur.index + 1} (${cur.text})` : "";
    const where = { running: `running${at}`, holding: `waiting on a hold${at}: approve or refuse in the Hold panel above`,
      stopped: `stopped${at}`, interrupted: `interrupted${at}`, done: "done: every step finished",
      cancelled: "cancelled" }[j.state] || j.state;
    const kind = p ? `${p.procedure.kind} job on ${p.procedure.manways.join(", ")}` : "job";
    text = `Job ${j.job_id} (${kind}): ${where}`;
    if (j.reason && j.state !== "running") text += ` – ${j.reason}`;
    if (j.state === "stopped" || j.state === "interrupted") {
      text += j.resume ? ". Resume goes on from here." : j.resume_why_not ? `. Resume: ${j.resume_why_not}.` : "";
    }
  }
  state.textContent = text;
  $("job-holds").textContent = holdsText();
}

function renderSteps(j) {
  const ol = $("job-steps");
  const p = j.progress;
  if (!p) { ol.replaceChildren(); return; }
  const steps = p.procedure.steps;
  if (ol.children.length !== steps.length || ol.dataset.job !== String(j.job_id)) {
    ol.replaceChildren();
    ol.dataset.job = String(j.job_id);
    for (const s of steps) {
      const li = document.createElement("li");
      li.dataset.step = String(s.index);
      li.dataset.action = s.action;
      li.innerHTML = `<span class="mark" aria-hidden="true"></span><span class="what"></span><span class="time"></span>` +
        `<span class="where"></span><span class="hist"></span><progress class="bar" max="1" value="0"></progress>` +
        `<span class="reason"></span>`;
      const seg = s.segment === null || s.segment === undefined ? "at the man-way" : `segment ${s.segment + 1}`;
      li.querySelector(".what").textContent = `${s.index + 1}. ${s.action}`;
      li.querySelector(".where").textContent = `${s.manway} · ${seg}: ${s.text}`;
      li.querySelector(".bar").setAttribute("aria-label", `step ${s.index + 1} progress against the history`);
      ol.append(li);
    }
  }
  steps.forEach((s, i) => {
    const rec = p.steps[i], li = ol.children[i];
    const held = j.state === "holding" && j.current === i;
    const here = (j.state === "stopped" || j.state === "interrupted") && j.stopped_at === i;
    li.className = `${rec.state} ${held ? "held lv-attention" : LEVEL[rec.state] || "lv-normal"}${here ? " stop-here" : ""}`;
    li.dataset.state = held ? "holding" : rec.state;
    li.querySelector(".mark").textContent = held ? "‖" : MARK[rec.state] || "?";
    const t = stepTime(rec), h = historyOf(s.action);
    li.querySelector(".time").textContent = t === null ? "" : secs(t) + (rec.attempts > 1 ? ` (try ${rec.attempts})` : "");
    li.querySelector(".hist").textContent = h ? `history: median ${secs(h.median)} of ${h.n}` : "no history";
    const bar = li.querySelector(".bar");
    bar.value = rec.state === "done" ? 1 : t !== null && h ? Math.min(1, t / Math.max(h.median, 0.01)) : 0;
    bar.classList.toggle("hidden", (rec.state === "pending" && !held) || rec.state === "done");
    const reason = held ? "holding here for the operator's decision" : here ? `stopped here: ${rec.reason || j.reason}`
      : rec.reason;
    li.querySelector(".reason").textContent = reason || "";
    li.setAttribute("aria-current", j.current === i && ACTIVE.has(j.state) ? "step" : "false");
  });
  renderSummary(j, steps);
  const cur = j.current !== null && j.current !== undefined ? ol.children[j.current] : null;
  if (cur && ol.dataset.shown !== `${j.current}:${j.state}`) {  // the step at hand in sight in the list
    ol.dataset.shown = `${j.current}:${j.state}`;
    ol.scrollTop = Math.max(0, cur.offsetTop - ol.clientHeight / 3);  // #job-steps is positioned
  }
}

// --- the loop --------------------------------------------------------------------------------
async function loadHistory() {
  const r = await call("GET", "/api/metrics");
  if (r.ok) { J.history = r.data.phase_wall_s || {}; J.historyAt = Date.now() / 1000; }
}
async function poll() {
  const r = await call("GET", "/api/job");
  if (r.ok) {
    J.job = r.data;
    const done = r.data.progress ? r.data.progress.steps.filter((x) => x.state === "done").length : 0;
    if (J.history === null || done !== J.lastDone || Date.now() / 1000 - J.historyAt > HISTORY_EVERY_S) {
      J.lastDone = done;
      await loadHistory();
    }
    renderSteps(J.job);
    if (J.job.state === "none") renderSummary(J.job, []);
  }
  if (!J.site) {
    const h = await call("GET", "/api/health");
    if (h.ok && h.data.site) { J.site = h.data.site; renderSite(); }
  }
  renderButtons();
}

async function command(path, body, what) {
  J.busy = true; renderButtons();
  why(`${what}…`);
  const r = await call("POST", path, body, true);
  J.busy = false;
  if (r.ok) { J.job = r.data; why(""); renderSteps(J.job); } else why(`${what} refused (${r.status}): ${r.why}`, true);
  renderButtons();
}

function init() {
  $("job-kind").addEventListener("change", renderButtons);
  $("job-start").addEventListener("click", () =>
    command("/api/job/start", { kind: $("job-kind").value, manways: chosen() }, `Starting the ${$("job-kind").value} job`));
  $("job-resume").addEventListener("click", () => command("/api/job/resume", undefined, "Resuming the job"));
  $("job-cancel").addEventListener("click", () => command("/api/job/cancel", undefined, "Cancelling the job"));
  poll();
  setInterval(poll, POLL_MS);
}
init();
