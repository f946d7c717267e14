"""The calibration certificate of one unit (ISO/IEC 17025:2017 §7.8) as an archival PDF/A-3b,
with the unit's calibration.json entry, the resolved config and the unit's raw input rows
attached as associated files; and the fleet summary of ``mcal calibrate``.
"""

from __future__ import annotations

import json

import numpy as np

from .._version import __version__
from ..analysis.attribution.wording import stated
from ..analysis.calibration.checks import RESIDUAL_KINDS
from ..analysis.calibration.results import LAB_ITEMS, NOT_STATED, unit_outcome
from ..config import resolve
from ..physics.coefficients import COEFFICIENTS, GROUPS
from ..specbase import file_stem
from . import format as fmt
from . import plots
from .dcc import dcc_xml
from .render import issued_now, render, svg_data_url
from .statements import conformity_words, gravity_words

VARIANT = "pdf/a-3b"
STATEMENT_WORDS = {
    "accept": "meets",
    "pass": "meets (pass)",
    "conditional pass": "conditional pass",
    "conditional fail": "conditional fail",
    "reject": "does not meet",
    "fail": "does not meet (fail)",
}


#: ISO/IEC 17025:2017 §7.8.2.1 and §7.8.4.1: each item a calibration certificate carries, the
#: lab-section keys that give it (none: mcal writes it) and where this certificate has it.
CONTENTS = (
    ("7.8.2.1 a", "a title", (), "the heading “Calibration certificate”"),
    ("7.8.2.1 b", "the laboratory's name and address", ("name", "address"), "section 1"),
    ("7.8.2.1 c", "the location of the laboratory activities", ("location",), "section 1"),
    ("7.8.2.1 d", "unique identification on each page, and of the end", (),
     "the certificate number in every page's header and footer; “page n of N”; the end mark"),
    ("7.8.2.1 e", "the customer's name and contact information",
     ("customer", "customer_address"), "section 1"),
    ("7.8.2.1 f", "the method used", (), "section 2 (and lab.method)"),
    ("7.8.2.1 g", "the item: description, identification, condition", ("item", "condition"),
     "the cover (serial) and section 1"),
    ("7.8.2.1 h", "the date of receipt of the item (and of sampling)", ("received",),
     "section 1"),
    ("7.8.2.1 i", "the date(s) of the calibration", ("measured",), "section 1"),
    ("7.8.2.1 j", "the date of issue", (), "the cover and every page's footer"),
    ("7.8.2.1 k", "the sampling plan and method", ("sampling",), "section 1"),
    ("7.8.2.1 l", "that the results relate only to the item calibrated", (),
     "the note under the cover"),
    ("7.8.2.1 m", "the results with their units", (), "section 3"),
    ("7.8.2.1 n", "additions to, deviations or exclusions from the method", ("deviations",),
     "section 1"),
    ("7.8.2.1 o", "the person(s) authorising the certificate", ("authorised_by",),
     "section 8"),
    ("7.8.2.1 p", "results from external providers, identified", ("external_providers",),
     "section 1"),
    ("7.8.4.1 a", "the measurement uncertainty, in the measurand's unit", (),
     "section 3 (U) and section 5 (the budget)"),
    ("7.8.4.1 b", "the conditions (environmental) of the calibration", ("environment",),
     "section 1"),
    ("7.8.4.1 c", "how the results are metrologically traceable", (),
     "section 1 and section 5 (each line's reference standard)"),
    ("7.8.4.1 d", "results before and after any adjustment or repair", ("adjustment",),
     "section 1"),
    ("7.8.4.1 e", "a statement of conformity with the specification", (),
     "section 4, with the decision rule"),
    ("7.8.4.1 f", "opinions and interpretations", (),
     "section 4: the attribution of a failure, where one was made (an opinion, §7.8.7)"),
)  # fmt: skip


def contents_rows(lab: dict) -> list[dict]:
    """The certificate's ISO/IEC 17025:2017 §7.8.2.1 / §7.8.4.1 contents
    list (the assessor's checklist).

    Parameters
    ----------
    lab : dict
        The lab section's items, as stated (config and ``--lab``).

    Returns
    -------
    list of dict
        Per item: clause, item, where it is on the certificate and which of its lab items are
        not stated.
    """
    rows = []
    for clause, item, keys, where in CONTENTS:
        missing = [k for k in keys if not lab.get(k)]
        rows.append(
            {
                "clause": clause,
                "item": item,
                "where": where,
                "missing": ", ".join(f"lab.{k}" for k in missing),
            }
        )
    return rows


