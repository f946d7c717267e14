"""User text at the file edge: serials as file names, and CSV cells a spreadsheet will not
run as formulas.

Serials come from the measured and raw files (the ``unit`` column) and the config
(``unit.serial``). Each is one line of at most :data:`~mcal.specbase.SERIAL_MAX` characters
without control characters, and two serials of one file must not name the same output file
(``acceptance_<stem>.pdf``): both are checked as the file is read, before any computation.

CSV cells (OWASP, "CSV injection"): a text cell that begins with ``=``, ``+``, ``-``, ``@``,
a tab or a carriage return is written with a leading ``'``, so that a spreadsheet shows it as
text instead of evaluating it; numbers stay numbers (a negative number is not text). mcal's
readers take the ``'`` off again, so ``coefficients.csv`` still chains into ``mcal infer``.
"""

from __future__ import annotations

import pandas as pd

from ..errors import InputError
from ..specbase import SERIAL_MAX, file_stem, text_problem

#: The first characters a spreadsheet reads as the start of a formula.
FORMULA_START = ("=", "+", "-", "@", "\t", "\r")


def check_serial(where: str, serial: str, stems: dict[str, str]) -> None:
    """Check a serial that names files, against the serials read before.

    Parameters
    ----------
    where : str
        The file, line and column, for the message.
    serial : str
        The serial.
    stems : dict of str to str
        File stem to serial of the serials read before (updated).

    Raises
    ------
    InputError
        One line: the serial is empty, holds a control character or is too long
        (:func:`mcal.specbase.text_problem`), or gives another serial's file name.
    """
    if not serial:
        raise InputError(f"{where}: empty serial")
    problem = text_problem(serial, max_length=SERIAL_MAX)
    if problem:
        raise InputError(f"{where}: the serial {serial[:40]!r} {problem}")
    stem = file_stem(serial)
    other = stems.get(stem)
    if other is not None and other != serial:
        raise InputError(
            f"{where}: serials {other!r} and {serial!r} give the same file name {stem!r}; "
            "make them differ in letters or digits"
        )
    stems[stem] = serial


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def neutralise(cell):
    """A CSV cell as it is written: text that a spreadsheet would run as a
    formula (it begins with = + - @, a tab or a carriage return, and is not a number) gets a
    leading ``'``; everything else is unchanged.

    Parameters
    ----------
    cell : object
        The cell's value.

    Returns
    -------
    object
        The cell, neutralised where it is such text.

    References
    ----------
    OWASP, CSV injection.
    """
    if isinstance(cell, str) and cell.startswith(FORMULA_START) and not _is_number(cell):
        return "'" + cell
    return cell


def restore(cell: str) -> str:
    """The inverse of :func:`neutralise`, for a cell read back.

    Parameters
    ----------
    cell : str
        The cell as written.

    Returns
    -------
    str
    """
    if cell.startswith("'") and cell[1:].startswith(FORMULA_START):
        return cell[1:]
    return cell


def safe_frame(frame: pd.DataFrame) -> pd.DataFrame:
    """A frame with every text cell neutralised (:func:`neutralise`; numeric
    columns untouched).

    Parameters
    ----------
    frame : pandas.DataFrame

    Returns
    -------
    pandas.DataFrame
        A copy.
    """
    out = frame.copy()
    for column in out.columns:
        kind = out[column].dtype
        if pd.api.types.is_object_dtype(kind) or pd.api.types.is_string_dtype(kind):
            out[column] = out[column].map(neutralise)
    return out


__all__ = ["FORMULA_START", "check_serial", "file_stem", "neutralise", "restore", "safe_frame"]
