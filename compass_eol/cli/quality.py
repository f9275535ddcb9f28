"""`compass-eol results grr ...`: the gauge studies (type 1, crossed, type 3) from a results store or a CSV."""

from __future__ import annotations

from pathlib import Path

from compass_eol.common.fileio import summary_stream

from .common import UsageError


def add_parsers(rs, window) -> None:
    s = rs.add_parser("grr", help="gauge study: type 1 (one unit, repeated), crossed (units x operators or "
                                  "stations x repeats) or type 3 (units x repeats, no operator), AIAG ANOVA; a "
                                  "table, and a page with -o")
    kind = s.add_mutually_exclusive_group(required=True)
    kind.add_argument("--type1", metavar="SERIAL", help="type 1 study of this unit's runs")
    kind.add_argument("--crossed", action="store_true", help="crossed study of the runs in the window")
    kind.add_argument("--type3", action="store_true", help="type 3 study: units tested repeatedly (--repeat) on one "
                      "station, no operator")
    s.add_argument("--measurement", default="static_heading_rmse", help="default static_heading_rmse")
    s.add_argument("--by", choices=("operator", "station"), default="operator", help="crossed: the second factor")
    s.add_argument("--csv", type=Path, help="crossed: part,group,value rows; type 3: part,value rows; instead of "
                   "the store")
    s.add_argument("--tolerance", type=float, help="default: the recipe's limit on the measurement (one-sided: "
                   "limit - 0)")
    s.add_argument("--reference", type=float, help="type 1: the unit's reference value (for bias and Cgk)")
    s.add_argument("--k", type=float, default=20.0, help="type 1: percent of the tolerance (default 20; some use 15)")
    s.add_argument("--mode", choices=("production", "engineering", "golden", "any"), default="production",
                   help="the runs' mode (default production; a golden unit's runs: golden)")
    s.add_argument("--pool-alpha", type=float, default=None, metavar="P",
                   help="crossed: pool the interaction into repeatability when its p-value is above P (default "
                   "0.05, Minitab's default alpha to remove it; AIAG texts often use 0.25)")
    s.add_argument("--method", choices=("anova", "range"), default="anova",
                   help="type 3: ANOVA (default) or the range method (sigma = mean range / d2)")
    s.add_argument("-o", "--output", type=Path, help="write the study as an HTML page with its plot")
    window(s)
    s.add_argument("--station-id", help="only this station's runs")


def _usage(args) -> None:
    if args.csv and args.type1:
        raise UsageError("--csv: a type 1 study is read from the store (--type1 SERIAL); --csv is for --crossed "
                         "and --type3")
    if args.tolerance is not None and not args.tolerance > 0:
        raise UsageError(f"--tolerance {args.tolerance:g}: must be positive (omit it to take the recipe's limit)")
    if args.pool_alpha is not None and (args.type1 or args.type3):
        raise UsageError("--pool-alpha: only a crossed study has an interaction to pool")
    if args.pool_alpha is not None and not 0.0 <= args.pool_alpha <= 1.0:
        raise UsageError(f"--pool-alpha {args.pool_alpha:g}: a probability from 0 to 1")
    if args.method != "anova" and not args.type3:
        raise UsageError("--method: only the type 3 study has a range method")


def grr(store, args) -> int:
    """A gauge study (quality/study.py); its StudyErrors are bad input (exit 2)."""
    from compass_eol.common.fileio import atomic_write_text
    from compass_eol.quality import study
    _usage(args)
    text, fig = _study(store, args)
    print(text)
    if args.output:
        atomic_write_text(args.output, study.page(f"gauge study: {args.measurement}", text, fig))
        print(f"page: {args.output}", file=summary_stream(args.output))
    return 0


def _study(store, args) -> tuple[str, str]:
    from compass_eol.quality import study
    from compass_eol.quality.msa import POOL_ALPHA, crossed, type1, type3
    alpha = POOL_ALPHA if args.pool_alpha is None else args.pool_alpha
    if args.csv:
        cells = study.read_csv(args.csv, type3=args.type3)
        tol = args.tolerance
        scope = f"runs: {cells.y.size} values from {args.csv}" + (f"; {cells.note}" if cells.note else "")
        name, by = args.csv.name, "group"
    else:
        from .results import instants
        since, until = instants(args)
        window = " ".join(x for x in (f"from {since}" if since else "", f"until {until}" if until else "") if x)
        sel = study.Selection(args.station_id, args.mode, window)
        recs = store.records(since, args.station_id, until)
        name, by = args.measurement, ("station" if args.type3 else args.by)
        if args.type1:
            vals, lim, scope = study.type1_values(recs, args.type1, name, sel)
            t = type1(vals, study.tolerance_of(lim, args.tolerance, name), args.reference, args.k)
            return study.type1_text(t, name, args.type1, scope), study.type1_figure(vals, t)
        cells, lim, scope = (study.type3_cells(recs, name, sel) if args.type3 else
                             study.crossed_cells(recs, name, by, sel))
        tol = study.tolerance_of(lim, args.tolerance, name)
    if args.type3:
        s = type3(cells.y[:, 0, :], tol, args.method)
    else:
        s = crossed(cells.y, tol, alpha)
    return study.crossed_text(s, name, "operator" if s.type3 else by, scope), study.crossed_figure(cells, s, by)


COMMANDS = {"grr": grr}