def _lab_rows(lab: dict, traceability: str = "") -> list[dict]:
    rows = []
    for key, label in LAB_ITEMS:
        value = lab.get(key)
        if key == "traceability" and traceability:  # the lab's words and the budget's standards
            rows.append({"label": label, "value": traceability, "missing": not value})
            continue
        rows.append({"label": label, "value": value or NOT_STATED, "missing": not value})
    return rows


def _result_rows(unit) -> list[dict]:
    rows = []
    for n in COEFFICIENTS:
        c = unit.coefficients[n]
        value, U = fmt.result(c.value, c.U)  # GUM 7.2.6, ILAC-P14: U up to 2 digits

        rows.append(
            {
                "name": n,
                "unit": c.unit,
                "value": value,
                "U": U + (" (CMC)" if c.cmc_floor else ""),
                # the nominal and the limits to the value's decimal place
                "nominal": "—" if c.nominal is None else fmt.result(c.nominal, c.U)[0],
                "limits": fmt.limits(c.lower, c.upper, c.U),
                "k": f"{c.k:.2f}",
                "dof": "∞" if c.dof_eff is None else f"{c.dof_eff:.1f}",
                "tolerance": c.tolerance or "not checked",
                "p_c": fmt.bounded_percent(c.p_c),
                "tur": "—" if c.tur is None else f"{c.tur:.2g}",
                "statement": "—" if c.statement is None else STATEMENT_WORDS[c.statement],
                "failed": c.statement in ("reject", "fail"),
                "g8": conformity_words(c, unit.decision.rule) if unit.decision else None,
            }
        )
    return rows


def _term_rows(unit) -> list[dict]:
    """The fitted IEEE 1293 terms, rounded like the coefficients (GUM 7.2.6)."""
    rows = []
    for n, t in (unit.terms or {}).items():
        value, U = fmt.result(t.value, t.U)
        rows.append(
            {
                "name": n,
                "words": t.words,
                "unit": t.unit,
                "value": value,
                "U": U,
                "k": f"{t.k:.2f}",
                "dof": "∞" if t.dof_eff is None else f"{t.dof_eff:.1f}",
            }
        )
    return rows


def _budget_rows(unit) -> tuple[list[dict], list[dict]]:
    heads = [
        {
            "source": b.source,
            "short": b.short,
            "type": b.type,
            "combined": b.combined,
            "note": b.note,
            "reference": b.reference,
        }
        for b in unit.budget
    ]
    rows = []
    for n, c in [*((n, unit.coefficients[n]) for n in COEFFICIENTS), *(unit.terms or {}).items()]:
        rows.append(
            {
                "name": n,
                "cells": [fmt.sig(b.u[n], 3) for b in unit.budget],
                "u": fmt.sig(c.u, 3),
                "dof": "∞" if c.dof_eff is None else f"{c.dof_eff:.1f}",
            }
        )
    return heads, rows


def _temperature_context(unit, file) -> dict | None:
    """The unit's temperature model for its certificate (a run of a calibration at several
    temperatures), with the figure; None for a unit measured at one temperature.
    """
    model = file.temperature.get(unit.item) if unit.item else None
    if model is None:
        return None
    used = [s for s in model.runs if s not in model.excluded]
    points = {}
    for name in model.coefficients:
        T = np.array([model.runs[s] for s in used])
        v = np.array([file.units[s].coefficients[name].value for s in used])
        U = np.array([file.units[s].coefficients[name].U for s in used])
        points[name] = (T, v, U)
    rows = []
    for name, c in model.coefficients.items():
        at, U_at = fmt.result(c.at_reference, c.U_at_reference)
        slope, U_slope = fmt.result(c.slope, c.U_slope)
        quad = "—"
        if c.quadratic is not None and c.u_quadratic is not None:
            quad = " ± ".join(fmt.result(c.quadratic, c.k * c.u_quadratic))
        rows.append({"name": name, "unit": c.unit, "at": f"{at} ± {U_at}",
                     "slope": f"{slope} ± {U_slope}", "quad": quad, "model": c.model,
                     "k": f"{c.k:.2f}"})  # fmt: skip
    return {
        "model": model,
        "rows": rows,
        "figure": svg_data_url(plots.temperature_fit(model, points)),
        "runs": ", ".join(f"{s} ({t:.2f} °C)" for s, t in model.runs.items()),
    }


def _output_unit(file) -> str:
    """The outputs' unit, from a k1 of the file (output/g): what the Allan deviation is in."""
    unit = next(iter(file.units.values())).coefficients["k1_x"].unit
    return unit.split("/")[0]


