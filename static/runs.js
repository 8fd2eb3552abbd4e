// The past runs view: filter and open past runs, replay one in the 3D view (a timeline with
// its events, play/pause and a slider; the replayed robot is drawn violet and labelled REPLAY
// there, and the view carries a REPLAY badge), and its report (shown, printed, or as PDF).
// It reads the same REST API as scripts do, with the page's token and station.
import * as F from "/static/format.js";

const $ = (id) => document.getElementById(id);
const R = { runs: [], open: null, timeline: null, sample: 0, playing: false, inFlight: false, want: null, timer: null, live: true };
window.manwayRuns = R;
const PLAY_SPEED = 4; // replay seconds per wall second
const TICK_MS = 150;

function headers() {
  const S = window.manway || {};
  const h = { "Content-Type": "application/json", "X-Manway-Client": "page" };
  if (S.token) h.Authorization = "Bearer " + S.token;
  if (S.station) h["X-Manway-Station"] = S.station;
  return h;
}
async function call(method, path, body, as = "json") {
  try {
    const r = await fetch(path, { method, headers: headers(), body: body === undefined ? undefined : JSON.stringify(body) });
    if (!r.ok) {
      let data = null;
      try { data = await r.json(); } catch (e) { data = null; }
      return { ok: false, status: r.status, why: F.refusal(data, r.status) };
    }
    return { ok: true, status: r.status, data: as === "json" ? await r.json() : as === "text" ? await r.text() : await r.blob() };
  } catch (e) {
    return { ok: false, status: 0, why: "no answer: the link to the console is down" };
  }
}
function why(text, bad = false) { $("why-runs").textContent = text || ""; $("why-runs").classList.toggle("bad", !!bad); }
const utc = (t) => new Date(t * 1000).toISOString().slice(0, 19).replace("T", " ");
const LEVEL = { FAULT: "lv-alarm", ESTOP: "lv-alarm", INTERRUPTED: "lv-attention" };

// --- the view switch ----------------------------------------------------------------------------
function show(view) {
  const runs = view === "runs";
  document.body.classList.toggle("view-runs", runs);
  $("view-live").setAttribute("aria-pressed", String(!runs));
  $("view-runs").setAttribute("aria-pressed", String(runs));
  $("h-view").firstChild.textContent = runs ? "3D view (live, and the replay) " : "Live twin ";
  if (runs) loadRuns();
}

// --- the list ---------------------------------------------------------------------------------
function dayStart(v) { return v ? Date.parse(v + "T00:00:00Z") / 1000 : null; }
async function loadRuns() {
  const q = new URLSearchParams();
  const f = { outcome: $("f-outcome").value, site: $("f-site").value, station: $("f-station").value };
  for (const [k, v] of Object.entries(f)) if (v) q.set(k, v);
  const since = dayStart($("f-since").value), until = dayStart($("f-until").value);
  if (since !== null) q.set("since", String(since));
  if (until !== null) q.set("until", String(until + 86400 - 0.001));
  const [all, r] = await Promise.all([call("GET", "/api/runs"), call("GET", "/api/runs?" + q.toString())]);
  if (!r.ok) { $("runs-count").textContent = `The runs could not be read: ${r.why}`; return; }
  if (all.ok) { fillChoices("f-site", all.data.map((x) => x.site)); fillChoices("f-station", all.data.map((x) => x.station)); }
  R.runs = r.data.slice().reverse(); // newest first
  const body = $("runs").querySelector("tbody");
  body.replaceChildren();
  for (const run of R.runs) {
    const tr = document.createElement("tr");
    tr.dataset.run = run.run_id;
    if (R.open === run.run_id) tr.className = "open";
    const open = document.createElement("button");
    open.textContent = `Open run ${run.run_id}`;
    open.addEventListener("click", () => openRun(run.run_id));
    const cells = [utc(run.started), F.sec(run.ended - run.started, 0), run.last_state || "–",
      run.site ? `${run.site}${run.manway ? " (" + run.manway + ")" : ""}` : "–",
      run.station ? `${run.station} (${run.client})` : "–"];
    const first = document.createElement("td");
    first.append(open);
    tr.append(first);
    cells.forEach((c, i) => {
      const td = document.createElement("td");
      td.textContent = c;
      if (i === 2 && LEVEL[c]) td.className = LEVEL[c];
      tr.append(td);
    });
    body.append(tr);
  }
  const n = R.runs.length;
  $("runs-count").textContent = n ? `${n} run${n === 1 ? "" : "s"} (newest first).` : "No run matches these filters.";
}
function fillChoices(id, values) {
  const sel = $(id), keep = sel.value;
  const have = new Set([...sel.options].map((o) => o.value));
  for (const v of [...new Set(values.filter(Boolean))].sort()) {
    if (have.has(v)) continue;
    const o = document.createElement("option");
    o.value = o.textContent = v;
    sel.append(o);
  }
  sel.value = keep;
}

