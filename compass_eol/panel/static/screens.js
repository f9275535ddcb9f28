// compass-eol operator panel: each screen's rendering (the state comes from panel.js; every text from
// units, operators and recipes is set as textContent, never as HTML).
"use strict";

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

function renderSeat(s) {
  const c = s.control, mine = Panel.haveControl();
  document.body.classList.toggle("view", !mine);
  $("seat").dataset.mine = mine ? "1" : "";
  for (const el of document.querySelectorAll("#start-form input")) el.readOnly = !mine;
  text("seat-text", mine ? t("seat.mine") : c.held
    ? t(c.lapsed ? "seat.lapsed" : "seat.view", { operator: c.operator || "-", screen: c.screen,
                                                   since: localTime(c.since_utc) })
    : t("seat.free"));
  $("claim").hidden = mine || c.held;
  const busy = ["prompts", "armed", "running"].includes(s.state);       // a unit is placed or running
  $("takeover").hidden = mine || !c.held || busy;
  if (!mine && c.lapsed) $("takeover").hidden = false;    // its screen went silent: whatever the phase
  $("release").hidden = !mine || busy;
}

function selectFirst() {
  const multi = Panel.state && Panel.state.header.multi;
  const el = multi ? document.querySelector("#slot-inputs input.serial:not(:disabled)") : $("serial");
  if ($("operator-row").hidden === false && !$("operator").value) return $("operator").focus();
  if (el) { el.focus(); el.select(); }
}

function renderReady(s, entered) {
  const h = s.header;
  $("operator-row").hidden = !h.require_operator && !h.operator;
  $("serial-row").hidden = h.multi;
  $("slot-inputs").hidden = !h.multi;
  $("read-unit").hidden = !h.serial_from_unit || h.multi;
  text("start", t(h.multi ? "ready.arm_cycle" : "ready.arm"));
  if (entered) {
    readyAsked = false;
    $("operator").value = h.operator || "";
    if (h.multi) buildSlotInputs(s);
    else $("serial").value = s.queued[0] || "";
    if (Panel.haveControl()) selectFirst();
  }
  text("ready-msg", s.message);
  const on = Object.entries(s.unit_on_fixture || {}).map(([k, v]) => h.multi ? k + ": " + v : v).join(" · ");
  text("sim-hint", on ? t("ready.sim_hint", { serials: on }) : "");
}

function buildSlotInputs(s) {
  const box = $("slot-inputs");
  box.replaceChildren();
  s.header.slots.forEach((slot, i) => {
    const tile = document.createElement("div");
    tile.className = "tile input";
    const lab = document.createElement("label");
    lab.textContent = t("slot.n", { n: slot }) + (slot === s.header.sync_slot ? " · " + t("slot.sync") : "");
    const inp = document.createElement("input");
    inp.className = "serial"; inp.dataset.slot = String(slot); inp.spellcheck = false;
    inp.value = s.queued[i] || "";
    const empty = document.createElement("label");
    empty.className = "empty";
    const box2 = document.createElement("input");
    box2.type = "checkbox"; box2.className = "empty-box"; box2.dataset.slot = String(slot);
    box2.addEventListener("change", () => { inp.disabled = box2.checked; });
    empty.append(box2, document.createTextNode(" " + t("slot.empty")));
    tile.append(lab, inp, empty);
    box.append(tile);
  });
}

function slotUnits() {
  const units = {};
  let undecided = null;
  for (const inp of document.querySelectorAll("#slot-inputs input.serial")) {
    if (inp.disabled) continue;                               // marked empty
    if (inp.value.trim()) units[inp.dataset.slot] = inp.value.trim();
    else if (inp.dataset.fromUnit === "1") units[inp.dataset.slot] = null;
    else if (undecided === null) undecided = inp;
  }
  return { units, undecided };
}

function renderPrompts(s) {
  const p = s.prompts[s.step];
  if (!p) return;
  if (s.step !== shownStep || shownState !== "prompts") text("prompt-msg", "");
  text("prompt-count", t("prompt.step", { n: s.step + 1, of: s.prompts.length }));
  text("prompt-text", (p.texts && p.texts[lang]) || p.text);
  text("prompt-serial", unitNames(s));
  const img = $("prompt-picture");
  img.hidden = !p.picture;
  if (p.picture && img.getAttribute("src") !== p.picture) img.src = p.picture;
}

function renderArmed(s, entered) {
  if (entered) text("armed-msg", "");
  text("armed-serial", unitNames(s));
}

function unitNames(s) {
  return (s.units || []).filter((u) => u.verdict !== "REFUSED").map((u) =>   // a refused unit is not in the cycle (s.header.multi ? t("slot.n", { n: u.slot }) + ": " : "") +
    (u.serial || t("unit.from_unit"))).join(" · ");
}

function renderRunning(s) {
  const r = s.run || {};
  text("run-phase", phaseName(r.phase || "starting"));
  text("run-pose", r.pose ? t("run.pose", { n: r.pose, of: r.poses, name: tOr("pose." + r.pose_name, r.pose_name) }) : "");
  text("run-detail", r.step ? t(r.step.key, r.step) : r.detail);
  text("run-serial", unitNames(s));
  $("run-aborting").hidden = !r.aborting;
  renderTiles($("run-tiles"), s, false);
  $("run-tiles").hidden = !s.header.multi;
  renderProgress(r);
}

