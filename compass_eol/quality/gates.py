"""What must hold before a unit runs on a station, and what a run is for (production, engineering, golden).

Checked before anything connects or moves, in this order; the first that
fails refuses the run with one line (exit 2 on the command line, the
message on the panel):

0. the golden unit: a golden unit's serial is refused in production and
   engineering (a master, never written to; only --golden runs it);
1. the recipe: a station that lists its production recipes accepts no other
   in production; with --engineering anything valid runs, marked ENGINEERING;
2. the instruments: the reference module and the fixture must not be past
   their calibration due dates (ISO 9001 7.1.5);
3. the golden check: when the station requires one (every N hours, every
   shift), production waits for a GOLDEN-PASS young enough;
4. drift: with drift.block_production, a broken control-chart rule since the
   last GOLDEN-PASS holds production until a golden check passes;
5. the route: a serial that has FAILed production.max_attempts times is
   refused (it goes to rework, not round again).

The line's own route check (the before_start hook) runs after these, in
quality/hooks.py. Engineering runs are checked against 0 and 1 only, golden runs
only for being a golden unit's: they are not production and never count in
yield.
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

from compass_eol.common.errors import BadInputError
from compass_eol.results.record import Mode
from compass_eol.results.store import open_store

from .config import DriftPolicy, GoldenPolicy
from .drift import StationChart, alarm_line, charts_of
from .golden import GOLDEN_FAIL, GOLDEN_PASS, GoldenSettings, refusal
from .mes import StationIdentity

if TYPE_CHECKING:
    from compass_eol.recipes.recipe import Recipe
    from compass_eol.results.record import RunRecord

PRODUCTION, ENGINEERING, GOLDEN = Mode.PRODUCTION, Mode.ENGINEERING, Mode.GOLDEN


class GateRefused(BadInputError, ValueError):
    """A run the station must not start; the message says why and what to do."""


@dataclass
class Gate:
    mode: str
    #: Who approved the recipe (production with change control), for the record.
    approved_by: str = ""
    warnings: list[str] = field(default_factory=list)


class GateSettings(GoldenSettings, StationIdentity, Protocol):
    """What the gates and the after-run read of a station's config (stations/config.py's StationConfig is
    one): the station and its file (named in every refusal), its line (the hooks' payloads), its quality
    tables, its instruments' calibration due dates (``trace``) and its store (the history the gates judge)."""

    @property
    def trace(self) -> Mapping[str, str]: ...

    @property
    def store_path(self) -> Path: ...


def _utc(text: str) -> dt.datetime:
    return dt.datetime.fromisoformat(text).astimezone(dt.UTC)


def check(cfg: GateSettings, recipe: Recipe, serial: str | None, mode: str,
          now: dt.datetime | None = None) -> Gate:
    """The gate for one run (blocking: reads the station's store); raises GateRefused."""
    q = cfg.quality
    now = now or dt.datetime.now(dt.UTC)
    gate = Gate(mode)
    if mode == GOLDEN:
        if serial is None or q.golden.unit(serial) is None:
            names = ", ".join(u.serial for u in q.golden.units) or "none"
            raise GateRefused(f"a golden-mode run needs the serial of a golden unit of {cfg.station_id} "
                              f"({cfg.path}: golden.units: {names})")
        return gate
    golden_unit = refusal(cfg, serial) if serial is not None else None
    if golden_unit:
        raise GateRefused(golden_unit)
    if q.recipes:
        ok = q.approved(recipe.name, recipe.version, recipe.sha256)
        if ok is None and mode == PRODUCTION:
            raise GateRefused(f"recipe {recipe.name} {recipe.version} (sha256 {recipe.sha256[:12]}...) is not "
                              f"approved for production on {cfg.station_id} ({cfg.path}: production.recipes); "
                              "run it with --engineering (marked ENGINEERING, never in yield)")
        gate.approved_by = ok.approved_by if ok else ""
    if mode == ENGINEERING:
        return gate
    _calibration_due(cfg, now)
    runs, values, events = station_history(cfg)
    _golden_due(q.golden, cfg.station_id, runs, now)
    _suspects_reviewed(q.golden, cfg.station_id, runs, events)
    gate.warnings += _drift(q.drift, cfg.station_id, runs, charts_of(values, events, q.drift))
    _attempts(q.max_attempts, cfg.station_id, runs, serial)
    return gate


#: The record's trace key, the station config key it comes from, and what it is.
DUE_DATES = (("reference_calibration_due", "reference.calibration_due", "the reference module"),
             ("fixture_calibration_due", "station.fixture_calibration_due", "the fixture"))


def _calibration_due(cfg: GateSettings, now: dt.datetime) -> None:
    """ISO 9001 7.1.5: measuring equipment past its calibration due date does not measure production units."""
    for trace_key, config_key, what in DUE_DATES:
        due = cfg.trace.get(trace_key)
        if due and dt.date.fromisoformat(due) < now.astimezone().date():
            raise GateRefused(f"{what} of {cfg.station_id} was due for calibration on {due} ({cfg.path}: "
                              f"{config_key}); production waits for its new certificate (--engineering runs)")


def station_history(cfg: GateSettings) -> tuple[list[dict], list[dict], list[dict]]:
    """The station's run summaries, the values of its drift figures and its quality events (not whole
    records: fast)."""
    if not cfg.store_path.exists():
        return [], [], []
    store = open_store(cfg.store_path, create=False)
    try:
        return (store.runs(station=cfg.station_id), store.values(cfg.quality.drift.figures, cfg.station_id),
                store.events(cfg.station_id))
    finally:
        store.close()


def last_golden_pass(runs: list[dict]) -> str | None:
    ok = [r["started_utc"] for r in runs if r.get("verdict") == GOLDEN_PASS]
    return max(ok) if ok else None


def _golden_due(pol: GoldenPolicy, station_id: str, runs: list[dict], now: dt.datetime) -> None:
    checks = sorted((r for r in runs if r.get("verdict") in (GOLDEN_PASS, GOLDEN_FAIL)), key=lambda r: r["started_utc"])
    if checks and checks[-1]["verdict"] == GOLDEN_FAIL:     # the fixture failed its last check: nothing runs
        raise GateRefused(f"the last golden check on {station_id} FAILED ({checks[-1]['serial']}, "
                          f"{checks[-1]['started_utc']}: {checks[-1].get('reason') or 'see its report'}); "
                          "production waits for a GOLDEN-PASS")
    if not pol.required:
        return
    last = last_golden_pass(runs)
    since = "never" if last is None else f"at {last}"
    how = f"run compass-eol run --golden --serial {pol.units[0].serial}"
    if last is None:
        raise GateRefused(f"golden check required on {station_id}: no GOLDEN-PASS yet; {how}")
    age_h = (now - _utc(last)).total_seconds() / 3600.0
    if pol.every_hours is not None and age_h > pol.every_hours:
        raise GateRefused(f"golden check due on {station_id}: the last GOLDEN-PASS was {since} ({age_h:.1f} h "
                          f"ago; golden.every_hours {pol.every_hours:g}); {how}")
    start = shift_start(pol.shift_starts, now)
    if start is not None and _utc(last) < start:
        raise GateRefused(f"golden check due on {station_id}: none since this shift started at "
                          f"{start.astimezone():%H:%M} (the last GOLDEN-PASS was {since}); {how}")


def _suspects_reviewed(pol: GoldenPolicy, station_id: str, runs: list[dict], events: list[dict]) -> None:
    """IATF 16949 7.1.5.2.1: the units a failed golden check put in doubt are reviewed before production goes on."""
    from .containment import after_golden_fails
    if not pol.review_suspects:
        return
    open_ = [c for c in after_golden_fails(station_id, runs, events) if c.needs_review]
    if open_:
        c = open_[0]
        raise GateRefused(f"the {len(c.suspects)} suspect unit(s) of the golden check that FAILED on {station_id} "
                          f"at {c.trigger['started_utc']} are not reviewed: list them with compass-eol results "
                          "suspects, then record the decision with --review --by NAME --decision TEXT")


def shift_start(starts: tuple[str, ...], now: dt.datetime) -> dt.datetime | None:
    """The latest shift start (local "HH:MM") at or before ``now``, as UTC."""
    if not starts:
        return None
    local = now.astimezone()
    cands = []
    for day in (local.date(), local.date() - dt.timedelta(days=1)):
        for s in starts:
            h, m = map(int, s.split(":"))
            t = dt.datetime.combine(day, dt.time(h, m), local.tzinfo)
            if t <= local:
                cands.append(t)
    return max(cands).astimezone(dt.UTC)


def _drift(pol: DriftPolicy, station_id: str, runs: list[dict], charts: list[StationChart]) -> list[str]:
    """Warnings for alarms nobody has acknowledged; with block_production, one since the last GOLDEN-PASS
    refuses."""
    bad = [sc for sc in charts if sc.chart.active]
    if pol.block:
        last = last_golden_pass(runs) or ""
        for sc in bad:
            if sc.run_at(sc.chart.active[-1].index)["started_utc"] > last:
                raise GateRefused(f"drift on {station_id}: {alarm_line(sc)}; production waits for a golden "
                                  "check (drift.block_production)")
    return [f"drift: {sc.chart.name} {sc.chart.state} (acknowledge it: compass-eol results chart ack "
            f"{sc.chart.name} ...)" for sc in bad] + [f"drift: {sc.chart.name} {sc.chart.state}" for sc in charts
                                                      if sc.chart.refused]


def _attempts(limit: int | None, station_id: str, runs: list[dict], serial: str | None) -> None:
    if limit is None or serial is None:
        return
    fails = sum(1 for r in runs if r.get("serial") == serial and r.get("verdict") == "FAIL"
                and (r.get("mode") or PRODUCTION) == PRODUCTION)
    if fails >= limit:
        raise GateRefused(f"{serial} has FAILed {fails} time(s) on {station_id} (production.max_attempts "
                          f"{limit}): route it to rework; it is not run again here")


def after_run(cfg: GateSettings, rec: RunRecord, run_dir: Path, drift_state: dict | None = None) -> list[str]:
    """After the record is written (blocking): the after_verdict hook, then whether this unit broke a drift
    rule. Returns warnings; the verdict stands whatever they say. ``drift_state`` (if given) is filled with
    each charted figure's state after this unit (the line dashboard shows it)."""
    from . import hooks, mes
    out = []
    hook = cfg.quality.after_verdict
    if hook is not None:
        doc = mes.after_verdict_payload(cfg.line_id, rec, run_dir)
        try:
            hooks.call(hook, doc, "after_verdict")
        except (hooks.HookRefused, hooks.HookDown) as e:
            out.append(f"{e} (the verdict stands)")
    if cfg.quality.drift.figures and rec.mode == PRODUCTION:
        _, values, events = station_history(cfg)
        for sc in charts_of(values, events, cfg.quality.drift):
            c = sc.chart
            if drift_state is not None:
                lim = c.limits()
                drift_state[c.name] = {"state": c.active[-1].text if c.active else str(c.state),
                                       "alarm": bool(c.active), "centre": c.centre,
                                       "limits": list(lim) if lim else None}
            if c.active and sc.run_at(c.active[-1].index)["run_id"] == rec.run_id:
                out.append(f"drift: {c.name} broke {c.active[-1].text} at this unit"
                           + (" (production waits for a golden check)" if cfg.quality.drift.block else ""))
    return out


def before_start(cfg: GateSettings, recipe: Recipe, serial: str | None, mode: str, operator: str) -> None:
    """The line's before_start hook, if any (blocking); raises hooks.HookRefused or hooks.HookDown."""
    from . import hooks, mes
    hook = cfg.quality.before_start
    if hook is None:
        return
    hooks.call(hook, mes.before_start_payload(cfg, recipe, serial, mode, operator), "before_start")
