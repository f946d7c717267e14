"""Reading the test station's raw outputs (``mcal calibrate``, ``mcal infer --raw``).

Two layouts of one CSV file (or a DataFrame given to the API), told apart by their columns:

**Per position** — one row per unit and position::

    unit, position, out_x, out_y, out_z [, n, std_x, std_y, std_z] [, time]

``position`` is the position's number in the scheme (1 … P) or its code (``UNW``); a code the
scheme holds twice (``xu2019`` repeats each orientation) names its occurrences in file order.
``out_*`` are the position's averaged outputs [output units]; optionally ``n`` samples were
averaged with standard deviations ``std_*`` (all three, with ``n`` ≥ 2), and ``time`` is
free text (an ISO time stamp) carried to the report.

**Time series** — the samples themselves::

    unit, position, t, out_x, out_y, out_z

``t`` in seconds; mcal averages each position (mean, standard deviation, n) and takes the
standard error of the mean from the Allan deviation (allantools' overlapping ADEV) at the
largest octave averaging time τ ≤ T/8 of the position's duration T, scaled to T as white noise
(√(τ/T)): it equals std/√n for white noise and is larger when the noise is correlated.

Every problem is one :class:`~mcal.errors.InputError` line naming the file, the line and the
column; nothing is returned half-read.
"""

from __future__ import annotations

import datetime as _dt
import math
from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import InputError
from ..physics.coefficients import to_matrices
from ..physics.positions import all_right_handed
from .allan import allan_standard_error, noise_terms, octave, pooled_adev
from .measured import POOL_COLUMNS, Source, _iter_rows, _number
from .text import check_serial

#: Why a zero spread of a position's samples is refused (identical readings: the spread is
#: below the output's resolution and says nothing of the noise).
ZERO_SPREAD = (
    "a standard deviation of 0 (identical readings) gives no noise estimate; give the "
    "resolution as noise.quantization and leave out the std columns, or average more finely"
)
OUT = ("out_x", "out_y", "out_z")
STD = ("std_x", "std_y", "std_z")
PER_POSITION = ("unit", "position", *OUT)
OPTIONAL = ("n", *STD, "time", "temperature")
SERIES = ("unit", "position", "t", *OUT)
#: A unit's positions repeated in a file with a temperature column are further runs of the
#: scheme (a calibration at several temperatures), named ``<serial>@<mean °C>C``.
RUN_MARK = "@"


@dataclass(frozen=True)
class StationData:
    """One unit's station outputs, positions in the scheme's order.

    Attributes
    ----------
    outputs : ndarray[P, 3]
        Averaged output of each accelerometer in each position [output units].
    n : ndarray[P] or None
        Samples averaged per position.
    std : ndarray[P, 3] or None
        Standard deviation of the samples of each position.
    se : ndarray[P, 3] or None
        Standard error of each position's mean (std/√n, or from the Allan deviation).
    se_dof : ndarray[P] or None
        Degrees of freedom of ``se``: n − 1, or for the Allan deviation at τ the number of
        whole τ intervals in the position less one.
    time : tuple of P (str or None)
    lines : tuple of str
        The unit's rows as they were read (with the header first), for the certificate.
    layout : {'per-position', 'time-series'}
    """

    outputs: np.ndarray
    n: np.ndarray | None = None
    std: np.ndarray | None = None
    se: np.ndarray | None = None
    time: tuple = ()
    lines: tuple = field(default=(), repr=False)
    layout: str = "per-position"
    se_dof: np.ndarray | None = None
    noise: dict | None = None
    """From a time series: the pooled Allan deviation per accelerometer and the noise terms
    read from it (:func:`noise_terms`); None for averaged rows."""
    temperature: np.ndarray | None = None
    """Each position's temperature [°C] (the mean of its samples), None without the column."""
    item: str | None = None
    """The unit's serial when this is one run of a calibration at several temperatures (the
    run's own serial is ``<item>@<mean °C>C``), else None."""


def _position_index(path, line, text: str, codes: tuple[str, ...], used: dict) -> int:
    """The scheme index (0-based) a row's ``position`` names: a number 1 … P or a code."""
    P = len(codes)
    t = text.strip()
    if t and (t[0].isdigit() or t[0] in "+-."):
        pos = _number(path, line, "position", t)
        if not pos.is_integer() or not 1 <= pos <= P:
            raise InputError(
                f"{path}, line {line}, column position: {text!r}; allowed 1 to {P} (the "
                "scheme's positions) or a position code"
            )
        return int(pos) - 1
    code = t.upper()
    if code not in all_right_handed():
        raise InputError(
            f"{path}, line {line}, column position: {text!r} is not a position code; a code is "
            "three letters of U D N S E W naming where body x, y, z point (right-handed, e.g. "
            "UNW), or give the position's number 1 to " + str(P)
        )
    where = [k for k, c in enumerate(codes) if c == code]
    if not where:
        raise InputError(
            f"{path}, line {line}, column position: {code} is not a position of the scheme "
            f"({', '.join(codes)})"
        )
    k = used.get(code, 0)
    if k >= len(where):
        raise InputError(
            f"{path}, line {line}, column position: {code} is listed more often than the scheme "
            f"holds it ({len(where)}×)"
        )
    used[code] = k + 1
    return where[k]