function renderProgress(p) {
  if (!p) return;
  $("bar-fill").style.width = (100 * (p.fraction || 0)).toFixed(1) + "%";
  $("bar-fill").dataset.fraction = String(p.fraction || 0);
  // past the estimate the bar holds at 99 % and says so, instead of counting below zero
  text("run-left", p.left_s != null && p.left_s < 1 && p.fraction >= 0.99 ? t("run.finishing")
    : t("run.left", { t: mmss(p.left_s) }));
  text("run-elapsed", t("run.elapsed", { t: mmss(p.elapsed_s) }));
}

function renderTiles(box, s, big) {
  box.replaceChildren();
  for (const u of s.units || []) {
    const tile = document.createElement("div");
    tile.className = "tile " + (u.verdict ? u.verdict.replace(" ", "-") : u.status);
    tile.dataset.slot = String(u.slot);
    tile.dataset.verdict = u.verdict || "";
    const head = document.createElement("div"); head.className = "tile-slot";
    head.textContent = t("slot.n", { n: u.slot });
    const v = document.createElement("div"); v.className = "tile-verdict";
    v.textContent = u.verdict || t("status." + u.status) + (u.phase ? " · " + phaseName(u.phase) : "");
    const serial = document.createElement("div"); serial.className = "tile-serial mono";
    serial.textContent = u.serial || t("unit.from_unit");
    tile.append(head, v, serial);
    const rms = !big && Panel.live.slots && Panel.live.slots[String(u.slot)];
    if (rms && u.status === "in") {
      const r = document.createElement("div"); r.className = "tile-rms";
      r.textContent = ["static", "dynamic"].filter((k) => rms[k] && rms[k].rms_deg != null)
        .map((k) => t(RMS_LINE[k], { v: rms[k].rms_deg.toFixed(2) })).join(" · ");
      tile.append(r);
    }
    if (big && u.reason) {
      const why = document.createElement("div"); why.className = "tile-reason";
      why.textContent = (u.phase ? phaseName(u.phase) + ": " : "") + u.reason;
      why.dataset.record = "1";             // the record's own words (docs/panel.md, "Languages")
      tile.append(why);
    }
    if (big && u.report && u.report.startsWith("/runs/")) {
      const a = document.createElement("a");
      a.href = u.report; a.target = "_blank"; a.rel = "noopener"; a.textContent = t("done.report");
      tile.append(a);
    }
    box.append(tile);
  }
  if (!big || !s.header.multi) return;
  for (const slot of s.header.slots) {
    if ((s.units || []).some((u) => u.slot === slot)) continue;
    const tile = document.createElement("div");
    tile.className = "tile EMPTY"; tile.dataset.slot = String(slot); tile.dataset.verdict = "EMPTY";
    tile.append(Object.assign(document.createElement("div"), { className: "tile-slot", textContent: t("slot.n", { n: slot }) }),
      Object.assign(document.createElement("div"), { className: "tile-verdict", textContent: t("tile.empty") }));
    box.append(tile);
  }
  box.replaceChildren(...[...box.children].sort((a, b) => a.dataset.slot - b.dataset.slot));
}

function renderDone(s, entered) {
  const units = s.units || [];
  if (entered) text("done-msg", "");
  const one = !s.header.multi && units.length === 1 ? units[0] : null;
  $("banner").hidden = !one;
  $("done-tiles").hidden = !!one || !units.length;     // down before any cycle: no verdict to show
  $("done-reason").hidden = !units.length;
  if (one) {
    $("banner").className = "banner " + (one.verdict || "").replace(" ", "-");
    text("verdict", one.verdict);
    text("done-serial", one.serial || "");
    text("done-reason", one.phase ? phaseName(one.phase) + ": " + one.reason : (one.reason || ""));
  } else {
    renderTiles($("done-tiles"), s, true);
    const counts = {};
    for (const slot of s.header.slots) {
      const u = units.find((x) => x.slot === slot);
      const v = u ? u.verdict : "EMPTY";
      counts[v] = (counts[v] || 0) + 1;
    }
    const word = (v) => v === "EMPTY" ? t("tile.empty") : v;
    text("done-reason", t("done.cycle", { counts: Object.entries(counts).map(([v, n]) => n + " " + word(v)).join(" · ") }));
  }
  const warn = $("done-warnings");
  warn.replaceChildren();
  for (const u of units) {
    const who = s.header.multi ? t("slot.n", { n: u.slot }) + ": " : "";
    for (const p of (u.safe_state_problems || [])) warn.append(li(who + t("done.safe_state") + ": " + p));
    for (const p of (u.problems || [])) warn.append(li(who + p));
  }
  for (const n of (s.notes || [])) warn.append(li(n));      // e.g. an earlier run that was cut short
  renderMeasurements(one);
  const link = $("report-link");
  link.hidden = !(one && one.report && one.report.startsWith("/runs/"));
  if (!link.hidden) link.href = one.report;
  $("next").hidden = s.state === "down";
  renderDown(s);
  const verdicts = units.map((u) => u.verdict).join(",");
  if (entered && verdicts !== shownVerdicts) sound(units);
  shownVerdicts = verdicts;
}