def _largest_studentised(unit, codes) -> dict | None:
    """The largest |studentised residual| of the unit: value, position (1-based), code, axis;
    None where no position has one (too few degrees of freedom).
    """
    found = [
        (abs(t), t, p, a)
        for p, row in enumerate(unit.residuals.studentised)
        for a, t in zip("xyz", row, strict=True)
        if t is not None
    ]
    if not found:
        return None
    _, t, p, a = max(found, key=lambda f: f[0])  # the first of equals, in position order
    return {"t": f"{t:+.2f}", "position": p + 1, "code": codes[p], "axis": a}


def _residuals(unit, codes, residual_table: str) -> dict:
    """The certificate's residual section: the per-position table where a residual check
    warns or ``residual_table`` is 'always', else the largest studentised residual alone.
    """
    shown = residual_table == "always" or any(
        c.severity == "warning" and c.kind in RESIDUAL_KINDS for c in unit.checks
    )
    if not shown:
        return {"rows": None, "largest": _largest_studentised(unit, codes)}
    rows = [
        {
            "position": p + 1,
            "code": codes[p],
            "res": [fmt.sig(v, 3) for v in unit.residuals.values[p]],
            "t": ["—" if t is None else f"{t:+.2f}" for t in unit.residuals.studentised[p]],
        }
        for p in range(len(codes))
    ]
    return {"rows": rows, "largest": None}


def context(unit, file, residual_table: str = "auto") -> dict:
    """One unit's certificate's template context.

    Parameters
    ----------
    unit : UnitCalibration
        A valid unit's record.
    file : CalibrationFile
        calibration.json's content.
    residual_table : {'auto', 'always'}
        ``calibration.residual_table``: the per-position residual table only where a residual
        check warns (:data:`~mcal.analysis.calibration.checks.RESIDUAL_KINDS`), or on every
        certificate.

    Returns
    -------
    dict
        The template's variables (user text as it is: the template escapes it).
    """
    lab = file.lab
    heads, budget = _budget_rows(unit)
    residuals = _residuals(unit, file.scheme["codes"], residual_table)
    return {
        "title": "Calibration certificate",
        "u": unit,
        "file": file,
        "lab": lab,
        "lab_rows": _lab_rows(lab, file.traceability),
        "contents": contents_rows(lab),
        "issued": issued_now(),
        "results": _result_rows(unit),
        "term_results": _term_rows(unit),
        "temperature": _temperature_context(unit, file),
        "adev": None
        if not unit.noise
        else svg_data_url(plots.allan_deviation([(unit.serial, unit.noise)], _output_unit(file))),
        "gravity": gravity_words(file),
        "budget_heads": heads,
        "budget": budget,
        "residuals": residuals,
        "coverage_pct": f"{100 * file.coverage_probability:.2f} %",
        "warnings": [c for c in unit.checks if c.severity == "warning"],
        "infos": [c for c in unit.checks if c.severity != "warning"],
        "sig": fmt.sig,
        "stated": stated,  # a Monte Carlo probability, never printed as a certainty
    }


def render_certificate(unit, file, residual_table: str = "auto") -> str:
    """The certificate of one unit as HTML.

    Parameters
    ----------
    unit : UnitCalibration
        A valid unit's record.
    file : CalibrationFile
        calibration.json's content.
    residual_table : {'auto', 'always'}
        ``calibration.residual_table`` (:func:`context`).

    Returns
    -------
    str
        The HTML (user text as escaped element content).
    """
    return render("certificate.html", **context(unit, file, residual_table))


#: What to do about each kind of failed check (the "measurement not valid" report).
ADVICE = {
    "orientation": "check the order of the positions in the file against the run, or the "
    "table's position settings; measure again",
    "noise-level": "check the station (noise, drift, a loose mount) and the configured noise "
    "model; measure again",
    "implausible": "check the output unit, the axis columns and their signs in the file; "
    "measure again",
    "tilt-bound": "the outputs fit no tilted table: look for the outliers and mis-set "
    "positions above; measure again",
}


def invalid_context(unit, file, p_invalid: float) -> dict:
    """The template context of a unit's
    "measurement not valid" report.

    Parameters
    ----------
    unit : UnitCalibration
        The invalid unit's record.
    file : CalibrationFile
        calibration.json's content.
    p_invalid : float
        ``checks.p_invalid``.

    Returns
    -------
    dict
        The template's variables (user text as it is: the template escapes it).
    """
    return {
        "title": "Measurement not valid",
        "u": unit,
        "file": file,
        "lab": file.lab,
        "issued": issued_now(),
        "version": __version__,
        "failed": unit.invalid_checks,
        "others": [c for c in unit.checks if not c.invalidates and c.severity == "warning"],
        "advice": {
            k: ADVICE.get(k, "measure again once the cause is found")
            for k in {c.kind for c in unit.checks}
        },
        "p_invalid": f"{p_invalid:g}",
    }


