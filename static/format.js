// Manway console: how results, events and values read to an operator (units, sensible
// precision, sentences). Everything that knows a result's field names is here, so the
// page follows the API's result models by changing this file alone.
"use strict";

const DEG = 180 / Math.PI;

export function num(v, digits = 1) {
  if (v === null || v === undefined || Number.isNaN(Number(v))) return "–";
  const x = Number(v);
  const s = Math.abs(x) < 0.5 * 10 ** -digits ? (0).toFixed(digits) : x.toFixed(digits);
  return s.replace("-", "−");
}
export const m = (v, d = 3) => `${num(v, d)} m`;
export const mm = (v_m, d = 1) => (v_m === null || v_m === undefined ? "–" : `${num(v_m * 1000, d)} mm`);
export const deg = (v_deg, d = 1) => `${num(v_deg, d)}°`;
export const sec = (v, d = 1) => `${num(v, d)} s`;
export const ms = (v) => `${num(v, 0)} ms`;
export const pct = (v, d = 2) => (v === null || v === undefined ? "–" : `${num(v, d)} %`);

// A planar pose, as a list [x m, y m, yaw rad] or as {x_m, y_m, yaw_deg}: {x, y, yawDeg}.
export function planar(p) {
  if (!p) return null;
  if (Array.isArray(p)) return { x: p[0], y: p[1], yawDeg: p[2] * DEG };
  if ("x_m" in p) return { x: p.x_m, y: p.y_m, yawDeg: p.yaw_deg ?? (p.yaw_rad ?? 0) * DEG };
  return null;
}
export const poseText = (p) => (p ? `${m(p.x)}, ${m(p.y)}, ${deg(p.yawDeg)}` : "–");

export function clock(t) {
  if (!t) return "–";
  return new Date(t * 1000).toLocaleTimeString([], { hour12: false });
}

export const MIN_FITNESS = 0.7; // perception.estimator.MIN_FITNESS (the hold sends its own)

// --- summary cards: [label, value] lines per phase -----------------------------------
// which method carried the dam (PassageResult.method_used)
const METHOD_USED = {policy: "the policy alone", final_approach: "policy + IK final approach",
                     rrtconnect: "RRTConnect fallback"};

