// compass-eol operator panel. Plain JavaScript, no libraries: the station pushes its state as
// server-sent events; every text from units, operators and recipes is set as textContent (never HTML).
"use strict";

const CSRF = document.querySelector('meta[name="csrf"]').content;
const $ = (id) => document.getElementById(id);
let state = null;             // the last snapshot
let live = { phase: "", points: [], rms: {} };
let shownState = "";          // focus moves only when the state changes, never while someone types
let events = null;

function text(id, value) { $(id).textContent = value == null ? "" : String(value); }

function mmss(s) {
  if (s == null || !isFinite(s)) return "-";
  s = Math.max(0, Math.round(s));
  return Math.floor(s / 60) + ":" + String(s % 60).padStart(2, "0");
}

function localTime(iso) {
  const d = new Date(iso);
  return isNaN(d) ? "" : d.toLocaleTimeString([], { hour: "2-digit", minute: "2-digit", hour12: false });
}

function pct(x) { return x == null ? "-" : x.toFixed(1) + " %"; }

async function post(path, body) {
  let r;
  try {
    r = await fetch(path, { method: "POST", credentials: "same-origin",
      headers: { "Content-Type": "application/json", "X-CSRF-Token": CSRF }, body: JSON.stringify(body || {}) });
  } catch (e) {
    return { ok: false, error: "the station did not answer (" + e.message + ")" };
  }
  let j = {};
  try { j = await r.json(); } catch (e) { j = { error: "HTTP " + r.status }; }
  return { ok: r.ok, status: r.status, error: j.error || "" };
}

// -- rendering ---------------------------------------------------------------------------
function renderHeader(h) {
  text("h-station", h.station);
  text("h-line", h.line);
  $("h-sim").hidden = !h.simulated;
  text("h-recipe", h.recipe.name);
  text("h-recipe-version", h.recipe.version);
  text("h-recipe-hash", h.recipe.sha256 ? h.recipe.sha256.slice(0, 12) : "");
  $("h-recipe-hash").title = h.recipe.sha256 || "";
  text("h-operator", h.operator || "-");
  text("h-software", h.software);
  $("h-mode").hidden = h.mode !== "engineering";
}

function renderReady(s, entered) {
  const needOp = s.header.require_operator;
  $("operator-row").hidden = !needOp && !s.header.operator;
  if (entered) {
    $("operator").value = s.header.operator || "";
    $("serial").value = "";
    const first = needOp && !$("operator").value ? $("operator") : $("serial");
    first.focus();
  }
  text("ready-msg", s.message);
  text("sim-hint", s.unit_on_fixture ? "simulated unit on the fixture: " + s.unit_on_fixture : "");
}

function renderPrompts(s, entered) {
  const p = s.prompts[s.step];
  if (!p) return;
  text("prompt-count", "Step " + (s.step + 1) + " of " + s.prompts.length);
  text("prompt-text", p.text);
  text("prompt-serial", s.serial || "(serial read from the unit)");
  const img = $("prompt-picture");
  img.hidden = !p.picture;
  if (p.picture && img.getAttribute("src") !== p.picture) img.src = p.picture;
  if (entered || document.activeElement !== $("confirm")) $("confirm").focus();
}

function renderRunning(s) {
  const r = s.run || {};
  text("run-phase", r.phase || "starting");
  text("run-pose", r.pose ? "pose " + r.pose + " of " + r.poses + " · " + r.pose_name : "");
  text("run-detail", r.detail);
  text("run-serial", s.serial || "serial from the unit");
  $("run-aborting").hidden = !r.aborting;
  renderProgress(r);
}

function renderProgress(p) {
  if (!p) return;
  $("bar-fill").style.width = (100 * (p.fraction || 0)).toFixed(1) + "%";
  $("bar-fill").dataset.fraction = String(p.fraction || 0);
  // past the estimate the bar holds at 99 % and says so, instead of counting below zero
  text("run-left", p.left_s != null && p.left_s < 1 && p.fraction >= 0.99 ? "finishing" : mmss(p.left_s) + " left");
  text("run-elapsed", mmss(p.elapsed_s));
}

