"""Writing the results of ``mcal calibrate`` in one atomic step: calibration.json (the
summaries), calibration.parquet (each unit's covariance and residuals), coefficients.csv,
summary.csv, and (with the reports) certificate_<unit>.pdf, its Digital Calibration
Certificate certificate_<unit>.xml, and summary.pdf.
"""

from __future__ import annotations

import json
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from ..analysis.calibration.results import CalibrationFile
from .atomic import atomic_outputs
from .folder import OutputFolder
from .text import file_stem, safe_frame

#: What calibration.json leaves to calibration.parquet (pydantic's exclude).
PER_UNIT_ARRAYS = {
    "units": {"__all__": {"covariance": True, "residuals": {"values", "studentised"}}}
}


def arrays_table(units) -> pa.Table:
    """calibration.parquet: one row per unit with ``unit``, ``positions``
    (the scheme's codes), ``residuals`` [P][3] and ``studentised`` [P][3] (x, y, z; null where
    undefined) of the fit, and the 12 × 12 ``covariance`` of the coefficients (config form, in
    :data:`~mcal.physics.coefficients.COEFFICIENTS` order).

    Parameters
    ----------
    units : iterable of UnitCalibration
        The units.

    Returns
    -------
    pyarrow.Table
    """
    return pa.table(
        {
            "unit": pa.array([u.serial for u in units], pa.string()),
            "positions": pa.array([u.residuals.positions for u in units], pa.list_(pa.string())),
            "residuals": pa.array(
                [u.residuals.values for u in units], pa.list_(pa.list_(pa.float64()))
            ),
            "studentised": pa.array(
                [u.residuals.studentised for u in units], pa.list_(pa.list_(pa.float64()))
            ),
            "covariance": pa.array([u.covariance for u in units], pa.list_(pa.list_(pa.float64()))),
        }
    )


def write_json(file, path: Path) -> None:
    """Write calibration.json unit by unit (a 10 000-unit file is 126 MB of
    text: as one string, and its UTF-8 copy, it was the command's largest allocation): the same
    document as ``file.model_dump_json(indent=2, exclude=PER_UNIT_ARRAYS)``.

    Parameters
    ----------
    file : CalibrationFile
        calibration.json's content.
    path : Path
        Where to write.
    """
    head = file.model_dump_json(indent=2, exclude={"units"})
    assert head.endswith("\n}")  # indent=2: the closing brace on a line of its own
    unit_arrays = PER_UNIT_ARRAYS["units"]["__all__"]
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(head[:-2] + ',\n  "units": {')
        for k, (serial, unit) in enumerate(file.units.items()):
            body = unit.model_dump_json(indent=2, exclude=unit_arrays).replace("\n", "\n    ")
            fh.write(("," if k else "") + "\n    " + json.dumps(serial) + ": " + body)
        fh.write("\n  }\n}\n" if file.units else "}\n}\n")


def write_calibration(
    result,
    folder: OutputFolder | str | Path,
    certificates: dict[str, bytes] | None = None,
    summary_pdf=None,
    invalid: dict[str, bytes] | None = None,
    dccs: dict[str, bytes] | None = None,
):
    """Write a calibration run's folder atomically, with its manifest.
    The serials were checked as they were read (one file name each, :mod:`mcal.io.text`); the
    CSV files' text cells are neutralised against spreadsheet formulas.

    Parameters
    ----------
    result : CalibrationResult
        The run (:func:`mcal.calibrate`).
    folder : OutputFolder, str or Path
        The output folder (claimed, or a path claimed here).
    certificates : dict of str to bytes, optional
        Serial to ``certificate_<unit>.pdf`` (valid units only).
    summary_pdf : bytes, optional
        summary.pdf.
    invalid : dict of str to bytes, optional
        Serial to the "measurement not valid" report, ``invalid_<unit>.pdf``.
    dccs : dict of str to bytes, optional
        Serial to the valid unit's Digital Calibration Certificate, ``certificate_<unit>.xml``.

    Returns
    -------
    Outputs
        :class:`~mcal.io.atomic.Outputs`: written, removed and foreign files.
    """
    run = {
        "command": "calibrate",
        "name": result.file.name,
        "config_sha256": result.file.config_sha256,
    }
    with atomic_outputs(folder, run) as temp:
        # pydantic's serialiser (fast for a fleet); the models hold no inf or nan. The per-unit
        # arrays (covariance, residuals per position) go to calibration.parquet instead.
        write_json(result.file, temp("calibration.json"))
        pq.write_table(arrays_table(result.units), temp("calibration.parquet"))
        safe_frame(result.coefficients_frame()).to_csv(
            temp("coefficients.csv"), index=False, float_format="%.17g"
        )
        safe_frame(result.summary_frame()).to_csv(
            temp("summary.csv"), index=False, float_format="%.10g"
        )
        if certificates is not None:
            for u in result.units:
                if u.valid:
                    pdf = certificates[u.serial]
                    temp(f"certificate_{file_stem(u.serial)}.pdf").write_bytes(pdf)
        if dccs is not None:
            for u in result.units:
                if u.valid:
                    temp(f"certificate_{file_stem(u.serial)}.xml").write_bytes(dccs[u.serial])
        if invalid is not None:
            for u in result.units:
                if not u.valid:
                    temp(f"invalid_{file_stem(u.serial)}.pdf").write_bytes(invalid[u.serial])
        if summary_pdf is not None:
            temp("summary.pdf").write_bytes(summary_pdf)
    return temp


def read_calibration(folder: str | Path):
    """Read a ``mcal calibrate`` results folder back.

    Parameters
    ----------
    folder : str or Path
        The folder ``mcal calibrate`` wrote.

    Returns
    -------
    CalibrationFile
        calibration.json (:class:`~mcal.analysis.calibration.results.CalibrationFile`), each
        unit's covariance and residuals from calibration.parquet.

    Raises
    ------
    FileNotFoundError
        calibration.json or calibration.parquet is missing.
    pydantic.ValidationError
        calibration.json is not one this mcal reads.
    """
    folder = Path(folder)
    data = json.loads((folder / "calibration.json").read_text(encoding="utf-8"))
    for row in pq.read_table(folder / "calibration.parquet").to_pylist():
        unit = data["units"][row["unit"]]
        unit["covariance"] = row["covariance"]
        unit["residuals"]["values"] = row["residuals"]
        unit["residuals"]["studentised"] = row["studentised"]
    return CalibrationFile.model_validate(data)
