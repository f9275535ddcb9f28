// compass-eol operator panel. Plain JavaScript, no libraries: the station pushes its state as
// server-sent events; every text from units, operators and recipes is set as textContent (never HTML).
// The keyboard's rules are in input.js; the texts in the catalogues under /static/i18n/.
"use strict";

// the panel's CSRF value: the page's, then /api/session's after a reconnect (a restarted panel has a new one)
let CSRF = document.querySelector('meta[name="csrf"]').content;
const $ = (id) => document.getElementById(id);
const KEY = "compass-eol-control";      // this tab's control key (sessionStorage: this tab only)
const CLAIM = "compass-eol-claim";      // and the public name of its claim, which the state shows
const SCREEN = "compass-eol-screen";    // this tab's own id, its name in the control journal (this tab only)
const LABEL = "compass-eol-screen-label";   // what the operator called this device (localStorage: every tab)
const TECH = "compass-eol-technician";
let CAT = {};
let lang = "";
let shownState = "";                    // focus moves only when the state changes, never while someone types
let shownStep = -1;
let shownMine = false;                  // control gained (or lost) re-enters the screen: the focus goes there
let shownVerdicts = "";
let readyAsked = false;                 // an empty Enter asked once whether to read the serial from the unit

const Panel = {
  state: null,
  live: { phase: "", points: [], rms: {} },
  shownAt: 0,         // when the screen on show (a step, the start, the verdict) came up: its settle counts from it
  inflight: 0,        // control actions sent and not yet answered (a test waits for them before it reads the station)
  haveControl() {     // the state names this tab's claim (a snapshot older than the claim does not)
    const c = this.state && this.state.control;
    return !!(c && c.held && sessionStorage.getItem(KEY) && c.claim === sessionStorage.getItem(CLAIM));
  },
  flash(key, params) { say(key ? t(key, params) : ""); text("tech-msg", ""); },
  scanned(serial) { scanned(serial); },
  queue(serial) { act("/api/queue", { serial: serial }); },
  confirm(step, held) { act("/api/confirm", { step: step, held_s: held }); },
  start(held) { act("/api/start", { held_s: held }); },
  abort() { act(this.state && this.state.state !== "running" ? "/api/cancel" : "/api/abort"); },
  next(held) { act("/api/next", { held_s: held }); },
  recover(held) { act("/api/recover", { held_s: held }); },
};

// -- texts ---------------------------------------------------------------------------------
function t(key, params) {
  const one = params && params.n === 1 && CAT[key + "_one"];     // a language's singular, where it has one
  let s = one || CAT[key] || key;
  for (const [k, v] of Object.entries(params || {})) s = s.split("{" + k + "}").join(CAT[v] || String(v));
  return s;
}

// A word the catalogue may have (a phase, a pose, an alarm): its translation, or the word as the station says it.
function tOr(key, word) { return CAT[key] || word || ""; }

function phaseName(p) { return p ? tOr("phase." + p, p) : ""; }

async function setLanguage(l) {
  if (l === lang) return;
  try {
    const r = await fetch("/static/i18n/" + l + ".json", { credentials: "same-origin" });
    if (!r.ok) return;
    CAT = await r.json();
  } catch (e) { return; }
  lang = l;
  document.documentElement.lang = l;
  $("lang").value = l;
  for (const el of document.querySelectorAll("[data-i18n]")) el.textContent = t(el.dataset.i18n);
  shownState = "";                      // re-render everything in the new language
  setLink(!$("link").classList.contains("down"));
  render();
}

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

// -- requests --------------------------------------------------------------------------------
async function post(path, body, extra, again) {
  let r;
  try {
    r = await fetch(path, { method: "POST", credentials: "same-origin",
      headers: Object.assign({ "Content-Type": "application/json", "X-CSRF-Token": CSRF }, extra || {}),
      body: JSON.stringify(body || {}) });
  } catch (e) {
    return { ok: false, error: t("msg.no_answer") };
  }
  let j = {};
  try { j = await r.json(); } catch (e) { j = { error: "HTTP " + r.status }; }
  // refused before it was looked at, for a stale CSRF value (the panel restarted): once more with the new one
  if (r.status === 403 && j.session && !again && await fetchSession() === 200) return post(path, body, extra, true);
  return Object.assign({ ok: r.ok, status: r.status, error: j.error || "" }, j);
}