function renderDone(s, entered) {
  const r = s.result || {};
  const banner = $("banner");
  banner.className = "banner " + (r.verdict || "");
  text("verdict", r.verdict);
  text("done-serial", r.serial || "");
  text("done-reason", r.phase ? r.phase + ": " + r.reason : (r.reason || ""));
  const warn = $("done-warnings");
  warn.replaceChildren();
  for (const p of (r.safe_state_problems || [])) warn.append(li("SAFE STATE: " + p));
  for (const p of (r.problems || [])) warn.append(li(p));
  for (const n of (s.notes || [])) warn.append(li(n));      // e.g. an earlier run that was cut short
  const body = $("measurements").querySelector("tbody");
  body.replaceChildren();
  for (const m of (r.measurements || [])) {
    if (!m.outcome) continue;
    const tr = document.createElement("tr");
    const v = m.value == null ? "missing" : Number(m.value).toFixed(3) + (m.units ? " " + m.units : "");
    for (const [t, cls] of [[m.name, ""], [v, ""], [m.limit, ""], [m.outcome, m.outcome]]) {
      const td = document.createElement("td");
      td.textContent = t == null ? "" : String(t);
      if (cls) td.className = cls;
      tr.append(td);
    }
    body.append(tr);
  }
  $("measurements").hidden = !body.children.length;
  const link = $("report-link");
  link.hidden = !(r.report && r.report.startsWith("/runs/"));
  if (!link.hidden) link.href = r.report;
  if (entered) $("next").focus();
}

function li(t) { const e = document.createElement("li"); e.textContent = t; return e; }

function renderShift(sh) {
  if (!sh || !sh.counts) return;
  for (const v of ["PASS", "FAIL", "ERROR", "ABORTED"]) text("n-" + v, sh.counts[v] || 0);
  text("yield", pct(sh.yield_pct));
  text("fpy", pct(sh.fpy_pct));
  text("units", (sh.units || 0) + ((sh.units || 0) === 1 ? " unit" : " units"));
  text("shift-since", sh.started_utc ? "since " + localTime(sh.started_utc) : "");
  text("shift-error", sh.error || "");
  const ol = $("history");
  ol.replaceChildren();
  for (const h of (sh.history || [])) {
    const row = document.createElement("li");
    const t = document.createElement("span"); t.textContent = localTime(h.started_utc);
    const s = document.createElement("span"); s.textContent = h.serial || "(unidentified)"; s.className = "mono";
    const v = document.createElement("span"); v.textContent = h.verdict; v.className = "v " + h.verdict;
    v.title = h.reason || "";
    const a = document.createElement(h.report ? "a" : "span");
    if (h.report && h.report.startsWith("/runs/")) {
      a.href = h.report; a.textContent = "report"; a.target = "_blank"; a.rel = "noopener";
    }
    row.append(t, s, v, a);
    ol.append(row);
  }
}

function render() {
  const s = state;
  if (!s) return;
  const entered = s.state !== shownState;
  shownState = s.state;
  document.body.dataset.state = s.state;
  renderHeader(s.header);
  const warn = $("warnings");
  warn.hidden = !(s.warnings && s.warnings.length);
  text("warnings", (s.warnings || []).join(" · "));
  for (const name of ["ready", "prompts", "running", "done"]) $("s-" + name).hidden = s.state !== name;
  $("abort").hidden = !(s.state === "running" || s.state === "prompts");
  $("reset-shift").disabled = s.state === "running";
  if (s.state === "ready") renderReady(s, entered);
  if (s.state === "prompts") renderPrompts(s, entered);
  if (s.state === "running") renderRunning(s);
  if (s.state === "done") renderDone(s, entered);
  renderShift(s.shift);
  drawPlot();
}

// -- the live heading-error plot --------------------------------------------------------
const SEG_COLOUR = { static: "#1565c0", dynamic: "#e65100", transition: "#b0b0b0" };