const CARDS = {
  PERCEIVE(r) {
    const p = planar(r.compartment ?? r.compartment_w);
    const fit = r.fitness;
    const ok = fit !== null && fit !== undefined && fit >= MIN_FITNESS;
    return [
      ["compartment", poseText(p)],
      ["fitness", `${num(fit, 2)} (${ok ? "ok" : "low"}, ≥ ${MIN_FITNESS})`],
      ["fit RMSE", mm(r.rmse_m)],
      ["method", `${r.method ?? "–"}, ${r.frames ?? "?"} frame(s)${r.fused_frames ? `, fused ${r.fused_frames}` : ""}`],
      ["estimate time", ms((r.timing_ms || {}).total)],
      ["vs the twin (truth)", `${mm(r.error_vs_twin_m)}, ${deg(r.yaw_error_vs_twin_deg, 2)}`],
      ...(r.resumed ? [["resumed", "after a stop"]] : []),
    ];
  },
  PLAN_BASE(r) {
    return [
      ["base pose b*", poseText(planar(r.p_star ?? r.p_star_w))],
      ["feasibility", `${num(r.feasibility, 2)} (robust ${num(r.robust_feasibility, 2)})`],
      ["search", r.cached ? "from the cache" : sec((r.stats || {}).seconds)],
    ];
  },
  NAVIGATE(r) {
    return [
      ["reached within", `${mm(r.translation_error_m)} / ${deg(r.yaw_error_deg, 2)}`],
      ["path", `${m(r.path_length_m ?? r.path_m, 2)} in ${sec(r.sim_s ?? r.sim_seconds)} (simulated)`],
      ["corrections", String(r.corrections ?? 0)],
      ["contacts", String(r.contacts ?? 0)],
    ];
  },
  PICK(r) {
    const segs = Object.values(r.segments || {});
    // the approach and the carry are verified with the margin (the descent and lift touch the dam)
    const clear = ["approach", "carry"].map((k) => ((r.segments || {})[k] || {}).min_clearance_m)
      .filter((v) => v !== undefined && v !== null);
    const off = r.dam_located_offset_m;  // (x, y, z) [m]
    return [
      ["dam", r.dam_state === "held" ? "held by the gripper" : r.dam_state ?? "–"],
      ["seal", `gap ${mm(r.seal_gap_m)}, tilt ${deg(r.seal_tilt_deg, 2)}`],
      ["dam found", off ? `${mm(Math.hypot(off[0], off[1]))} from where expected` : "–"],
      ["segments", `${segs.length}, ${sec(segs.reduce((a, s) => a + (s.duration_s || 0), 0))}`],
      ["min clearance", clear.length ? mm(Math.min(...clear), 0) : "–"],
      ...(r.resumed && r.resumed.legs ? [["resumed", `the rest of the lift and carry, ${sec(r.resumed.duration_s)}`]] : []),
    ];
  },
  INSERT(r) {
    const v = r.verification || {};
    return [
      ["planner", `${r.policy ?? "–"}${r.method_used ? ", " + (METHOD_USED[r.method_used] ?? r.method_used) : ""}`],
      ["min clearance", `${mm(v.min_clearance_m, 0)} (margin ${mm(v.margin_m, 0)})`],
      ["duration", sec(r.duration_s)],
      ["waypoint", r.passed_waypoint ? "passed" : "not passed"],
      ["attach error", `${mm(r.attach_error_m)} / ${deg(r.attach_error_deg, 2)}`],
      ...(r.localised ? [["base", `localised ${mm(Math.hypot(r.localised.offset_along_m, r.localised.offset_lateral_m))} / ` +
        `${deg(r.localised.offset_yaw_deg, 2)} off the policy's pose (envelope ${mm(r.envelope_m, 0)} / ${deg(r.envelope_deg, 1)})`]] : []),
      ...(r.replaced_base ? [["re-placed", `${r.replaced_base.tries.length} move(s), closed-loop`]] : []),
      ...(r.resumed && r.resumed.legs ? [["resumed", `the rest of the verified path, ${sec(r.resumed.duration_s)}`]] : []),
    ];
  },
  ATTACH(r) {
    return [
      ["locked", r.locked ? "yes, on the seat" : "no"],
      ["measured", `${mm(r.estimated_error_m)} / ${deg(r.estimated_error_deg, 2)} (seating tolerance ` +
        `${mm(r.tolerance_m, 0)} / ${deg(r.tolerance_deg, 0)})`],
      ...(r.correction ? [["corrected", `from ${mm(r.correction.before_m)} / ${deg(r.correction.before_deg, 2)}`]] : []),
      ["seat's lock", `${mm(r.position_error_m)} / ${deg(r.angle_error_deg, 2)}`],
    ];
  },
  RETRACT(r) {
    const rev = r.reversed || {};
    return [
      ["arm", "home"],
      ["way back", rev.points ? `${rev.points} points, ${sec(rev.duration_s)}, min clearance ${mm(rev.min_clearance_m, 0)}` : "a joint move home"],
    ];
  },
};

export function card(phase, r) {
  const lines = (CARDS[phase] || (() => []))(r);
  lines.push(["took", sec(r.wall_s)]);
  return lines;
}

// The raw result without its long arrays and matrices (behind the card's details toggle).
export function raw(r) {
  return JSON.stringify(r, (k, v) => {
    if (Array.isArray(v) && (v.length > 8 || Array.isArray(v[0]))) return `[${v.length} items]`;
    if (typeof v === "number" && !Number.isInteger(v)) return Number(v.toPrecision(4));
    return v;
  }, 1);
}