def invalid_pdf_task(task) -> bytes:
    """A unit's "measurement not valid" report as PDF (a picklable
    task for worker processes).

    Parameters
    ----------
    task : tuple
        ``(unit, file, p_invalid)``: the invalid unit's record, calibration.json's content and
        ``checks.p_invalid``.

    Returns
    -------
    bytes
    """
    from .pdf import pdf_bytes  # WeasyPrint, loaded only when a PDF is made

    unit, file, p_invalid = task
    return pdf_bytes(render("invalid.html", **invalid_context(unit, file, p_invalid)))


def attachments(unit, file, config_yaml: str, lines: tuple, dcc: bytes | None = None) -> list:
    """The certificate's associated files (PDF/A-3b, AFRelationship Data
    and Source).

    Parameters
    ----------
    unit : UnitCalibration
        The unit's record.
    file : CalibrationFile
        calibration.json's content.
    config_yaml : str
        The resolved config.
    lines : tuple of str
        The unit's raw input rows, the header first.
    dcc : bytes, optional
        The unit's DCC XML where the caller has made it; else made here.

    Returns
    -------
    list of (name, bytes, description, relationship)
        The unit's results (calibration.json), the config, the raw rows and the DCC.
    """
    header = file.model_dump(mode="json", exclude={"units"})
    data = {**header, "units": {unit.serial: unit.model_dump(mode="json")}}
    return [
        (
            "calibration.json",
            (json.dumps(data, indent=2, ensure_ascii=False) + "\n").encode("utf-8"),
            f"mcal calibration results of unit {unit.serial} (calibration.json schema)",
            "Data",
        ),
        (
            "config.yaml",
            config_yaml.encode("utf-8"),
            "the resolved campaign configuration the results were computed with",
            "Source",
        ),
        (
            "raw.csv",
            ("\n".join(lines) + "\n").encode("utf-8"),
            f"the station's raw input rows of unit {unit.serial} (SHA-256 {unit.input_sha256})",
            "Source",
        ),
        (
            f"certificate_{file_stem(unit.serial)}.xml",
            dcc if dcc is not None else dcc_xml(unit, file),
            f"the Digital Calibration Certificate of unit {unit.serial} (PTB DCC 3.3.0, D-SI "
            "2.2.1): this certificate's results in machine-readable form",
            "Data",
        ),
    ]


def unit_file(unit, file):
    """calibration.json's content with only the units one certificate reads:
    the unit and the other runs of its item at other temperatures, so that a worker's task
    carries one unit's results, not the fleet's.

    Parameters
    ----------
    unit : UnitCalibration
        The unit.
    file : CalibrationFile
        The fleet's file.

    Returns
    -------
    CalibrationFile
    """
    model = file.temperature.get(unit.item) if unit.item else None
    keep = (unit.serial, *(model.runs if model is not None else ()))
    return file.model_copy(update={"units": {s: file.units[s] for s in keep if s in file.units}})


def certificate_pdf_task(task) -> bytes:
    """A unit's certificate as PDF/A-3b (a picklable task for worker
    processes).

    Parameters
    ----------
    task : tuple
        ``(unit, file, config_yaml, lines[, dcc[, residual_table]])`` (:func:`attachments`,
        :func:`context`); the DCC is made here where the task does not carry it (None), and
        the residual table is 'auto' where it is not given.

    Returns
    -------
    bytes
    """
    from .pdf import pdf_bytes  # WeasyPrint, loaded only when a PDF is made

    unit, file, config_yaml, lines, *rest = task
    dcc = rest[0] if rest else None
    residual_table = rest[1] if len(rest) > 1 else "auto"
    files = attachments(unit, file, config_yaml, lines, dcc)
    return pdf_bytes(render_certificate(unit, file, residual_table), VARIANT, files)


# --- the fleet summary -------------------------------------------------------------------------


