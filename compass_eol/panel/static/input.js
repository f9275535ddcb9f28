// compass-eol operator panel: what the keyboard (and a barcode scanner, which is one) may do.
// - A scan is keys ending in Enter: a serial, and only ever a serial. A burst ends at its Enter, whatever
//   comes next: a scan that arrives while the one before it is being checked is taken whole after it,
//   never split between the two. On the ready screen a scan fills the serial (or the next slot's) and arms
//   the start; anywhere else it is kept as the next unit's serial. It never confirms, starts motion, takes
//   the next unit or presses a button: Enter and Space never activate a button here.
// - Every act that matters is a hold: F2 (or the screen's hold button, with a pointer) held hold_s
//   seconds, begun once the screen has been up settle_s. It confirms a step, starts the armed units (the
//   only way into motion) and takes the next unit on the verdict screen. No scanner holds a key.
// - Escape aborts a running unit (cancels the steps or the armed start) from any focus; scanners do not send it.
"use strict";

const Keys = (() => {
  let buffer = "";          // keys of the burst in progress outside a text field (or while a scan is checked)
  let bufferAt = 0;
  let busy = false;         // a scan's serial is being checked: later bursts wait for its answer
  const waiting = [];       // whole scans that ended while busy, taken in order once it answered
  let holdStart = 0;        // when the F2 / pointer hold began (0: none)
  let holdOn = "";          // the screen it began on: a hold that outlives its screen counts for nothing
  let holdTimer = null;
  const BUFFER_IDLE_MS = 1500;     // stray keys older than this are forgotten

  // The screens that ask for a held act: the button that shows the hold, and what a whole hold does.
  const HOLDS = {
    prompts: { button: "confirm", done: (s, held) => Panel.confirm(s.step, held) },
    armed: { button: "start-hold", done: (s, held) => Panel.start(held) },
    done: { button: "next", done: (s, held) => Panel.next(held) },
    down: { button: "recover", done: (s, held) => { if (s.down && s.down.recover) Panel.recover(held); } },
  };

  function inTextField(el) {      // a visible input: a hidden one (the ready screen's, gone) takes no keys
    return el && el.tagName === "INPUT" && el.type !== "checkbox" && el.getClientRects().length > 0;
  }

  function screen(s) { return s ? s.state + ":" + s.step : ""; }

  function fresh() { return buffer !== "" && Date.now() - bufferAt < BUFFER_IDLE_MS; }

  function fill(h) { return document.querySelector("#" + h.button + " .hold-fill"); }

  function holdBegin() {
    const s = Panel.state, h = s && HOLDS[s.state];
    if (!h || holdStart || !Panel.haveControl()) return;
    if (Date.now() - Panel.shownAt < 1000 * s.header.settle_s) { Panel.flash("hold.wait"); return; }
    Panel.flash("");
    holdStart = performance.now();
    holdOn = screen(s);
    const need = 1000 * s.header.hold_s, f = fill(h);
    f.style.transition = "none"; f.style.width = "0";
    void f.offsetWidth;
    f.style.transition = "width " + need + "ms linear"; f.style.width = "100%";
    holdTimer = setTimeout(() => holdEnd(true), need + 50);     // never a hair short of the hold
  }

  function holdEnd(complete) {
    if (!holdStart) return;
    const held = (performance.now() - holdStart) / 1000;
    holdStart = 0;
    clearTimeout(holdTimer);
    for (const h of Object.values(HOLDS)) { const f = fill(h); f.style.transition = "none"; f.style.width = "0"; }
    const s = Panel.state, h = s && HOLDS[s.state];
    if (!h || screen(s) !== holdOn) return;
    if (complete) h.done(s, held);
    else Panel.flash("hold.longer");
  }

  function onScan(text) {
    const s = Panel.state;
    if (!s || !Panel.haveControl()) return;
    if (s.state === "ready") Panel.scanned(text);
    else Panel.queue(text);
  }

  // A scan's serial being checked (the arm request, until the page shows the state it made): bursts that
  // end meanwhile wait, whole, and are taken in order on the screen that follows.
  async function checking(work) {
    busy = true;
    try { await work; } finally { busy = false; }
    while (waiting.length && !busy) onScan(waiting.shift());
  }

  function keydown(e) {
    const s = Panel.state;
    if (e.key === "Escape") {
      e.preventDefault();
      if (s && ["running", "prompts", "armed"].includes(s.state)) Panel.abort();
      return;
    }
    if (e.key === "F2") {
      e.preventDefault();
      if (!e.repeat) holdBegin();
      return;
    }
    // a visible input takes the keys (the ready screen's serial, typed or scanned), unless a scan is
    // being checked or a burst began outside it: the next scan never lands in the input of the one before
    if (inTextField(e.target) && !busy && !fresh()) return;
    if (e.key === "Enter") {
      e.preventDefault();                     // never a button's click
      const text = fresh() ? buffer : "";
      buffer = "";
      if (busy) { if (text) waiting.push(text); }
      else if (text) onScan(text);
      else if (s && s.state === "done") Panel.flash("done.next");   // a lone Enter takes no unit: it says how
      return;
    }
    if (e.key.length === 1 && !e.ctrlKey && !e.altKey && !e.metaKey) {
      e.preventDefault();                     // a Space never clicks a button either
      if (!fresh()) buffer = "";
      buffer += e.key;
      bufferAt = Date.now();
    }
  }

  function keyup(e) {
    if (e.key === "F2") { e.preventDefault(); holdEnd(false); }
    if ((e.key === " " || e.key === "Enter") && !inTextField(e.target)) e.preventDefault();
  }

  function install() {
    document.addEventListener("keydown", keydown, true);
    document.addEventListener("keyup", keyup, true);
    for (const h of Object.values(HOLDS)) {
      const b = document.getElementById(h.button);
      b.addEventListener("pointerdown", (e) => { e.preventDefault(); holdBegin(); });
      for (const ev of ["pointerup", "pointerleave", "pointercancel"]) b.addEventListener(ev, () => holdEnd(false));
      b.addEventListener("click", (e) => e.preventDefault());      // a click is not a hold
    }
  }

  return { install, holdEnd, checking };
})();
