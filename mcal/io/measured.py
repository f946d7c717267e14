"""Reading measured coefficients for ``mcal infer`` (the station's raw outputs: :mod:`.station`).

Measured file: CSV with a ``unit`` column (serial) and one column per coefficient name
(k0_x … E_zy) in the config's ``unit.form``; an optional ``form`` column, if present, must
name that form. Optional ``table`` and ``session`` columns (:data:`POOL_COLUMNS`, in this file
or the raw outputs') say which units shared a turntable's levelling: ``mcal infer`` pools them
(:func:`pool_labels`).

Every problem is one :class:`~mcal.errors.InputError` line naming the file, the line and the
column.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..physics.coefficients import COEFFICIENTS, convert
from .text import SERIAL_MAX, check_serial, restore, text_problem


class Source:
    """A DataFrame given to the Python API, read as the CSV
    file it would be written as (line 1 the header): the same checks and messages as for a file.

    Parameters
    ----------
    df : pandas.DataFrame
        The table.
    name : str
        Its name in messages.

    Raises
    ------
    InputError
        An empty table.
    """

    def __init__(self, df, name: str):
        if df is None or len(df) == 0:
            raise InputError(f"{name}: the table is empty; expected one row per unit")
        self.text = df.to_csv(index=False, float_format="%.17g")
        self.name = name

    def __str__(self) -> str:
        """The source as a user names it (its path, or a description of the frame)."""
        return self.name


def as_source(x, name: str):
    """What the readers take: a path for a file, a :class:`Source` for a
    DataFrame.

    Parameters
    ----------
    x : str, Path or pandas.DataFrame
        The input.
    name : str
        The DataFrame's name in messages.

    Returns
    -------
    str, Path or Source
    """
    import pandas as pd

    return Source(x, name) if isinstance(x, pd.DataFrame) else Path(x)


def _rows(path, what: str) -> tuple[list[str], list[tuple[int, dict]]]:
    """(header, [(file line number, {column: text})]) of a CSV file, or of a DataFrame
    (``path`` a :class:`Source`: it is parsed as the CSV it would be written as).
    """
    header, rows = _iter_rows(path, what)
    return header, list(rows)


def _iter_rows(path, what: str):
    """:func:`_rows` with the rows as an iterator, read as they are used (a station file of
    10 000 units is 240 000 rows: as dicts at once they were a quarter of the command's
    memory). The header is checked at once; an empty body raises when the rows run out.
    """
    if isinstance(path, Source):
        text = path.text
    else:
        if path.is_dir():
            raise InputError(f"{path}: a folder, not a {what} file (CSV)")
        if not path.is_file():
            raise InputError(f"{path}: no such {what} file")
        try:
            text = path.read_text(encoding="utf-8-sig")
        except UnicodeDecodeError as e:
            raise InputError(f"{path}: not UTF-8 text (byte {e.start})") from None
    # (file line number, text) of the lines that are neither blank nor comments.
    kept = (
        (k, ln)
        for k, ln in enumerate(text.splitlines(), 1)
        if ln.strip() and not ln.lstrip().startswith("#")
    )
    first = next(kept, None)
    if first is None:
        raise InputError(f"{path}: the file is empty; expected a header line and one row per unit")
    header = [h.strip() for h in next(csv.reader([first[1]]))]

    def rows():
        n = 0
        for number, line in kept:
            values = next(csv.reader([line]))
            if len(values) != len(header):
                raise InputError(
                    f"{path}, line {number}: {len(values)} fields but the header has {len(header)}"
                )
            cells = (restore(v.strip()) for v in values)  # undo mcal's own CSV neutralising
            n += 1
            yield number, dict(zip(header, cells, strict=True))
        if not n:
            raise InputError(f"{path}: no data rows after the header")

    return header, rows()


def _number(path, line, column, text) -> float:
    try:
        v = float(text)
    except ValueError:
        raise InputError(
            f"{path}, line {line}, column {column}: {text!r} is not a number"
        ) from None
    if not math.isfinite(v):
        raise InputError(f"{path}, line {line}, column {column}: {text} is not a finite number")
    return v


def read_measured(
    path: str | Path,
    form: str,
    reference: np.ndarray | None = None,
    scale: np.ndarray | None = None,
) -> list[tuple[str, np.ndarray, int]]:
    """Read a measured-coefficients file (``mcal infer --measured``).

    ``reference`` and ``scale`` (per coefficient, e.g. changed_sigma) enable the check that the
    file is not in the other form: a row that is absurd in ``form`` but plausible in the other
    one is rejected.

    Parameters
    ----------
    path : str, Path or Source
        CSV with the columns ``unit``, k0_x … E_zy (and optionally form, table, session).
    form : {'output', 'normalised'}
        The form the coefficients are in (the config's ``unit.form``).
    reference : ndarray[12], optional
        The reference unit's coefficients in ``form``.
    scale : ndarray[12], optional
        A plausible change of each coefficient, in its unit.

    Returns
    -------
    list of (str, ndarray[12], int)
        Per row: the serial, the coefficients in ``form`` and the file's line number.

    Raises
    ------
    InputError
        One line naming the file, line and column: a missing or unknown column, a value that
        is not a finite number, a bad or repeated serial, a ``form`` cell other than the
        config's, a row plausible only in the other form.
    """
    path = path if isinstance(path, Source) else Path(path)
    header, rows = _rows(path, "measured")
    expected = ["unit", *COEFFICIENTS]
    missing = [c for c in expected if c not in header]
    extra = [c for c in header if c not in expected and c not in ("form", *POOL_COLUMNS)]
    if missing:
        raise InputError(
            f"{path}, line 1: missing column(s) {', '.join(missing)}; expected "
            "unit, k0_x ... E_zy (and optionally form, table, session)"
        )
    if extra:
        raise InputError(
            f"{path}, line 1: unknown column(s) {', '.join(extra)}; expected "
            "unit, k0_x ... E_zy (and optionally form, table, session)"
        )
    out: list = []
    seen: dict[str, int] = {}
    stems: dict[str, str] = {}
    other = "output" if form == "normalised" else "normalised"
    for line, row in rows:
        serial = row["unit"]
        check_serial(f"{path}, line {line}, column unit", serial, stems)
        if serial in seen:
            raise InputError(
                f"{path}, line {line}, column unit: serial {serial!r} is repeated "
                f"(first on line {seen[serial]})"
            )
        seen[serial] = line
        if "form" in row and row["form"] not in ("", form):
            raise InputError(
                f"{path}, line {line}, column form: {row['form']!r} but the config's unit.form "
                f"is {form!r}; convert the file or set unit.form: {row['form']}"
            )
        values = np.array([_number(path, line, c, row[c]) for c in COEFFICIENTS])
        if reference is not None and scale is not None:
            _check_form(path, line, values, form, other, reference, scale)
            _check_plausible(path, line, values, reference, scale)
        out.append((serial, values, line))
    return out


#: The columns that say which units shared one levelling of a turntable (``mcal infer
#: --pool-by``): the turntable's id and the session (a day, a shift: the table is not
#: re-levelled within it).
POOL_COLUMNS = ("table", "session")


def pool_columns(path) -> list[str]:
    """Which pooling columns a file has.

    Parameters
    ----------
    path : str, Path or Source
        A measured or raw-outputs file.

    Returns
    -------
    list of str
        Those of :data:`POOL_COLUMNS` (table, session) in its header.
    """
    header, _ = _iter_rows(path, "input")
    return [c for c in POOL_COLUMNS if c in header]


def pool_labels(path, columns: tuple[str, ...], what: str) -> dict[str, tuple[str, ...]]:
    """Each unit's values of the pooling columns, from a measured or
    raw-outputs file (a raw file has a row per position: every row of a unit must carry the same
    values).

    Parameters
    ----------
    path : str, Path or Source
        The file.
    columns : tuple of str
        The pooling columns.
    what : str
        The file's role in messages.

    Returns
    -------
    dict of str to tuple of str
        Serial to its values of ``columns``.

    Raises
    ------
    InputError
        One line for a missing column ("pooling columns missing"), an empty cell or a unit
        whose rows disagree.
    """
    header, rows = _iter_rows(path, what)
    missing = [c for c in columns if c not in header]
    if missing:
        raise InputError(
            f"{path}, line 1: pooling by {', '.join(columns)} needs the column(s) "
            f"{', '.join(missing)} (the turntable's id and the session of each unit); add "
            "them, or pool by the columns the file has (--pool-by), or --pool-by none"
        )
    out: dict[str, tuple[str, ...]] = {}
    first: dict[str, int] = {}
    for line, row in rows:
        values = tuple(row[c].strip() for c in columns)
        for c, v in zip(columns, values, strict=True):
            if not v:
                raise InputError(
                    f"{path}, line {line}, column {c}: empty; every unit needs its {c} to be "
                    "pooled (or --pool-by none)"
                )
            problem = text_problem(v, max_length=SERIAL_MAX)
            if problem:
                raise InputError(f"{path}, line {line}, column {c}: {v[:40]!r} {problem}")
        serial = row["unit"]
        if serial in out and out[serial] != values:
            raise InputError(
                f"{path}, line {line}: unit {serial!r} has {', '.join(columns)} = "
                f"{', '.join(values)} but {', '.join(out[serial])} on line {first[serial]}; a "
                "unit is measured in one session on one table"
            )
        out.setdefault(serial, values)
        first.setdefault(serial, line)
    return out


#: A measured coefficient this many changed-coefficient scales (the tolerance half-width by
#: default) from its reference is no measurement of this unit: a typo, another unit's file,
#: an overflow.
PLAUSIBLE_SCALES = 1e6


def _check_plausible(path, line, values, reference, scale) -> None:
    far = np.abs(values - reference) / scale
    if far.max() > PLAUSIBLE_SCALES:
        k = int(np.argmax(far))
        raise InputError(
            f"{path}, line {line}, column {COEFFICIENTS[k]}: {values[k]:g} is not a plausible "
            f"value: {far[k]:.3g} times inference.changed_sigma ({scale[k]:g}) from the "
            f"reference {reference[k]:g} (at most {PLAUSIBLE_SCALES:g})"
        )


def _check_form(path, line, values, form, other, reference, scale) -> None:
    """Reject a row that is implausible as ``form`` but plausible read as the other form."""
    as_is = np.abs(values - reference) / scale
    try:
        converted = convert(values, other, form)
    except (FloatingPointError, ZeroDivisionError):
        return
    as_other = np.abs(converted - reference) / scale
    if as_other.max() < 10 and as_is.max() > 100 * max(as_other.max(), 1.0):
        k = int(np.argmax(as_is))
        raise InputError(
            f"{path}, line {line}, column {COEFFICIENTS[k]}: {values[k]:g} looks like the "
            f"{other} form, but the config's unit.form is {form}; convert the file or set "
            f"unit.form: {other}"
        )