def summary_context(file, units, limits) -> dict:
    """summary.pdf's template context.

    Parameters
    ----------
    file : CalibrationFile
        calibration.json's content.
    units : list of UnitCalibration
        The units, in the input's order.
    limits : (ndarray[12], ndarray[12])
        The campaign's tolerance limits (lower, upper), in the file's form.

    Returns
    -------
    dict
        The template's variables (user text as it is: the template escapes it).
    """
    decisions: dict[str, int] = {}
    verdicts: dict[str, int] = {}
    for u in units:
        key = unit_outcome(u)
        key = "measurement not valid (no certificate)" if key == "invalid" else key
        decisions[key] = decisions.get(key, 0) + 1
        v = u.verdict.verdict if u.verdict else "not attributed"
        verdicts[v] = verdicts.get(v, 0) + 1
    lower, upper = limits
    valid = [u for u in units if u.valid]  # a rejected fit's values are not results
    figures = {
        g: svg_data_url(plots.fleet_strip(valid, names, lower, upper, g))
        for g, names in GROUPS.items()
    }
    noisy = [(u.serial, u.noise) for u in units if u.noise]
    adev = svg_data_url(plots.allan_deviation(noisy, _output_unit(file))) if noisy else None
    rows = [
        {
            "serial": u.serial,
            "certificate": u.certificate_id or "none (not valid)",
            "statement": "measurement not valid" if u.decision is None else u.decision.statement,
            "conforms": u.decision is not None and u.decision.conforms,
            "failed": "—" if u.decision is None else ", ".join(u.decision.failed) or "—",
            "verdict": u.verdict.verdict if u.verdict else "—",
            "tilt": "—"
            if u.tilt.alpha is None or not u.valid
            else f"{u.tilt.alpha:+.1f}, {u.tilt.beta:+.1f}",
            "warnings": sum(c.severity == "warning" for c in u.checks),
        }
        for u in units
    ]
    return {
        "title": "Calibration summary",
        "campaign_line": f"{file.name} · {len(units)} unit(s)",
        "issued": issued_now(),
        "sha": file.config_sha256,
        "file": file,
        "decisions": decisions,
        "verdicts": verdicts,
        "rows": rows,
        "figures": figures,
        "adev": adev,
        "adev_units": len(noisy),
    }


def summary_pdf_task(task) -> bytes:
    """summary.pdf (a picklable task for worker processes).

    Parameters
    ----------
    task : tuple
        ``(file, units, limits)`` (:func:`summary_context`).

    Returns
    -------
    bytes
    """
    from .pdf import pdf_bytes  # WeasyPrint, loaded only when a PDF is made

    return pdf_bytes(render("calibration_summary.html", **summary_context(*task)))


#: The PDFs of ``mcal calibrate``, by kind: what :func:`report_task` makes of each.
REPORT_TASKS = {
    "certificate": certificate_pdf_task,
    "invalid": invalid_pdf_task,
    "summary": summary_pdf_task,
}


def report_tasks(
    result, config_yaml: str, p_invalid: float, dccs: dict[str, bytes]
) -> list[tuple[str, str, tuple]]:
    """Every PDF of a calibration run, the fleet summary first: on a pool,
    its figures are drawn while the other workers make certificates. Each certificate's task
    carries its own unit's results only (:func:`unit_file`) and its DCC, made once (the same XML
    is written beside the PDF and attached to it).

    Parameters
    ----------
    result : CalibrationResult
        The run (:func:`mcal.calibrate`).
    config_yaml : str
        The resolved config.
    p_invalid : float
        ``checks.p_invalid``, for the invalid units' reports.
    dccs : dict of str to bytes
        Each valid unit's DCC XML.

    Returns
    -------
    list of (str, str, tuple)
        ``(kind, serial, task)`` for :func:`report_task`.
    """
    file = result.file
    table = result.campaign.spec.calibration.residual_table
    jobs: list[tuple[str, str, tuple]] = [
        ("summary", "", (file, result.units, resolve.limits(result.campaign)))
    ]
    for u in result.units:
        slim = unit_file(u, file)
        if u.valid:
            lines = result.stations[u.serial].lines
            task = (u, slim, config_yaml, lines, dccs[u.serial], table)
            jobs.append(("certificate", u.serial, task))
        else:
            jobs.append(("invalid", u.serial, (u, slim, p_invalid)))
    return jobs


def report_task(job: tuple[str, str, tuple]) -> bytes:
    """One PDF of :func:`report_tasks` (a module-level function: it runs on
    worker processes).

    Parameters
    ----------
    job : (str, str, tuple)
        ``(kind, serial, task)``, kind a key of :data:`REPORT_TASKS`.

    Returns
    -------
    bytes
    """
    kind, _, task = job
    return REPORT_TASKS[kind](task)


__all__ = [
    "attachments",
    "conformity_words",
    "contents_rows",
    "certificate_pdf_task",
    "invalid_context",
    "invalid_pdf_task",
    "context",
    "render_certificate",
    "summary_context",
    "summary_pdf_task",
    "report_task",
    "report_tasks",
    "REPORT_TASKS",
    "unit_file",
]
