"""`compass-eol results grr`: a gauge study from the results store (or a CSV), as a table and an HTML page.

Type 1: the runs of one serial (one unit measured again and again on one
station). Crossed: serials (the parts) x operators or stations x repeats;
each cell takes its first r runs, r the smallest cell's count, and the page
says so. The tolerance is the recipe's limit on the measurement, taken from
the records (one-sided: the limit minus 0), unless --tolerance gives one.
"""

from __future__ import annotations

import csv
import html
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .msa import Crossed, StudyError, Type1

JUDGED = ("PASS", "FAIL")


@dataclass(frozen=True)
class Cells:
    """Crossed data: y[part, group, repeat] with the names of the parts and groups."""

    y: np.ndarray
    parts: list[str]
    groups: list[str]
    note: str = ""


def _value(rec: dict, name: str) -> tuple[float | None, dict | None]:
    m = next((m for m in rec.get("measurements", []) if m.get("name") == name), None)
    return (None, None) if m is None or m.get("value") is None else (float(m["value"]), m)


def tolerance_of(limit: dict | None, given: float | None, name: str) -> float:
    """The given tolerance, else the limit's: high - low, or a one-sided limit minus the natural bound 0."""
    if given is not None:
        if not given > 0:
            raise StudyError(f"--tolerance {given!r} must be positive")
        return given
    if limit is None or (limit.get("high") is None and limit.get("low") is None):
        raise StudyError(f"{name} has no limit in these runs: give --tolerance")
    lo, hi = limit.get("low"), limit.get("high")
    t = (hi - lo) if lo is not None and hi is not None else (hi if hi is not None else None)
    if t is None or not t > 0:
        raise StudyError(f"{name}: a lower limit alone gives no tolerance: give --tolerance")
    return float(t)


def type1_values(records: list[dict], serial: str, name: str) -> tuple[list[float], dict | None]:
    vals, lim = [], None
    for r in records:
        if r.get("serial") == serial and r.get("verdict") in JUDGED:
            v, m = _value(r, name)
            if v is not None:
                vals.append(v)
                lim = lim or m
    if not vals:
        raise StudyError(f"no judged run of {serial} has a value for {name}")
    return vals, lim


def crossed_cells(records: list[dict], name: str, by: str) -> tuple[Cells, dict | None]:
    cells: dict[tuple[str, str], list[float]] = {}
    lim = None
    for r in records:
        if r.get("verdict") not in JUDGED:
            continue
        v, m = _value(r, name)
        g = r.get("operator") if by == "operator" else r.get("station_id")
        if v is not None and g:
            cells.setdefault((r["serial"], g), []).append(v)
            lim = lim or m
    return _balance(cells, by), lim


def _balance(cells: dict, by: str) -> Cells:
    parts = sorted({p for p, _ in cells})
    groups = sorted({g for _, g in cells})
    missing = [(p, g) for p in parts for g in groups if (p, g) not in cells]
    if missing:
        p, g = missing[0]
        raise StudyError(f"the study is not crossed: {p} has no run by {by} {g!r} ({len(missing)} cell(s) missing)")
    r = min(len(v) for v in cells.values())
    y = np.array([[cells[(p, g)][:r] for g in groups] for p in parts])
    longest = max(len(v) for v in cells.values())
    note = f"each cell's first {r} runs (the smallest cell has {r}, the largest {longest})" if longest > r else ""
    return Cells(y, parts, groups, note)


def read_csv(path: Path) -> Cells:
    """Columns part, group (operator or station) and value; a header row names them."""
    try:
        with open(path, newline="", encoding="utf-8") as f:
            rows = list(csv.DictReader(f))
    except (OSError, UnicodeDecodeError) as e:
        raise StudyError(f"{path}: cannot read: {getattr(e, 'strerror', None) or e}") from None
    need = {"part", "group", "value"}
    if not rows or not need <= set(rows[0]):
        raise StudyError(f"{path}: expected the columns part, group, value")
    cells: dict = {}
    for i, row in enumerate(rows, start=2):
        try:
            v = float(row["value"])
        except (TypeError, ValueError):
            raise StudyError(f"{path}: line {i}: value {row['value']!r} is not a number") from None
        cells.setdefault((row["part"], row["group"]), []).append(v)
    return _balance(cells, "group")


# -- output ----------------------------------------------------------------------------------

def type1_text(t: Type1, name: str, serial: str) -> str:
    ok = "" if t.capable is None else (" (capable: Cg, Cgk >= 1.33)" if t.capable else " (NOT capable: below 1.33)")
    few = "  (fewer than the 25 a type 1 study asks for: run --repeat for more)" if t.n < 25 else ""
    lines = [f"type 1 study of {name} on {serial}: n = {t.n}, mean {t.mean:.4g}, s {t.s:.4g}, tolerance {t.tolerance:g}"
             f" (K {t.k_pct:g} %, {t.width:g} s){few}", f"Cg  {t.cg:.2f}"]
    lines.append("Cgk -    (give --reference for the bias and Cgk)" if t.cgk is None else
                 f"Cgk {t.cgk:.2f}   bias {t.bias:+.4g} (95 % interval {t.bias_ci[0]:+.4g} to {t.bias_ci[1]:+.4g}; "
                 f"t {t.t:.2f}, p {t.p:.3g}){ok}")
    return "\n".join(lines)