def output_limit(nominal_out) -> float:
    """The largest output magnitude read as a measurement: a million times
    the largest output the nominal unit gives at 1 g (|k0| + Σ|K row|). Beyond it a value is a
    typo, an overflow or another instrument's file.

    Parameters
    ----------
    nominal_out : ndarray[12]
        The nominal coefficients in the output form.

    Returns
    -------
    float
        The limit [output units].
    """
    k0, K = to_matrices(np.abs(np.asarray(nominal_out, dtype=float)))
    return 1e6 * float(np.max(k0 + K.sum(axis=1)))


def _time_stamp(path, line, text: str) -> str | None:
    """The ``time`` cell: empty, or an ISO 8601 time stamp (checked, kept as written)."""
    if not text:
        return None
    try:
        _dt.datetime.fromisoformat(text)
    except ValueError:
        raise InputError(
            f"{path}, line {line}, column time: {text[:40]!r} is not a time; give an ISO 8601 "
            "time stamp (2026-12-10T08:00:00+00:00) or leave the cell empty"
        ) from None
    return text


def _layout(path, header: list[str]) -> str:
    """The raw file's layout from its header, ``'per-position'`` or ``'time-series'``; its
    columns checked (one-line :class:`InputError` naming the missing or unknown ones).
    """
    cols = set(header)
    required: tuple[str, ...]
    allowed: tuple[str, ...]
    if "t" in cols:
        layout, required, allowed = "time-series", SERIES, (*SERIES, "temperature", *POOL_COLUMNS)
    else:
        layout, required = "per-position", PER_POSITION
        allowed = PER_POSITION + OPTIONAL + POOL_COLUMNS
    missing = [c for c in required if c not in cols]
    extra = [c for c in header if c not in allowed]
    if missing or extra:
        raise InputError(
            f"{path}, line 1: columns must be {', '.join(PER_POSITION)} (optionally "
            f"{', '.join(OPTIONAL + POOL_COLUMNS)}) or, for a time series, {', '.join(SERIES)} "
            "(optionally temperature, table, session)"
            + (f"; missing {', '.join(missing)}" if missing else "")
            + (f"; unknown {', '.join(extra)}" if extra else "")
        )
    if layout == "per-position":
        have_std = [c for c in STD if c in cols]
        if have_std and len(have_std) != 3:
            raise InputError(
                f"{path}, line 1: std columns must be all of std_x, std_y, std_z or none (found "
                f"{', '.join(have_std)})"
            )
        if have_std and "n" not in cols:
            raise InputError(
                f"{path}, line 1: std_x, std_y, std_z need the column n (samples averaged per "
                "position) for the standard error of each position's mean"
            )
    return layout


def _position_entry(path, line: int, row: dict, cols: set, output) -> dict:
    """One per-position row's entry: its line, outputs (``output`` checks each), and where
    the file has them the samples averaged ``n``, the standard deviations and the time.
    """
    entry = {"line": line, "out": [output(line, c, row[c]) for c in OUT]}
    if "n" in cols:
        n = _number(path, line, "n", row["n"])
        if not n.is_integer() or n < 1:
            raise InputError(
                f"{path}, line {line}, column n: {row['n']!r}; allowed a whole number >= 1"
            )
        entry["n"] = int(n)
        if "std_x" in cols:
            std = [_number(path, line, c, row[c]) for c in STD]
            bad = next((c for c, s in zip(STD, std, strict=True) if s < 0), None)
            if bad:
                raise InputError(f"{path}, line {line}, column {bad}: a standard deviation < 0")
            zero = next((c for c, s in zip(STD, std, strict=True) if s == 0), None)
            if zero:
                raise InputError(f"{path}, line {line}, column {zero}: {ZERO_SPREAD}")
            if int(n) < 2:
                raise InputError(
                    f"{path}, line {line}, column n: n = 1 with std columns; a standard "
                    "deviation needs n >= 2 samples"
                )
            entry["std"] = std
    entry["time"] = _time_stamp(path, line, row.get("time", ""))
    return entry