// --- one run: the timeline and the replay -----------------------------------------------------
async function openRun(id) {
  stopPlaying();
  why("Opening…");
  const [tl, runs] = await Promise.all([call("GET", `/api/runs/${id}/timeline`), call("GET", "/api/runs")]);
  if (!tl.ok) { why(`Run ${id} could not be opened: ${tl.why}`, true); return; }
  R.open = id;
  R.timeline = tl.data;
  const run = (runs.ok ? runs.data : R.runs).find((x) => x.run_id === id) || {};
  $("run-detail").classList.remove("hidden");
  $("run-title").textContent = `Run ${id}: ${run.last_state || "?"}`;
  $("run-outcome").textContent = `${run.reason ? run.reason + ". " : ""}Started ${run.started ? utc(run.started) + " UTC" : "?"}` +
    `${run.station ? " by " + run.station : ""}; ${tl.data.t_s.length} recorded samples.`;
  for (const tr of $("runs").querySelectorAll("tbody tr")) tr.classList.toggle("open", Number(tr.dataset.run) === id);
  const slider = $("replay-slider");
  const n = tl.data.t_s.length;
  slider.max = String(Math.max(0, n - 1));
  slider.value = "0";
  slider.disabled = n === 0;
  $("replay-play").disabled = n === 0;
  drawMarks();
  $("report-frame").classList.add("hidden");
  why(n ? "" : "This run recorded no trajectory (no phase moved the robot): nothing to replay; its report is below.");
  if (n) goTo(0);
}
function drawMarks() {
  const tl = R.timeline, marks = $("replay-marks"), list = $("replay-events");
  marks.replaceChildren();
  list.replaceChildren();
  const last = Math.max(1, tl.t_s.length - 1);
  for (const m of tl.marks) {
    const tick = document.createElement("span");
    tick.className = `k-${m.kind}`;
    tick.style.left = `${(100 * m.sample) / last}%`;
    tick.title = m.label;
    marks.append(tick);
    const li = document.createElement("li");
    const b = document.createElement("button");
    b.textContent = `${F.sec(m.t_s, 1)}: ${m.label}`;
    b.addEventListener("click", () => { stopPlaying(); goTo(m.sample); });
    li.append(b);
    list.append(li);
  }
}
function label(sample) {
  const tl = R.timeline;
  return `REPLAY run ${R.open} · ${F.sec(tl.t_s[sample], 1)} of ${F.sec(tl.t_s[tl.t_s.length - 1], 1)} · ${tl.phases[sample]}`;
}
function goTo(sample) {
  R.live = false;
  R.sample = sample;
  $("replay-slider").value = String(sample);
  $("replay-time").textContent = label(sample);
  R.want = sample;
  send();
}
async function send() {  // one request at a time; the latest wish wins
  if (R.inFlight || R.want === null || R.live) return;
  const sample = R.want;
  R.want = null;
  R.inFlight = true;
  const r = await call("POST", `/api/runs/${R.open}/replay`, { sample });
  R.inFlight = false;
  if (r.ok && !R.live) {
    R.shown = r.data;
    const badge = $("replay-badge");
    badge.textContent = `${label(sample)} · NOT LIVE (violet robot)`;
    badge.classList.remove("hidden");
  } else if (!r.ok) {
    why(`Replay refused: ${r.why}`, true);
    stopPlaying();
  }
  send();
}
function play() {
  const tl = R.timeline;
  if (!tl || !tl.t_s.length) return;
  if (R.sample >= tl.t_s.length - 1) R.sample = 0;
  R.playing = true;
  $("replay-play").textContent = "Pause";
  $("replay-play").setAttribute("aria-pressed", "true");
  let t = tl.t_s[R.sample];
  R.timer = setInterval(() => {
    t += (PLAY_SPEED * TICK_MS) / 1000;
    let i = R.sample;
    while (i + 1 < tl.t_s.length && tl.t_s[i + 1] <= t) i++;
    if (i !== R.sample) goTo(i);
    if (i >= tl.t_s.length - 1) stopPlaying();
  }, TICK_MS);
}
function stopPlaying() {
  if (R.timer) clearInterval(R.timer);
  R.timer = null;
  R.playing = false;
  $("replay-play").textContent = "Play";
  $("replay-play").setAttribute("aria-pressed", "false");
}
async function backToLive() {
  // The end must be the console's last word: no wish left, and the replay request in flight
  // answered first (posted after the end, it put the violet robot back in the view).
  stopPlaying();
  R.want = null;
  R.live = true;
  while (R.inFlight) await new Promise((done) => setTimeout(done, 20));
  const r = await call("POST", "/api/replay/end");
  if (r.ok) { $("replay-badge").classList.add("hidden"); R.shown = null; why("The 3D view shows the live robot alone."); }
  else why(`Refused: ${r.why}`, true);
}