function renderMeasurements(one) {
  const body = $("measurements").querySelector("tbody");
  body.replaceChildren();
  for (const m of (one ? one.measurements || [] : [])) {
    if (!m.outcome) continue;
    const tr = document.createElement("tr");
    const v = m.value == null ? "—" : Number(m.value).toFixed(3) + (m.units ? " " + m.units : "");
    const outcome = m.outcome === "NOT_MEASURED" ? t("done.not_measured") : m.outcome;
    for (const [txt, cls] of [[m.name, ""], [v, ""], [m.limit, ""], [outcome, m.outcome]]) {
      const td = document.createElement("td");
      td.textContent = txt == null ? "" : String(txt);
      if (cls) td.className = cls;
      tr.append(td);
    }
    body.append(tr);
  }
  $("measurements").hidden = !body.children.length;
}

function renderDown(s) {
  const d = s && s.down;
  $("down").hidden = !d;
  if (!d) { sessionStorage.removeItem(TECH); return; }     // ready again: the server ended the session
  $("down").className = "down" + (d.estop ? " estop" : "");
  text("down-title", t(d.say.title || (d.estop ? "down.title_estop" : "down.title")));
  // its parameters: device, what (an alarm's name: in the catalogue where it has one); serial, run, tilt
  text("down-say", t(d.say.key, { ...d.say, what: tOr("alarm." + d.say.what, d.say.what) }));
  $("down-checking").hidden = !d.checking;
  // the stage not level or a run cut short: only the held start of the controlling screen puts it right
  $("recover-box").hidden = !d.recover || !Panel.haveControl();
  text("recover-msg", d.checking && d.recover ? t("recover.busy") : ((d.recover && d.recover.problems) || []).join(" · "));
  const tech = !!sessionStorage.getItem(TECH);
  $("tech").hidden = !s.header.technician;
  $("tech-form").hidden = tech;
  $("tech-tools").hidden = !tech;
  if (!tech) return;
  text("tech-detail", d.detail);
  const list = (id, items) => $(id).replaceChildren(...items.map((x) => {
    const e = li(typeof x === "string" ? x : x.device + ": " + t(x.ok ? "tech.ok" : "tech.not_ready") + ": " + x.detail);
    e.dataset.record = "1";                 // a device's own line
    if (typeof x !== "string") e.className = x.ok ? "ok" : "bad";
    return e;
  }));
  list("tech-checks", d.checks || []);
  list("tech-actions", d.actions || []);
  $("tech-reset").hidden = d.estop;
}

function li(txt) { const e = document.createElement("li"); e.textContent = txt; return e; }

function renderShift(sh) {
  if (!sh || !sh.counts) return;
  for (const v of ["PASS", "FAIL", "ERROR", "ABORTED"]) text("n-" + v, sh.counts[v] || 0);
  text("yield", pct(sh.yield_pct));
  text("fpy", pct(sh.fpy_pct));
  text("units", t("shift.units", { n: sh.units || 0 }));
  text("shift-since", sh.started_utc ? t("shift.since", { t: localTime(sh.started_utc) }) : "");
  text("shift-error", sh.error || "");
  const ol = $("history");
  ol.replaceChildren();
  for (const h of (sh.history || [])) {
    const row = document.createElement("li");
    const tm = document.createElement("span"); tm.textContent = localTime(h.started_utc);
    const s = document.createElement("span"); s.textContent = h.serial || t("history.unidentified"); s.className = "mono";
    const v = document.createElement("span"); v.textContent = h.verdict; v.className = "v " + h.verdict;
    v.title = h.reason || "";
    const a = document.createElement(h.report ? "a" : "span");
    if (h.report && h.report.startsWith("/runs/")) {
      a.href = h.report; a.textContent = t("history.report"); a.target = "_blank"; a.rel = "noopener";
      a.tabIndex = -1;                  // Tab never wanders into the history during a run
    }
    row.append(tm, s, v, a);
    ol.append(row);
  }
}

function renderQueued(s) {
  const q = s.queued || [];
  const show = q.length && s.state !== "ready";
  $("queued").hidden = !show;
  if (show) text("queued", t("queued", { serials: q.join(", ") }));
}

function sound(units) {
  const s = Panel.state;
  if (!s || !s.header.sound || !Panel.haveControl() || !units.length) return;
  try {
    const ctx = new AudioContext();
    const good = units.every((u) => u.verdict === "PASS" || u.verdict === "GOLDEN-PASS");
    (good ? [0] : [0, 0.25, 0.5]).forEach((at) => {
      const o = ctx.createOscillator(), g = ctx.createGain();
      o.frequency.value = good ? 880 : 330;
      g.gain.value = 0.2;
      o.connect(g); g.connect(ctx.destination);
      o.start(ctx.currentTime + at); o.stop(ctx.currentTime + at + 0.18);
    });
  } catch (e) { /* no audio here: the banner says it */ }
}