// --- timeline: an event as a sentence --------------------------------------------------
const STATE_WORDS = {
  IDLE: "idle", DONE: "the task is done", HOLD: "on hold for the operator", FAULT: "FAULT",
  ESTOP: "E-STOP", STOPPED: "stopped", RECOVERY: "recovering",
};
export function sentence(e) {
  switch (e.type) {
    case "state": {
      if (e.to === "ESTOP") return ["E-STOP: motion stopped" + (e.phase ? ` during ${e.phase}` : "") + ".", "bad"];
      if (e.to === "FAULT") return [`FAULT: ${e.reason || "no reason given"}.`, "bad"];
      if (e.to === "STOPPED") return [`Stopped: ${e.reason || ""}.`, "warn"];
      if (e.to === "HOLD") return [`On hold, ${e.reason || "waiting for the operator"}.`, "warn"];
      if (e.to === "RECOVERY") return [`Recovery started: ${e.reason || ""}.`, "warn"];
      if (e.to === "DONE") return ["The task is done.", "ok"];
      if (e.to === "IDLE") return [e.reason === "scene reset" ? "New scene; the console is idle." : "Reset: the console is idle.", ""];
      if (e.reason === "resume") return [`${e.to} resumed.`, ""];
      if (String(e.reason || "").startsWith("approved")) return [`${e.to}: the operator ${e.reason}.`, "ok"];
      return [`${e.to} started.`, ""];
    }
    case "result": return [`${e.phase} finished in ${sec(e.wall_s)}.`, "ok"];
    case "hold": return [`Waiting for the operator ${e.point}: ${e.summary}.`, "warn"];
    case "decision": return [`The operator ${e.decision === "approve" ? "approved" : "refused"} ${e.point}${e.reason ? ` (${e.reason})` : ""}.`, e.decision === "approve" ? "ok" : "warn"];
    case "recovery": return [`Recovery chosen: ${e.label}.`, "warn"];
    case "scene": return [`New scene${e.seed === null || e.seed === undefined ? " (nominal layout)" : ` from seed ${e.seed}`}.`, ""];
    case "event": {
      if (e.name === "sealed") return [`Suction seal made on the dam (gap ${mm(e.gap_m)}, tilt ${deg(e.tilt_deg, 2)}).`, ""];
      if (e.name === "attached") return [`Dam locked on the seat (${mm(e.position_error_m)} / ${deg(e.angle_error_deg, 2)}).`, "ok"];
      if (e.name === "dam_on_stand") return ["The dam lies on its stand again.", "ok"];
      if (e.name === "link_lost") return [`Operator link lost: ${e.reason}; motion halted.`, "bad"];
      return [`${e.name.replace(/_/g, " ")}.`, ""];
    }
    default: return [`${e.type}.`, ""];
  }
}
export const stateWord = (s) => STATE_WORDS[s] || s;

// A refusal from the API in words: ErrorOut {status, error, detail, errors}; a field's
// errors name the field (not where in the request it was).
export function refusal(body, status) {
  const fields = body && Array.isArray(body.errors) ? body.errors : (body && Array.isArray(body.detail) ? body.detail : null);
  if (fields && fields.length) {
    return fields.map((d) => `${(d.loc || []).filter((x) => !["body", "query", "path"].includes(x)).join(".") || "input"}: ${d.msg}`).join("; ");
  }
  if (body && typeof body.detail === "string") return body.detail;
  return status ? `HTTP ${status}` : "no answer";
}

// what a 409 adds: the task's state and who holds command, unless its words say so already
export function context(body) {
  if (!body || body.status !== 409) return "";
  const parts = [];
  if (body.task_state && !String(body.detail || "").includes(body.task_state)) parts.push(`task ${body.task_state}`);
  if (body.in_command && !String(body.detail || "").includes("holds command")) {
    parts.push(`${body.in_command.station} (${body.in_command.client}) holds command`);
  }
  return parts.length ? ` (now: ${parts.join("; ")})` : "";
}
