"""Containment after a failed check: the suspect units, and who reviewed them (IATF 16949 7.1.5.2.1).

A GOLDEN-FAIL says the station measured wrongly at some point since its last
GOLDEN-PASS: every production unit judged on it in between is suspect. A
drift alarm says the same from the alarm's unit on: every unit judged since
the last GOLDEN-PASS before it is suspect until the chart is acknowledged.
The suspect list names each unit's serial, verdict, time and run; a failed
golden check's list must be reviewed (who, what was decided: a review event
in the store) before production runs again (``golden.review_suspects``).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from compass_eol.results.record import Mode, Verdict

if TYPE_CHECKING:
    from .drift import StationChart

REVIEW = "review"
SUSPECT_COLUMNS = ("serial", "verdict", "started_utc", "run_id")


@dataclass(frozen=True)
class Containment:
    station: str
    #: What raised it: "golden check" or "drift: FIGURE".
    cause: str
    #: The run that raised it (the GOLDEN-FAIL, or the alarm's unit).
    trigger: dict
    #: The last GOLDEN-PASS before it (None: the station never passed one).
    since: str | None
    suspects: list[dict]
    #: The review event (by_whom, decision, recorded_utc), or None while the list is open.
    review: dict | None = None

    @property
    def needs_review(self) -> bool:
        return self.cause == "golden check" and self.review is None

    def headline(self) -> str:
        t = self.trigger
        since = f"since the last GOLDEN-PASS at {self.since}" if self.since else "since the station's first run"
        what = (f"the golden check of {t['serial']} FAILED at {t['started_utc']}" if self.cause == "golden check"
                else f"{self.cause} broke a rule at {t['serial']} ({t['started_utc']})")
        state = (f"reviewed by {self.review['by_whom']} at {self.review['recorded_utc']}: {self.review['decision']}"
                 if self.review else "NOT REVIEWED")
        return f"{self.station}: {what}; {len(self.suspects)} suspect unit(s) {since}; {state}"


def _last_pass(runs: list[dict], before: str) -> str | None:
    ok = [r["started_utc"] for r in runs if r["verdict"] == Verdict.GOLDEN_PASS and r["started_utc"] < before]
    return max(ok) if ok else None


def suspects_before(runs: list[dict], at: str) -> list[dict]:
    """The units a check failing at ``at`` puts in doubt: judged since the last GOLDEN-PASS before it."""
    return _judged(runs, _last_pass(runs, at), at)


def _judged(runs: list[dict], after: str | None, until: str | None) -> list[dict]:
    return [{k: r.get(k) for k in SUSPECT_COLUMNS} for r in runs
            if (r.get("mode") or Mode.PRODUCTION) == Mode.PRODUCTION and r["verdict"] in ("PASS", "FAIL")
            and (after is None or r["started_utc"] > after) and (until is None or r["started_utc"] <= until)]


def after_golden_fails(station: str, runs: list[dict], events: list[dict]) -> list[Containment]:
    """One containment per GOLDEN-FAIL of the station, oldest first, with its review if any."""
    runs = sorted(runs, key=lambda r: (r["started_utc"], r["run_id"]))
    reviews = {e["run_id"]: e for e in events if e["kind"] == REVIEW}
    out = []
    for g in (r for r in runs if r["verdict"] == Verdict.GOLDEN_FAIL):
        since = _last_pass(runs, g["started_utc"])
        out.append(Containment(station, "golden check", g, since, _judged(runs, since, g["started_utc"]),
                               reviews.get(g["run_id"])))
    return out


def after_alarms(station: str, runs: list[dict], charts: Iterable[StationChart]) -> list[Containment]:
    """One containment per chart with an active alarm: the units since the last GOLDEN-PASS before it."""
    runs = sorted(runs, key=lambda r: (r["started_utc"], r["run_id"]))
    out = []
    for sc in charts:
        if sc.chart.active:
            at = sc.run_at(sc.chart.active[0].index)
            since = _last_pass(runs, at["started_utc"])
            out.append(Containment(station, f"drift: {sc.chart.name}", at, since, _judged(runs, since, None)))
    return out