async function fetchSession() {       // its HTTP status (200: CSRF is the panel's now), 0 without an answer
  try {
    const r = await fetch("/api/session", { credentials: "same-origin", cache: "no-store" });
    if (r.ok) CSRF = (await r.json()).csrf;
    return r.status;
  } catch (e) { return 0; }
}

async function act(path, body) {
  Panel.inflight += 1;
  let r;
  try { r = await post(path, body, { "X-Control-Key": sessionStorage.getItem(KEY) || "" }); }
  finally { Panel.inflight -= 1; }
  if (r.status === 403) sessionStorage.removeItem(KEY);       // this screen no longer holds control
  if (!r.ok) showError(refusal(r));
  return r;
}

async function techAct(path, body) {
  const r = await post(path, body, { "X-Technician-Key": sessionStorage.getItem(TECH) || "" });
  if (r.status === 403) sessionStorage.removeItem(TECH);
  text("tech-msg", r.ok ? "" : r.error);
  renderDown(Panel.state);
  return r;
}

// Each screen's message line: what the operator is told lands on the screen they are looking at.
const MESSAGE = { ready: "ready-msg", prompts: "prompt-msg", armed: "armed-msg", done: "done-msg", down: "done-msg" };

function say(msg) {
  const s = Panel.state, id = s && MESSAGE[s.state];
  if (id) { text(id, msg); return; }
  text("queued", msg);                  // the running screen: the bar under the header
  $("queued").hidden = !msg;
}

// A refusal in the page's language where the panel gave its catalogue key (a malformed serial), else as said.
function refusal(r) {
  if (!r.say || !r.say.key) return r.error;
  return (r.say.slot ? t("slot.n", { n: r.say.slot }) + ": " : "") + t(r.say.key, r.say);
}

function showError(msg) {
  say(msg);
  if (Panel.state && Panel.state.state === "ready") selectFirst();
}

function render() {
  const s = Panel.state;
  if (!s || !lang) return;
  const mine = Panel.haveControl();
  const entered = s.state !== shownState || mine !== shownMine;
  if (s.state !== shownState || s.step !== shownStep) Panel.shownAt = Date.now();
  shownMine = mine;
  document.body.dataset.state = s.state;
  renderHeader(s.header);
  renderSeat(s);
  const warn = $("warnings");
  warn.hidden = !(s.warnings && s.warnings.length);
  text("warnings", (s.warnings || []).join(" · "));
  const section = s.state === "down" ? "done" : s.state;
  for (const name of ["ready", "prompts", "armed", "running", "done"]) $("s-" + name).hidden = section !== name;
  $("abort").hidden = !["running", "prompts", "armed"].includes(s.state);
  $("reset-shift").disabled = s.state === "running";
  if (s.state === "ready") renderReady(s, entered);
  if (s.state === "prompts") renderPrompts(s);
  if (s.state === "armed") renderArmed(s, entered);
  if (s.state === "running") renderRunning(s);
  if (section === "done") renderDone(s, entered);
  renderQueued(s);
  renderShift(s.shift);
  shownState = s.state;
  shownStep = s.step;
  drawPlot(Panel, s);
}

// -- the event stream --------------------------------------------------------------------------
// The page reconnects by itself, with backoff, for as long as it is open: after a lost link, and after the
// panel stopped or crashed and runs again. Each attempt fetches /api/session first (a restarted panel has a
// new CSRF value), then the stream, whose first event is the whole state.
let events = null;
let retries = 0;                        // attempts since the stream last delivered a state
let pending = 0;                        // the next attempt's timer
let stopped = false;                    // the panel said it stopped ("closed"): the banner says so until back

function connect() {
  events = new EventSource("/api/events");
  events.addEventListener("error", () => lost());
  events.addEventListener("state", (e) => {
    retries = 0;
    stopped = false;
    $("lost").hidden = true;
    setLink(true);
    const s = JSON.parse(e.data);
    if (s.live) Panel.live = s.live;
    else if (Panel.state && s.state === "running" && Panel.state.state !== "running") {
      Panel.live = { phase: "", points: [], rms: {} };
    }
    Panel.state = s;
    if (!lang) setLanguage(localStorage.getItem("compass-eol-lang") || s.header.language || "en");
    render();
  });
  events.addEventListener("live", (e) => onLive(JSON.parse(e.data)));
  events.addEventListener("closed", () => { stopped = true; lost(); });
}

