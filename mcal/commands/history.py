"""``mcal history``: the calibration history database (:mod:`mcal.io.history`) — backfill it
from result folders, export it as parquet, summarise it, chart the tables, recommend
calibration intervals and name the coefficients that drift.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

from ..analysis.control import L_EWMA, LAMBDA, chart
from ..analysis.intervals import drifts, exponential_interval, recalibrations
from ..errors import InputError
from ..io.atomic import atomic_outputs
from ..io.history import open_history, result_folders
from ..specbase import file_stem

#: The history a command uses without ``--db``.
DEFAULT_URL = "sqlite:///reports/history.db"


def main(args) -> int:
    """``mcal history ACTION`` with the parsed arguments.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line (:func:`mcal.cli.build_parser`).

    Returns
    -------
    int
        The exit status, 0; an error is raised as :class:`~mcal.errors.McalError` and reported
        in one line by :func:`mcal.cli.main` (exit status 1).
    """
    url = args.db or DEFAULT_URL
    if args.action == "import":
        folders = result_folders(args.path)  # checked before the history is opened
        h = open_history(url)
        added = 0
        for f in folders:
            n = h.append_folder(f)
            added += n
            print(f"  {f}: {n} record(s)" + ("" if n else " (already stored)"))
        print(f"{url}: {len(folders)} result folder(s) read, {added} record(s) added")
        return 0
    h = open_history(url, create=False)  # reading: a history that is not there is an error
    table, session = _selection(h, url, args)
    if args.action == "export":
        frame = _selected(h.frame(), table, session)
        out = Path(args.output)
        if out.is_dir() or not out.parent.is_dir():
            raise InputError(f"-o {out}: give a file in an existing folder (history.parquet)")
        part = out.with_name(out.name + ".part")
        try:  # written whole or not at all
            frame.to_parquet(part, index=False)
            os.replace(part, out)
        finally:
            part.unlink(missing_ok=True)
        print(f"{url}: {len(frame)} row(s) written to {out}")
        return 0
    if args.action == "status":
        serials = [x.strip() for x in (args.reference or "").split(",") if x.strip()]
        frame = h.frame() if serials else None
        for serial in serials:  # checked before anything is printed or written
            assert frame is not None
            if not ((frame.unit == serial) & (frame.status == "valid")).any():
                known = ", ".join(sorted(set(frame.unit))[:8]) or "none"
                raise InputError(f"--reference {serial}: no valid calibration of it in the "
                                 f"history (units: {known})")  # fmt: skip
        refs = [] if frame is None else _reference_units(frame, serials, args.baseline)
        status = _status(h, url, args.spec, args.baseline, args.report, table, refs)
        _print_reference_units(refs)
        return status
    if args.action == "intervals":
        return _intervals(h, url, args.target)
    if args.action == "drift":
        return _drift(h, url, args.p)
    counts = h.counts()
    print(f"{url}: {counts['runs']} run(s), {counts['records']} record(s), "
          f"{counts['coefficients']} coefficient row(s)")  # fmt: skip
    frame = _selected(h.frame(), table, session)
    if table or session:
        print(f"  selected: {len(frame.drop_duplicates(['manifest_sha256', 'unit']))} record(s)")
    if len(frame):
        per = frame.drop_duplicates(["manifest_sha256", "unit"]).groupby(
            ["turntable", "session"], dropna=False
        )
        for (table, session), g in per:
            print(f"  turntable {table or 'not stated'}, session {session}: {len(g)} record(s)")
    return 0


#: The actions each selection applies to (elsewhere it is refused, never ignored).
SELECTS = {"table": ("list", "export", "status"), "session": ("list", "export")}


def _selection(h, url: str, args) -> tuple[str | None, str | None]:
    """``--table`` and ``--session``, checked against the history before anything is printed
    or written: an unknown turntable or session, or a selection the action does not take, is
    one line.
    """
    table, session = getattr(args, "table", None), getattr(args, "session", None)
    for key, value in (("table", table), ("session", session)):
        if value is not None and args.action not in SELECTS[key]:
            raise InputError(
                f"--{key} {value}: mcal history {args.action} does not select by {key} "
                f"(it is for {', '.join(SELECTS[key])})"
            )
    if table is None and session is None:
        return None, None
    frame = h.frame()[["turntable", "session"]].drop_duplicates()
    tables = sorted(set(frame.turntable.dropna()))
    if table is not None and table not in tables:
        raise InputError(
            f"--table {table}: no such turntable in the history {url} (it holds: "
            f"{', '.join(tables[:8]) or 'none'})"
        )
    if session is not None:
        own = frame if table is None else frame[frame.turntable == table]
        sessions = sorted(set(own.session.dropna()))
        if session not in sessions:
            where = f" of turntable {table}" if table else ""
            raise InputError(
                f"--session {session}: no such session{where} in the history {url} (it holds: "
                f"{', '.join(sessions[-8:]) or 'none'})"
            )
    return table, session


def _selected(frame, table: str | None, session: str | None):
    if table is not None:
        frame = frame[frame.turntable == table]
    if session is not None:
        frame = frame[frame.session == session]
    return frame


def _status(
    h,
    url: str,
    spec: float | None,
    baseline: int,
    report: str | None = None,
    table=None,
    refs: list[ReferenceUnit] | None = None,
) -> int:
    """Each turntable's tilt per session on its control charts (centre line and σ from its
    first ``baseline`` sessions), and the alarms; with ``report`` a ``turntable_<id>.pdf`` per
    table in that folder, with the charts of the reference units ``refs`` calibrated on that
    table; with ``table`` that turntable's only.
    """
    tilts = h.session_tilts()
    if table is not None:
        tilts = tilts[tilts.turntable == table]
    if tilts.empty:
        print(f"{url}: no session with a tilt estimate (calibrate's joint tilt or infer's)")
        return 0
    print(
        f"{url}: control charts of each turntable's tilt per session (individuals, ISO 7870-2; "
        f"EWMA λ = {LAMBDA:g}, L = {L_EWMA:g}, ISO 7870-6; centre and σ from each table's "
        f"first {baseline} sessions, provisional where a table has fewer"
        + (f"; spec ±{spec:g}″, warned at half of it)" if spec else "; no --spec: no spec alarm)")
    )
    pdfs: dict = {}
    for table, g in tilts.groupby("turntable", dropna=False):
        name = table if isinstance(table, str) else "not stated"
        sessions = g.session.tolist()
        if len(g) < 2:
            print(f"  turntable {name}: 1 session ({sessions[0]}); a chart needs two or more")
            continue
        alarms = []
        charts = {}
        for a, sym in (("alpha", "α"), ("beta", "β")):
            c = chart(g[a].to_numpy(), baseline=baseline, spec=spec)
            charts[sym] = c
            for k, s in enumerate(sessions):
                value, z = f"{c.values[k]:+.2f}″", f"{c.ewma[k]:+.2f}″"
                if c.shewhart_alarm[k]:
                    limits = f"{c.lcl:+.2f} … {c.ucl:+.2f}″"
                    alarms.append(f"{s}: {sym} = {value} beyond the individuals chart's {limits}")
                if c.ewma_alarm[k]:
                    limits = f"{c.ewma_lcl[k]:+.2f} … {c.ewma_ucl[k]:+.2f}″"
                    alarms.append(f"{s}: {sym}'s EWMA {z} beyond its limits {limits} (a drift)")
                if c.spec_alarm[k]:
                    alarms.append(
                        f"{s}: {sym}'s EWMA {z} beyond half the ±{spec:g}″ spec: re-level "
                        "before units fail"
                    )
        last = g.iloc[-1]
        print(f"  turntable {name}: {len(g)} sessions, last {last.session}: α = "
              f"{last.alpha:+.2f}″ ± {last.u_alpha:.2f}, β = {last.beta:+.2f}″ ± "
              f"{last.u_beta:.2f} ({int(last.units)} unit(s)); "
              + (f"{len(alarms)} alarm(s)" if alarms else "in control"))  # fmt: skip
        for line in alarms:
            print(f"    alarm {line}")
        if report:
            own = [r for r in refs or [] if name in r.turntables and r.charts]
            pdfs[name] = (g, charts, alarms, own)
    if report and pdfs:
        _write_reports(Path(report), pdfs, url, spec)
    return 0


def _write_reports(folder: Path, pdfs: dict, url: str, spec) -> None:
    """Each table's ``turntable_<id>.pdf`` into ``folder``, atomically with its manifest."""
    # optional heavy dependency: the report extra (WeasyPrint, matplotlib)
    from ..report.turntable import turntable_pdf

    data = {
        f"turntable_{file_stem(name)}.pdf": turntable_pdf(name, g, charts, alarms, url, spec, refs)
        for name, (g, charts, alarms, refs) in pdfs.items()
    }
    with atomic_outputs(folder, {"command": "history"}, merge=True) as temp:
        for fname, b in data.items():
            temp(fname).write_bytes(b)
    for fname in data:
        print(f"wrote {folder / fname}")