COMPONENTS = (("grr", "gauge R&R"), ("repeatability", "  repeatability (EV)"),
              ("reproducibility", "  reproducibility (AV)"), ("operator", "    operator or station"),
              ("interaction", "    interaction"), ("part", "part to part (PV)"), ("total", "total (TV)"))


def crossed_text(s: Crossed, name: str, by: str, note: str) -> str:
    out = [f"crossed study of {name}: {s.parts} parts x {s.operators} {by}s x {s.repeats} repeats"
           + (f" ({note})" if note else ""),
           f"{'source':<18} {'df':>4} {'SS':>11} {'MS':>11} {'F':>9} {'p':>7}"]
    for r in s.model:
        f = "" if r.f is None else f"{r.f:9.3f}"
        p = "" if r.p is None else f"{r.p:7.3f}"
        ms = "" if r.source == "total" else f"{r.ms:11.5f}"
        out.append(f"{r.source:<18} {r.df:>4} {r.ss:11.4f} {ms:>11} {f:>9} {p:>7}")
    if s.pooled:
        out.append("(interaction pooled into repeatability: its p-value is above 0.25)")
    out.append(f"{'component':<24} {'variance':>10} {'%contrib':>9} {'6 sd':>9} {'%study':>7} {'%tol':>7}")
    for k, label in COMPONENTS:
        tol = s.pct_tolerance(k)
        out.append(f"{label:<24} {s.variance[k]:10.5f} {s.pct_contribution(k):9.2f} {s.width * s.sd(k):9.4f} "
                   f"{s.pct_study_var(k):7.2f} {'' if tol is None else f'{tol:7.2f}'}")
    out.append(f"ndc {s.ndc}; %GRR of study variation {s.pct_study_var('grr'):.2f} %: {s.verdict} (AIAG: < 10 % "
               "acceptable, 10-30 % may be, > 30 % not)")
    return "\n".join(out)


def page(title: str, text: str, figure_svg: str) -> str:
    """A self-contained HTML page: the study's table as text, and its plot."""
    return ("<!doctype html><html lang='en'><head><meta charset='utf-8'><title>" + html.escape(title) +
            "</title><style>body{font-family:sans-serif;margin:2em}pre{font-size:14px}</style></head><body><h1>" +
            html.escape(title) + "</h1><pre>" + html.escape(text) + "</pre>" + figure_svg + "</body></html>\n")


def crossed_figure(c: Cells, s: Crossed, by: str) -> str:
    from compass_eol.results.plots import inline_svg
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 3.8))
    keys = ("grr", "repeatability", "reproducibility", "part")
    x = np.arange(len(keys))
    a.bar(x - 0.2, [s.pct_contribution(k) for k in keys], 0.4, label="% contribution")
    a.bar(x + 0.2, [s.pct_study_var(k) for k in keys], 0.4, label="% study variation")
    a.set_xticks(x, ["gauge R&R", "repeat.", "reprod.", "part"])
    a.axhline(10, color="green", ls="--", lw=1)
    a.axhline(30, color="red", ls="--", lw=1)
    a.legend(fontsize=8)
    a.set_title("components of variation", fontsize=10)
    for j, g in enumerate(c.groups):
        for i in range(len(c.parts)):
            b.plot(np.full(c.y.shape[2], i) + (j - len(c.groups) / 2) * 0.12, c.y[i, j], "o", ms=3,
                   color=f"C{j}", label=g if i == 0 else None)
    b.set_xticks(range(len(c.parts)), c.parts, rotation=45, fontsize=7)
    b.legend(fontsize=8, title=by)
    b.set_title("measurements by part", fontsize=10)
    return inline_svg(fig)


def type1_figure(values: list[float], t: Type1) -> str:
    from compass_eol.results.plots import inline_svg
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, a = plt.subplots(figsize=(10, 3.4))
    a.plot(range(1, len(values) + 1), values, "o-", ms=3)
    centre = t.reference if t.reference is not None else t.mean
    for y, st in ((centre, "-"), (centre + 0.1 * t.tolerance * t.k_pct / 20, "--"),
                  (centre - 0.1 * t.tolerance * t.k_pct / 20, "--")):
        a.axhline(y, color="green" if st == "-" else "red", ls=st, lw=1)
    a.set_xlabel("run")
    a.set_title("run chart: the reference (or mean) and +- K/2 of the tolerance", fontsize=10)
    return inline_svg(fig)