function lost() {
  if (events) events.close();           // the page's own retries, not the browser's (which give up on some errors)
  events = null;
  if (pending) return;
  setLink(false);
  $("lost").hidden = false;
  text("lost", t(stopped ? "link.stopped" : "link.lost"));
  pending = setTimeout(reconnect, Math.min(5000, 250 * 2 ** retries++));
}

async function reconnect() {
  pending = 0;
  const was = CSRF;
  const got = await fetchSession();
  if (got !== 200) {
    lost();
    if (got === 401) text("lost", t("link.token"));     // a panel with a new token: this page's cookie is stale
    return;
  }
  if (CSRF !== was && sessionStorage.getItem(KEY)) {     // a new panel process: this tab's key died with the old
    lostControl(t("seat.restarted"));
  }
  connect();
}

// -- control: this tab's claim, its lease, its name ----------------------------------------------
// The tab that holds control renews its lease a few times a lease; a tab that goes (closed, its device off)
// stops renewing, and once the lease is over another screen may take over. A renewal refused means this
// tab holds control no more (taken over, or the panel restarted): it says so and is a view again.
async function renewLease() {
  const lease = (Panel.state && Panel.state.header.control_lease_s) || 15;
  if (sessionStorage.getItem(KEY) && events && events.readyState === EventSource.OPEN) {
    const r = await post("/api/control/renew", {}, { "X-Control-Key": sessionStorage.getItem(KEY) || "" });
    if (r.status === 403) lostControl(t("seat.lost", { why: r.error }));
  }
  setTimeout(renewLease, lease * 1000 / 3);
}

function lostControl(why) {
  sessionStorage.removeItem(KEY);
  sessionStorage.removeItem(CLAIM);
  text("seat-note", why);
  $("seat-note").hidden = false;
  render();
}

function screenName() {               // "bench-3f2a": this tab's own, or "<label>-3f2a" on a labelled device
  let id = sessionStorage.getItem(SCREEN);
  if (!id) {
    id = Array.from(crypto.getRandomValues(new Uint8Array(2)), (b) => b.toString(16).padStart(2, "0")).join("");
    sessionStorage.setItem(SCREEN, id);
  }
  return ((localStorage.getItem(LABEL) || "").trim() || "bench") + "-" + id;
}

function onLive(d) {
  const s = Panel.state;
  if (!s || s.state !== "running") return;
  if (d.phase !== Panel.live.phase) Panel.live = { phase: d.phase, points: [], rms: {} };
  Panel.live.points = Panel.live.points.concat(d.points || []).slice(-3000);
  if (d.rms) Panel.live.rms = d.rms;
  if (d.slots && s.header.multi) { Panel.live.slots = d.slots; renderTiles($("run-tiles"), s, false); }
  s.run = Object.assign(s.run || {}, d.progress || {});
  renderProgress(s.run);
  drawPlot(Panel, s);
}

function setLink(up) {
  const l = $("link");
  l.className = "link " + (up ? "up" : "down");
  l.textContent = t(up ? "link.up" : "link.reconnecting");
}

// -- the operator's actions ---------------------------------------------------------------------
// A scan's serials checked and admitted: the steps, then armed; nothing moves before the start act.
async function start(units) {
  const body = { units: units };
  if (!$("operator-row").hidden) body.operator = $("operator").value;
  $("start").disabled = true;
  await Keys.checking(arm(body));
  $("start").disabled = false;
}

async function arm(body) {
  const r = await act("/api/arm", body);
  if (r.ok) await caughtUp(r.version);
}

function caughtUp(version) {     // the page shows the state an answer made (the stream may lag the answer)
  const until = Date.now() + 5000;
  return new Promise((resolve) => {
    (function check() {
      if (!Panel.state || Panel.state.version >= version || Date.now() > until) resolve();
      else setTimeout(check, 20);
    })();
  });
}

function scanned(serial) {
  const s = Panel.state;
  if (s.header.multi) {
    const { undecided } = slotUnits();
    if (undecided) { undecided.value = serial; afterSlotEnter(undecided); }
    else Panel.queue(serial);
    return;
  }
  $("serial").value = serial;
  start({ [s.header.slots[0]]: serial });
}

function afterSlotEnter(inp) {
  const { units, undecided } = slotUnits();
  if (undecided) { undecided.focus(); return; }
  if (Object.keys(units).length) start(units);
}