def _days(x: float) -> str:
    return "unbounded" if x == float("inf") else f"{x:.0f} d"


def _intervals(h, url: str, target: float) -> int:
    """Each unit family's recommended calibration interval (NCSLI RP-1 method S2)."""
    if not 0 < target < 1:
        raise InputError(f"--target {target:g}: a reliability target between 0 and 1 (0.9)")
    record = recalibrations(h.frame())
    print(f"{url}: calibration intervals per unit family for reliability {target:g} at the end "
          "of the interval (NCSLI RP-1 method S2, exponential reliability; 95 % "
          "likelihood-ratio bounds)")  # fmt: skip
    if not record:
        print("  no unit calibrated twice with a conformity statement: no interval yet")
    for family, (t, y) in record.items():
        r = exponential_interval(t, y, target)
        lo, hi = r.recommended_bounds
        print(f"  {family}: {r.intervals} recalibration(s) after {r.mean_days:.0f} d on average, "
              f"{r.in_tolerance} in tolerance as received; recommended interval "
              f"{_days(r.recommended_days)} ({_days(lo)} … {_days(hi)})")  # fmt: skip
    return 0


def _drift(h, url: str, p_max: float) -> int:
    """Each coefficient's significant change between a unit's consecutive calibrations."""
    if not 0 < p_max < 1:
        raise InputError(f"--p {p_max:g}: a p-value between 0 and 1 (0.01)")
    found = drifts(h.frame())
    big = [d for d in found if d.p < p_max]
    print(f"{url}: {len(found)} change(s) between consecutive calibrations; {len(big)} "
          f"significant at p < {p_max:g} (z = Δ/√(u₁² + u₂²), two-sided)")  # fmt: skip
    for d in sorted(big, key=lambda d: d.p):
        print(f"  {d.unit} {d.coefficient}: {d.delta:+.4g} in {d.days:.0f} d "
              f"(u {d.u:.2g}, z = {d.z:+.1f}, p = {d.p:.2g}) between {d.first[:10]} and "
              f"{d.second[:10]}")  # fmt: skip
    return 0


