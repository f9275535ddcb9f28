"""``compass-eol plugins``: the device plugins installed (compass protocols, references, drive profiles)."""

from __future__ import annotations

import json
import sys

from .common import EXIT_BAD_INPUT, EXIT_OK


def cmd_plugins(args) -> int:
    """One line per installed plugin, or ``--json``; exit 2 when one would be refused (broken, or its name twice)."""
    from compass_eol.fixture.plugins import survey

    found = survey()
    if args.json:
        print(json.dumps([{"kind": p.entry.kind, "name": p.entry.name, "package": p.entry.package,
                           "version": p.entry.version, "target": p.entry.target, "summary": p.summary,
                           "twin": p.twin or None, "holds": p.holds.as_record() if p.holds else None,
                           "ok": p.ok, "problem": p.problem or None} for p in found],
                         indent=1))
    else:
        for p in found:
            twin = f"twin {p.twin}" if p.twin else "no twin" if p.entry.kind != "drive_profiles" else ""
            if p.holds is not None:
                twin += f"; holds {_held(p.holds)}"
            state = p.summary if p.ok else f"REFUSED: {p.problem}"
            print(f"{p.entry.kind:<15} {p.entry.name:<16} {p.entry.package} {p.entry.version}  {state}"
                  + (f"  ({twin})" if twin and p.ok else ""))
    bad = [p for p in found if not p.ok]
    if bad:
        print(f"compass-eol plugins: {len(bad)} of {len(found)} would be refused", file=sys.stderr)
    return EXIT_BAD_INPUT if bad else EXIT_OK


def _held(holds) -> str:
    """What a unit holds, in a few words: "the dynamic model up to p 7, q 8" or "the static model only"."""
    if holds.model.value == "static":
        return "the static model only"
    return f"the dynamic model up to p {holds.max_p}, q {holds.max_q}"


def add_parser(sub) -> None:
    p = sub.add_parser("plugins", help="the installed device plugins (compass protocols, attitude references, drive "
                       "profiles) with their packages and versions; exit 2 if one is broken or declared twice")
    p.add_argument("--json", action="store_true", help="the plugins as JSON on stdout")
    p.set_defaults(func=cmd_plugins)