function emptyEnter(inp) {
  const s = Panel.state;
  if (!s.header.serial_from_unit) { Panel.flash("ready.scan_first"); return; }
  if (!readyAsked) { readyAsked = true; Panel.flash("ready.ask_unit"); return; }
  readyAsked = false;
  if (s.header.multi) { inp.dataset.fromUnit = "1"; inp.placeholder = t("unit.from_unit"); afterSlotEnter(inp); }
  else start({ [s.header.slots[0]]: null });
}

$("start-form").addEventListener("submit", (e) => {
  e.preventDefault();
  const s = Panel.state;
  if (!s || !Panel.haveControl()) return;
  const el = document.activeElement;
  if (s.header.multi) {
    if (el && el.classList.contains("serial") && !el.value.trim()) return emptyEnter(el);
    if (el && el.classList.contains("serial")) return afterSlotEnter(el);
    const { units } = slotUnits();
    return Object.keys(units).length ? start(units) : Panel.flash("ready.scan_first");
  }
  const serial = $("serial").value.trim();
  if (!serial) return emptyEnter($("serial"));
  start({ [s.header.slots[0]]: serial });
});
$("read-unit").addEventListener("click", () => { readyAsked = true; emptyEnter($("serial")); });
$("cancel").addEventListener("click", () => act("/api/cancel"));
$("armed-cancel").addEventListener("click", () => act("/api/cancel"));
$("abort").addEventListener("click", () => Panel.abort());
$("reset-shift").addEventListener("click", () => {
  if (window.confirm(t("shift.confirm_reset"))) act("/api/shift/reset");
});
$("claim").addEventListener("click", () => openClaim(false));
$("takeover").addEventListener("click", () => openClaim(true));
$("release").addEventListener("click", async () => {
  const r = await act("/api/control/release");
  if (r.ok) sessionStorage.removeItem(KEY);
  render();
});
let takeover = false;
function openClaim(take) {
  takeover = take;
  $("claim-form").hidden = false;
  // a takeover names who takes over (it is recorded): never the operator whose screen it was
  $("claim-operator").value = take ? "" : (Panel.state && Panel.state.header.operator) || "";
  $("claim-label").value = localStorage.getItem(LABEL) || "";
  $("claim-operator").focus();
}
$("claim-cancel").addEventListener("click", () => { $("claim-form").hidden = true; });
$("claim-form").addEventListener("submit", async (e) => {
  e.preventDefault();
  localStorage.setItem(LABEL, $("claim-label").value.trim().replace(/[^\w.-]+/g, "-").slice(0, 24));
  const r = await post("/api/control/claim", { operator: $("claim-operator").value, screen: screenName(),
                                               takeover: takeover });
  text("seat-note", r.ok ? "" : r.error);
  $("seat-note").hidden = r.ok;
  if (!r.ok) return;
  sessionStorage.setItem(KEY, r.key);
  sessionStorage.setItem(CLAIM, r.claim);
  $("claim-form").hidden = true;
  shownState = "";
  render();
});
$("tech-form").addEventListener("submit", async (e) => {
  e.preventDefault();
  const r = await post("/api/technician/sign-in", { pin: $("tech-pin").value });
  $("tech-pin").value = "";
  if (r.ok) sessionStorage.setItem(TECH, r.key);
  text("tech-msg", r.ok ? "" : signInRefused(r));
  renderDown(Panel.state);
});
// a wrong PIN, a sign-in too soon after one, a lockout: each says when to try again (the server counts)
function signInRefused(r) {
  if (r.retry_after_s == null) return r.error;
  const key = { 429: "tech.wait", 423: "tech.locked" }[r.status] || "tech.wrong_pin";
  return t(key, { s: Math.ceil(r.retry_after_s) });
}
$("tech-sign-out").addEventListener("click", async () => {
  await techAct("/api/technician/sign-out");
  sessionStorage.removeItem(TECH);
  renderDown(Panel.state);
});
$("tech-reset").addEventListener("click", () => techAct("/api/technician/reset-alarms"));
$("tech-check").addEventListener("click", () => techAct("/api/technician/check"));
$("lang").addEventListener("change", () => {
  localStorage.setItem("compass-eol-lang", $("lang").value);
  setLanguage($("lang").value);
});
window.addEventListener("resize", () => drawPlot(Panel, Panel.state));
Keys.install();
connect();
renewLease();
