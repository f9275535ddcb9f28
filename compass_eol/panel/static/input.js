// compass-eol operator panel: what the keyboard (and a barcode scanner, which is one) may do.
// - A scan is keys ending in Enter: a serial, and only ever a serial. On the ready screen it fills the
//   serial (or the next slot's); anywhere else it is kept as the next unit's serial. It never confirms,
//   starts a cycle's motion or presses a button: Enter and Space never activate a button here.
// - A prompt's step is confirmed only by holding F2 (or the button, with a pointer) for hold_s seconds,
//   counted from when the step has been on screen settle_s: no scanner holds a key.
// - Escape aborts a running unit (cancels the prompts) from any focus; scanners do not send it.
// - A lone Enter on the verdict screen is "next unit" (that moves nothing).
"use strict";

const Keys = (() => {
  let buffer = "";          // keys typed outside a text field since the last Enter
  let bufferAt = 0;
  let holdStart = 0;        // when the F2 / pointer hold began (0: none)
  let holdTimer = null;
  const BUFFER_IDLE_MS = 1500;     // stray keys older than this are forgotten

  function inTextField(el) {
    return el && el.tagName === "INPUT" && el.type !== "checkbox";
  }

  function settled(s) {
    return s && s.state === "prompts" && (Date.now() - Panel.stepShownAt) >= 1000 * s.header.settle_s;
  }

  function holdBegin() {
    const s = Panel.state;
    if (!s || s.state !== "prompts" || holdStart || !Panel.haveControl()) return;
    if (!settled(s)) { Panel.flash("prompt.settle"); return; }
    holdStart = performance.now();
    const need = 1000 * s.header.hold_s;
    const fill = document.querySelector("#confirm .hold-fill");
    fill.style.transition = "none"; fill.style.width = "0";
    void fill.offsetWidth;
    fill.style.transition = "width " + need + "ms linear"; fill.style.width = "100%";
    holdTimer = setTimeout(() => holdEnd(true), need + 50);     // never a hair short of the hold
  }

  function holdEnd(complete) {
    if (!holdStart) return;
    const held = (performance.now() - holdStart) / 1000;
    holdStart = 0;
    clearTimeout(holdTimer);
    const fill = document.querySelector("#confirm .hold-fill");
    fill.style.transition = "none"; fill.style.width = "0";
    const s = Panel.state;
    if (complete && s && s.state === "prompts") Panel.confirm(s.step, held);
  }

  function onScan(text) {
    const s = Panel.state;
    if (!s || !Panel.haveControl()) return;
    if (s.state === "ready") Panel.scanned(text);
    else Panel.queue(text);
  }

  function keydown(e) {
    const s = Panel.state;
    if (e.key === "Escape") {
      e.preventDefault();
      if (s && (s.state === "running" || s.state === "prompts")) Panel.abort();
      return;
    }
    if (e.key === "F2") {
      e.preventDefault();
      if (!e.repeat) holdBegin();
      return;
    }
    if (inTextField(e.target)) return;        // the ready screen's inputs: the form takes the scan
    if (e.key === "Enter") {
      e.preventDefault();                     // never a button's click
      const text = (Date.now() - bufferAt < BUFFER_IDLE_MS) ? buffer : "";
      buffer = "";
      if (text) onScan(text);
      else if (s && s.state === "done" && Panel.haveControl()) Panel.next();
      return;
    }
    if (e.key.length === 1 && !e.ctrlKey && !e.altKey && !e.metaKey) {
      e.preventDefault();                     // a Space never clicks a button either
      if (Date.now() - bufferAt >= BUFFER_IDLE_MS) buffer = "";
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
    const b = document.getElementById("confirm");
    b.addEventListener("pointerdown", (e) => { e.preventDefault(); holdBegin(); });
    for (const ev of ["pointerup", "pointerleave", "pointercancel"]) b.addEventListener(ev, () => holdEnd(false));
    b.addEventListener("click", (e) => e.preventDefault());      // a click is not a hold
  }

  return { install, holdEnd };
})();