@dataclass
class ReferenceUnit:
    """One reference unit's coefficients over its valid calibrations (``mcal history status
    --reference``): the turntables it was calibrated on, each coefficient's chart with the
    calibration times, and the alarms.

    Attributes
    ----------
    serial : str
        The reference unit.
    calibrations : int
        Its valid calibrations.
    turntables : list[str]
        The tables it was calibrated on.
    charts : dict
        Coefficient -> (Chart, [time]).
    alarms : list[str]
        The charts' alarms, in words.
    """

    serial: str
    calibrations: int
    turntables: list[str]
    charts: dict = field(default_factory=dict)  # coefficient -> (Chart, [time])
    alarms: list[str] = field(default_factory=list)


def _reference_units(frame, serials: list[str], baseline: int) -> list[ReferenceUnit]:
    """Each reference unit's coefficients (``frame``: the history's rows, read once by the
    caller) over its valid calibrations on the individuals and EWMA charts (centre and σ from
    its first ``baseline`` calibrations), with the alarms.
    """
    f = frame[(frame.command == "calibrate") & (frame.status == "valid")].dropna(subset=["value"])
    out = []
    for serial in serials:
        g = f[f.unit == serial]
        runs = g.drop_duplicates("manifest_sha256").sort_values("time_utc")
        ref = ReferenceUnit(serial, len(runs), sorted(set(runs.turntable.dropna())))
        out.append(ref)
        if len(runs) < 2:
            continue
        for name, c in g.groupby("coefficient"):
            c = c.sort_values("time_utc")
            if len(c) < 2:
                continue
            ch = chart(c.value.to_numpy(), baseline=baseline)
            times = [str(x) for x in c.time_utc.tolist()]
            ref.charts[name] = (ch, times)
            for k in range(len(c)):
                if ch.shewhart_alarm[k] or ch.ewma_alarm[k]:
                    which = " and ".join(
                        w
                        for w, a in (
                            ("individuals", ch.shewhart_alarm[k]),
                            ("EWMA", ch.ewma_alarm[k]),
                        )
                        if a  # fmt: skip
                    )
                    ref.alarms.append(f"{times[k][:10]}: {name} = {ch.values[k]:.6g} beyond the "
                                      f"{which} chart's limits (centre {ch.centre:.6g}, σ "
                                      f"{ch.sigma:.2g})")  # fmt: skip
    return out


def _print_reference_units(refs: list[ReferenceUnit]) -> None:
    for ref in refs:
        if ref.calibrations < 2:
            print(f"  reference unit {ref.serial}: 1 calibration; a chart needs two or more")
            continue
        state = f"{len(ref.alarms)} alarm(s)" if ref.alarms else "every coefficient in control"
        print(f"  reference unit {ref.serial}: {ref.calibrations} calibrations, {state}")
        for line in ref.alarms:
            print(f"    alarm {line}")
