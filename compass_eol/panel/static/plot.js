// compass-eol operator panel: the live heading error of the unit (the sync slot's on a multi-slot
// fixture), against fixture time, coloured by segment; the recipe's limits drawn during verification.
"use strict";

// The live RMS of each segment kind, in the page's language.
const RMS_LINE = { static: "plot.rms_static", dynamic: "plot.rms_dynamic" };
const SEG_COLOUR = { static: "#1565c0", dynamic: "#e65100", transition: "#b0b0b0" };

function drawPlot(panel, s) {
  const c = document.getElementById("plot");
  if (!c || !s || document.getElementById("s-running").hidden) return;
  const dpr = window.devicePixelRatio || 1;
  const w = c.clientWidth, h = c.clientHeight;
  if (c.width !== Math.round(w * dpr)) { c.width = Math.round(w * dpr); c.height = Math.round(h * dpr); }
  const g = c.getContext("2d");
  g.setTransform(dpr, 0, 0, dpr, 0, 0);
  g.clearRect(0, 0, w, h);
  const live = panel.live, pts = live.points || [];
  const limits = s.limits || {};
  // the limits judge the calibrated output (verification); before write-back nothing is judged
  const judged = live.phase === "verification";
  const lines = judged ? [["static_heading_rmse", "plot.static_limit", SEG_COLOUR.static],
                          ["dynamic_heading_rmse", "plot.dynamic_limit", SEG_COLOUR.dynamic],
                          ["static_heading_max_error", "plot.max_limit", "#7b1fa2"]]
    .filter(([k]) => limits[k] != null) : [];
  let ymax = 3;
  for (const p of pts) ymax = Math.max(ymax, Math.abs(p[1]) * 1.1);
  ymax = Math.min(ymax, 180);
  const tmax = Math.max(10, pts.length ? pts[pts.length - 1][0] : 0);
  const L = 52, R = 10, T = 10, B = 26;
  const x = (tt) => L + (w - L - R) * tt / tmax;
  const y = (e) => T + (h - T - B) * (1 - (e + ymax) / (2 * ymax));
  g.font = "13px sans-serif"; g.fillStyle = "#444"; g.strokeStyle = "#ccc"; g.lineWidth = 1;
  for (const e of [-ymax, -ymax / 2, 0, ymax / 2, ymax]) {
    g.beginPath(); g.moveTo(L, y(e)); g.lineTo(w - R, y(e)); g.stroke();
    g.fillText(e.toFixed(ymax < 10 ? 1 : 0) + "°", 4, y(e) + 4);
  }
  g.fillText(t("plot.time") + " · " + tmax.toFixed(0), w - 170, h - 6);
  g.setLineDash([8, 5]); g.lineWidth = 2;
  lines.forEach(([k, label, col], i) => {
    const v = limits[k];
    if (v > ymax) return;
    g.strokeStyle = col; g.fillStyle = col;
    for (const sg of [1, -1]) { g.beginPath(); g.moveTo(L, y(sg * v)); g.lineTo(w - R, y(sg * v)); g.stroke(); }
    g.fillText(t(label) + " ±" + v + "°", L + 6 + i * (w - L - R) / 3, y(v) - 4);   // side by side
  });
  g.setLineDash([]);
  for (const p of pts) {
    g.fillStyle = SEG_COLOUR[p[2]] || "#888";
    g.fillRect(x(p[0]) - 1.5, y(Math.max(-ymax, Math.min(ymax, p[1]))) - 1.5, 3, 3);
  }
  const phase = live.phase;
  const who = s.header.multi ? " (" + t("slot.n", { n: s.header.sync_slot }) + ")" : "";
  text("plot-title", t(phase === "verification" ? "plot.verification" : phase === "calibration"
    ? "plot.calibration" : "plot.idle") + who);
  c.dataset.phase = phase || "";
  const rms = live.rms || {};
  const part = (k) => rms[k] && rms[k].rms_deg != null ? t(RMS_LINE[k], { v: rms[k].rms_deg.toFixed(2) }) : "";
  text("plot-rms", [part("static"), part("dynamic")].filter(Boolean).join(" · ") +
    (pts.length ? "  " + t("plot.indication") : ""));
  c.dataset.points = String(pts.length);
}