function drawPlot() {
  const c = $("plot");
  if (!c || $("s-running").hidden) return;
  const dpr = window.devicePixelRatio || 1;
  const w = c.clientWidth, h = c.clientHeight;
  if (c.width !== Math.round(w * dpr)) { c.width = Math.round(w * dpr); c.height = Math.round(h * dpr); }
  const g = c.getContext("2d");
  g.setTransform(dpr, 0, 0, dpr, 0, 0);
  g.clearRect(0, 0, w, h);
  const pts = live.points || [];
  const limits = (state && state.limits) || {};
  // the limits judge the calibrated output (verification); before write-back nothing is judged
  const judged = live.phase === "verification";
  const lines = judged ? [["static_heading_rmse", "static RMSE limit", SEG_COLOUR.static],
                          ["dynamic_heading_rmse", "dynamic RMSE limit", SEG_COLOUR.dynamic],
                          ["static_heading_max_error", "static max error limit", "#7b1fa2"]]
    .filter(([k]) => limits[k] != null) : [];
  let ymax = 3;
  for (const p of pts) ymax = Math.max(ymax, Math.abs(p[1]) * 1.1);
  ymax = Math.min(ymax, 180);
  const tmax = Math.max(10, pts.length ? pts[pts.length - 1][0] : 0);
  const L = 52, R = 10, T = 10, B = 26;
  const x = (t) => L + (w - L - R) * t / tmax;
  const y = (e) => T + (h - T - B) * (1 - (e + ymax) / (2 * ymax));
  g.font = "13px sans-serif"; g.fillStyle = "#444"; g.strokeStyle = "#ccc"; g.lineWidth = 1;
  for (const e of [-ymax, -ymax / 2, 0, ymax / 2, ymax]) {
    g.beginPath(); g.moveTo(L, y(e)); g.lineTo(w - R, y(e)); g.stroke();
    g.fillText(e.toFixed(ymax < 10 ? 1 : 0) + "°", 4, y(e) + 4);
  }
  g.fillText("fixture time (s) · " + tmax.toFixed(0), w - 170, h - 6);
  g.setLineDash([8, 5]); g.lineWidth = 2;
  lines.forEach(([k, label, col], i) => {
    const v = limits[k];
    if (v > ymax) return;
    g.strokeStyle = col; g.fillStyle = col;
    for (const s of [1, -1]) { g.beginPath(); g.moveTo(L, y(s * v)); g.lineTo(w - R, y(s * v)); g.stroke(); }
    g.fillText(label + " ±" + v + "°", L + 6 + i * (w - L - R) / 3, y(v) - 4);   // side by side, not stacked
  });
  g.setLineDash([]);
  for (const p of pts) {
    g.fillStyle = SEG_COLOUR[p[2]] || "#888";
    g.fillRect(x(p[0]) - 1.5, y(Math.max(-ymax, Math.min(ymax, p[1]))) - 1.5, 3, 3);
  }
  const phase = live.phase;
  text("plot-title", phase === "verification" ? "Heading error against the reference: verification, the calibrated "
    + "output, against the recipe's limits"
    : phase === "calibration" ? "Heading error against the reference: calibration, the unit's output before write-back "
    + "(not judged)"
    : "Heading error against the reference (shown while the poses run)");
  c.dataset.phase = phase || "";
  const rms = live.rms || {};
  const part = (k) => rms[k] && rms[k].rms_deg != null ? k + " RMS " + rms[k].rms_deg.toFixed(2) + "°" : "";
  text("plot-rms", [part("static"), part("dynamic")].filter(Boolean).join(" · ") +
    (pts.length ? "  (live estimate; the verdict is scored after alignment)" : ""));
  c.dataset.points = String(pts.length);
}

function onLive(d) {
  if (!state || state.state !== "running") return;
  if (d.phase !== live.phase) live = { phase: d.phase, points: [], rms: {} };
  live.points = live.points.concat(d.points || []).slice(-3000);
  if (d.rms) live.rms = d.rms;
  state.run = Object.assign(state.run || {}, d.progress || {});
  renderProgress(state.run);
  drawPlot();
}

// -- the event stream --------------------------------------------------------------------
function connect() {
  events = new EventSource("/api/events");
  events.addEventListener("open", () => { $("lost").hidden = true; setLink(true); });
  events.addEventListener("error", () => { $("lost").hidden = false; setLink(false); });
  events.addEventListener("state", (e) => {
    const s = JSON.parse(e.data);
    if (s.live) live = s.live;
    else if (state && s.state === "running" && state.state !== "running") live = { phase: "", points: [], rms: {} };
    state = s;
    render();
  });
  events.addEventListener("live", (e) => onLive(JSON.parse(e.data)));
  events.addEventListener("closed", () => {
    events.close();
    setLink(false);
    $("lost").hidden = false;
    $("lost").textContent = "The panel server stopped. Reload the page when it runs again.";
  });
}

function setLink(up) {
  const l = $("link");
  l.className = "link " + (up ? "up" : "down");
  l.textContent = up ? "connected" : "reconnecting";
}

// -- the operator's actions ---------------------------------------------------------------
async function start(serial) {
  const body = { serial: serial };
  if (!$("operator-row").hidden) body.operator = $("operator").value;
  $("start").disabled = true;
  const r = await post("/api/start", body);
  $("start").disabled = false;
  if (!r.ok) {
    text("ready-msg", r.error);
    $("serial").select();
    $("serial").focus();
  }
}

$("start-form").addEventListener("submit", (e) => { e.preventDefault(); start($("serial").value); });
$("read-unit").addEventListener("click", () => start(""));
$("confirm").addEventListener("click", () => post("/api/confirm", { step: state ? state.step : -1 }));
$("cancel").addEventListener("click", () => post("/api/cancel"));
$("abort").addEventListener("click", () => post("/api/abort"));
$("next").addEventListener("click", () => post("/api/next"));
$("reset-shift").addEventListener("click", () => {
  if (window.confirm("Start a new shift? The counters restart from now (the results stay in the store).")) {
    post("/api/shift/reset");
  }
});
window.addEventListener("resize", drawPlot);
connect();