def _assemble(path, units: dict, codes, layout: str, cols: set, stems: dict) -> dict:
    """The units' :class:`StationData` from their parsed rows: each run complete (every
    position), a run per temperature named ``serial@T`` where a unit has several.
    """
    out: dict[str, StationData] = {}
    P = len(codes)
    for serial, u in units.items():
        several = len(u["runs"]) > 1
        names: dict[str, int] = {}
        for k, run in enumerate(u["runs"]):
            gaps = [f"{q + 1} ({codes[q]})" for q in range(P) if q not in run["rows"]]
            if gaps:
                which = f"unit {serial!r}" + (f", run {k + 1} (at the temperatures of its rows)"
                                              if several else "")  # fmt: skip
                raise InputError(
                    f"{path}: {which} has no outputs for position(s) {', '.join(gaps)}; the "
                    f"scheme has {P} positions"
                )
            d = _station_data(path, serial, run, P, layout, cols)
            if not several:
                out[serial] = d
                continue
            assert d.temperature is not None
            mean = float(np.mean(d.temperature))
            name = f"{serial}{RUN_MARK}{mean:.1f}C"
            if name in names:
                raise InputError(
                    f"{path}: unit {serial!r}: runs {names[name] + 1} and {k + 1} are both at "
                    f"{mean:.1f} °C; a calibration at several temperatures repeats the scheme "
                    "at different temperatures"
                )
            names[name] = k
            check_serial(f"{path}: unit {serial!r}, run {k + 1}", name, stems)
            out[name] = replace(d, item=serial)
    return out


def read_station(
    path,
    codes: tuple[str, ...],
    serials: list[str] | None = None,
    other_name: str = "",
    limit: float | None = None,
) -> dict[str, StationData]:
    """Every unit's station outputs, in the order the units first appear.

    Parameters
    ----------
    path : path or :class:`~mcal.io.measured.Source`
    codes : tuple of P str
        The scheme's position codes, in order.
    serials : list of str, optional
        Allowed serials (those of a measured file, named ``other_name`` in messages).
    limit : float, optional
        The largest output magnitude accepted (:func:`output_limit`) [output units].
    """

    def output(line, column, text) -> float:
        v = _number(path, line, column, text)
        if limit is not None and abs(v) > limit:
            raise InputError(
                f"{path}, line {line}, column {column}: {v:g} is not a plausible output of this "
                f"unit (the config's nominal coefficients give at most {limit / 1e6:.6g} at "
                f"1 g; accepted up to ±{limit:.3g})"
            )
        return v

    header, rows = _iter_rows(path, "raw outputs")
    cols = set(header)
    layout = _layout(path, header)
    header_line = ",".join(header)
    have_temp = "temperature" in cols
    units: dict[str, dict] = {}
    stems: dict[str, str] = {}
    for line, row in rows:
        serial = row["unit"]
        if serial not in units:
            check_serial(f"{path}, line {line}, column unit", serial, stems)
        if serials is not None and serial not in serials:
            raise InputError(f"{path}, line {line}, column unit: {serial!r} is not in {other_name}")
        u = units.setdefault(serial, {"runs": [], "seen": {}, "lines": [header_line]})
        u["lines"].append(",".join(row[h] for h in header))
        temp = _number(path, line, "temperature", row["temperature"]) if have_temp else None
        if layout == "time-series":
            p = _position_index(path, line, row["position"], codes, {})
            if (
                row["position"].strip().upper() in codes
                and codes.count(row["position"].strip().upper()) > 1
            ):
                raise InputError(
                    f"{path}, line {line}, column position: {row['position']} occurs "
                    f"{codes.count(row['position'].strip().upper())}× in the scheme; a time "
                    "series names its positions by number"
                )
            t = _number(path, line, "t", row["t"])
            vals = [output(line, c, row[c]) for c in OUT]
            if not u["runs"]:
                u["runs"].append({"rows": {}, "used": {}, "lines": [header_line]})
            u["runs"][0]["lines"].append(u["lines"][-1])
            u["runs"][0]["rows"].setdefault(p, []).append((t, vals, line, temp))
            continue
        # With a temperature column the k-th occurrence of a position is in the k-th run.
        key = row["position"].strip().upper()
        seen = u["seen"].get(key, 0)
        u["seen"][key] = seen + 1
        k = seen // (codes.count(key) if key in codes else 1) if have_temp else 0
        while len(u["runs"]) <= k:
            u["runs"].append({"rows": {}, "used": {}, "lines": [header_line]})
        run = u["runs"][k]
        run["lines"].append(u["lines"][-1])
        p = _position_index(path, line, row["position"], codes, run["used"])
        if p in run["rows"]:
            raise InputError(
                f"{path}, line {line}, column position: position {p + 1} ({codes[p]}) of "
                f"{serial!r} is listed twice (first on line {run['rows'][p]['line']}); a "
                "calibration at several temperatures needs the temperature column"
            )
        entry = _position_entry(path, line, row, cols, output)
        entry["temperature"] = temp
        run["rows"][p] = entry
    return _assemble(path, units, codes, layout, cols, stems)