// --- the report -------------------------------------------------------------------------------
async function showReport(thenPrint) {
  const r = await call("GET", `/api/runs/${R.open}/report`, undefined, "text");
  if (!r.ok) { why(`The report could not be read: ${r.why}`, true); return; }
  const frame = $("report-frame");
  frame.classList.remove("hidden");
  await new Promise((resolve) => { frame.onload = resolve; frame.srcdoc = r.data; });
  try { if (window.manwayOnKey) frame.contentWindow.addEventListener("keydown", window.manwayOnKey, true); } catch (e) { /* */ }
  why(`Run ${R.open}'s report is shown below${thenPrint ? "; the print dialog is open" : ""}.`);
  if (thenPrint) frame.contentWindow.print();
}
async function downloadPdf() {
  const r = await call("GET", `/api/runs/${R.open}/report.pdf`, undefined, "blob");
  if (!r.ok) { why(`The PDF could not be made: ${r.why}`, true); return; }
  const a = document.createElement("a");
  a.href = URL.createObjectURL(r.data);
  a.download = `manway-run-${R.open}.pdf`;
  document.body.append(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(a.href), 60000);
  why(`Run ${R.open}'s report saved as ${a.download}.`);
}

function wire() {
  $("view-live").addEventListener("click", () => show("live"));
  $("view-runs").addEventListener("click", () => show("runs"));
  for (const id of ["f-outcome", "f-since", "f-until", "f-site", "f-station"]) $(id).addEventListener("change", loadRuns);
  $("runs-filter").addEventListener("submit", (ev) => { ev.preventDefault(); loadRuns(); });
  $("replay-slider").addEventListener("input", (ev) => { stopPlaying(); goTo(Number(ev.target.value)); });
  $("replay-play").addEventListener("click", () => (R.playing ? stopPlaying() : play()));
  $("replay-live").addEventListener("click", backToLive);
  $("report-show").addEventListener("click", () => showReport(false));
  $("report-print").addEventListener("click", () => showReport(true));
  $("report-pdf").addEventListener("click", downloadPdf);
}
wire();