def _station_data(path, serial: str, run: dict, P: int, layout: str, cols) -> StationData:
    """One run's :class:`StationData` from its rows (the per-position or time-series layout)."""
    lines = tuple(run["lines"])
    if layout == "time-series":
        return _averaged(path, serial, run["rows"], P, lines)
    rs = [run["rows"][k] for k in range(P)]
    n_arr = np.array([r["n"] for r in rs], dtype=float) if "n" in cols else None
    std_arr = np.array([r["std"] for r in rs]) if "std_x" in cols else None
    se = None
    if std_arr is not None and n_arr is not None:
        se = std_arr / np.sqrt(n_arr)[:, None]
    return StationData(
        outputs=np.array([r["out"] for r in rs]),
        n=n_arr,
        std=std_arr,
        se=se,
        time=tuple(r["time"] for r in rs),
        lines=lines,
        se_dof=n_arr - 1.0 if se is not None and n_arr is not None else None,
        temperature=None
        if "temperature" not in cols
        else np.array([r["temperature"] for r in rs], dtype=float),
    )


def _averaged(path, serial: str, rows: dict, P: int, lines: tuple) -> StationData:
    outputs = np.empty((P, 3))
    std = np.empty((P, 3))
    se = np.empty((P, 3))
    n = np.empty(P)
    se_dof = np.empty(P)
    time = []
    series: list[np.ndarray] = []
    rates: list[float] = []
    for p in range(P):
        samples = sorted(rows[p], key=lambda r: r[0])
        if len(samples) < 2:
            raise InputError(
                f"{path}, line {samples[0][2]}: unit {serial!r}, position {p + 1} has one "
                "sample; a time series needs at least 2 per position (8 or more for the Allan "
                "deviation)"
            )
        t = np.array([s[0] for s in samples])
        x = np.array([s[1] for s in samples])
        dt = np.diff(t)
        if np.any(dt <= 0):
            k = int(np.flatnonzero(dt <= 0)[0]) + 1
            raise InputError(
                f"{path}, line {samples[k][2]}, column t: time {t[k]:g} of unit {serial!r}, "
                f"position {p + 1} repeats an earlier sample's time"
            )
        rate = 1.0 / float(np.median(dt))
        outputs[p] = x.mean(axis=0)
        std[p] = x.std(axis=0, ddof=1)
        if np.any(std[p] == 0):
            a = int(np.flatnonzero(std[p] == 0)[0])
            raise InputError(
                f"{path}, line {samples[0][2]}: unit {serial!r}, position {p + 1}, {OUT[a]}: "
                f"all {len(x)} samples are equal; {ZERO_SPREAD}"
            )
        n[p] = len(x)
        for a in range(3):
            if len(x) >= 16:
                se[p, a] = allan_standard_error(x[:, a], rate)
            else:
                se[p, a] = std[p, a] / math.sqrt(len(x))
        se_dof[p] = max(len(x) // octave(len(x)) - 1, 1) if len(x) >= 16 else len(x) - 1
        time.append(f"t = {t[0]:g} … {t[-1]:g} s")
        series.append(x)
        rates.append(rate)
    temps = [[s[3] for s in rows[p] if s[3] is not None] for p in range(P)]
    temperature = np.array([np.mean(t) for t in temps]) if all(temps) else None
    noise = None
    if min(len(x) for x in series) >= 16:
        rate = float(np.median(rates))
        noise = {}
        for a, axis in enumerate("xyz"):
            taus, adev = pooled_adev([x[:, a] for x in series], rate)
            noise[axis] = noise_terms(taus, adev)
    return StationData(
        outputs, n, std, se, tuple(time), lines, "time-series", se_dof, noise, temperature
    )


def raw_outputs(
    path,
    codes: tuple[str, ...],
    serials: list[str] | None = None,
    other_name: str = "",
    limit: float | None = None,
) -> dict[str, np.ndarray]:
    """The averaged outputs per unit of a raw-outputs file (what attribution
    uses): :func:`read_station` without the per-position detail.

    Parameters
    ----------
    path, codes, serials, other_name, limit
        As :func:`read_station`.

    Returns
    -------
    dict of str to ndarray[P, 3]
        Per serial, each position's mean output of x, y, z [output units].
    """
    stations = read_station(path, codes, serials, other_name, limit)
    return {s: d.outputs for s, d in stations.items()}


__all__ = [
    "Source",
    "StationData",
    "allan_standard_error",
    "noise_terms",
    "pooled_adev",
    "output_limit",
    "raw_outputs",
    "read_station",
]
