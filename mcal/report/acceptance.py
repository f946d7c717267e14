"""The acceptance report of one unit (``mcal infer``): the two questions with their
probabilities, the coefficients, the tilt, the fit check, the prior sensitivity, the decision
rule and a signature block. Reads only the typed verdict and its posterior samples.
"""

from __future__ import annotations

from ..analysis.attribution.results import UnitVerdict
from ..analysis.attribution.wording import (
    decision_rule,
    misfit_advice,
    pct,
    recommendation,
    warnings,
)
from . import format as fmt
from . import plots
from .render import issued_now, png_data_url, render

TITLE = "Accelerometer acceptance report"
VERDICT_TEXT = {
    "accept": "ACCEPT — every coefficient is within its tolerance",
    "suspect-turntable": "SUSPECT TURNTABLE — the table is out of level; the unit is fine",
    "reject-unit": "REJECT UNIT — the table is within spec; the unit has changed",
    "turntable-and-unit": "RE-LEVEL AND REJECT — the table is out of level and the unit fails "
    "even so",
    "inconclusive": "INCONCLUSIVE — the data do not decide",
}


def _rows(v: UnitVerdict) -> list[dict]:
    rows = []
    for name, c in v.coefficients.items():
        if c.measured_passes is None:
            result = "not checked"
        elif c.decision in ("conditional pass", "conditional fail"):
            result = (
                "CONDITIONAL PASS ~" if c.decision == "conditional pass" else "CONDITIONAL FAIL ~"
            )
        else:
            result = "PASS ✓" if c.measured_passes else "FAIL ✗"
        rows.append(
            {
                "name": name,
                "unit": c.unit,
                "measured": fmt.sig(c.measured, 8),
                "lower": fmt.sig(c.lower, 6) if c.lower is not None else "—",
                "upper": fmt.sig(c.upper, 6) if c.upper is not None else "—",
                "tolerance": (c.tolerance or "—")
                + (
                    f"; accepted within [{fmt.sig(c.lower + c.guard_band, 6)}, "
                    f"{fmt.sig(c.upper - c.guard_band, 6)}] (w = {fmt.sig(c.guard_band, 3)})"
                    if c.guard_band and c.lower is not None and c.upper is not None
                    else ""
                ),
                "result": result,
                "failed": c.measured_passes is False,
                "corrected": (
                    fmt.interval(c.corrected.median, c.corrected.lo, c.corrected.hi)
                    if c.corrected is not None
                    else "—"
                ),
                "p_changed": pct(c.p_changed),
                "bar": f"{100 * min(max(c.p_changed or 0.0, 0.0), 1.0):.2f}%",
                "changed": name in v.changed,
                "p_within": pct(c.p_within_tolerance),
                "U": f"{fmt.sig(c.U, 3)} (k = {c.k:g})" if c.U is not None else "—",
                "p_c": pct(c.conformance_probability)
                if c.conformance_probability is not None
                else "—",
                "residual": (
                    f"{c.standardised_residual:+.2f}"
                    if c.standardised_residual is not None
                    else "—"
                ),
            }
        )
    return rows


def context(unit, file=None, source: str = "") -> dict:
    """The acceptance report's template context.

    Parameters
    ----------
    unit : UnitAttribution
        The unit's attribution.
    file : VerdictFile, optional
        The fleet's verdict file.
    source : str
        Where the unit's data came from.

    Returns
    -------
    dict
        The template's variables (user text as it is: the template escapes it).
    """
    v: UnitVerdict = unit.verdict
    corner = None
    if unit.corner is not None and len(unit.corner):
        corner = png_data_url(
            plots.corner(
                unit.corner,
                unit.corner_labels,
                levels=(0.5, v.credible),
                spec=v.turntable_spec_arcsec,
            )
        )

    def mark(p: float) -> str:  # a position on the P(changed) bars (HTML, no figure)
        return f"{100 * min(max(p, 0.0), 1.0):.2f}%"

    return {
        "title": TITLE,
        "campaign_line": f"{file.name if file else ''} · unit {v.serial}",
        "issued": issued_now(),
        "sha": file.config_sha256 if file else "",
        "file": file,
        "source": source,
        "v": v,
        "verdict_text": VERDICT_TEXT[v.verdict],
        "recommendation": v.recommendation or recommendation(v),
        "warnings": v.warnings or warnings(v),
        "rows": _rows(v),
        "corner": corner,
        "threshold_at": mark(v.threshold),
        "prior_at": mark(v.p_change),
        "rule": decision_rule(v.threshold, v.turntable_spec_arcsec),
        "pct": pct,
        "sig": fmt.sig,
        "credible_pct": f"{100 * v.credible:g} %",
        "beyond_angles": ", ".join(v.beyond_spec_angles) or "—",
        "conformity_rule": file.decision if file is not None else None,
        "misfit_rows": list(v.fit.largest.items()),
        "misfit_advice": misfit_advice(v),
    }


def render_acceptance(unit, file=None, source: str = "") -> str:
    """The acceptance report of one unit as HTML (user text escaped as
    element content).

    Parameters
    ----------
    unit : UnitAttribution
        The unit's attribution (:class:`~mcal.analysis.attribution.attribute.UnitAttribution`).
    file : VerdictFile, optional
        The fleet's verdict file, for its settings and identity.
    source : str
        Where the unit's data came from, for the report's header.

    Returns
    -------
    str
        The HTML, for :func:`mcal.report.pdf.pdf_bytes`.
    """
    return render("acceptance.html", **context(unit, file, source))


def acceptance_pdf_task(task) -> bytes:
    """One unit's acceptance PDF (a picklable
    task, so that a fleet's reports render on the attribution's worker processes).

    Parameters
    ----------
    task : tuple
        ``(unit, verdict file, source)``.

    Returns
    -------
    bytes
    """
    from .pdf import pdf_bytes  # WeasyPrint, loaded only when a PDF is made

    unit, file, source = task
    return pdf_bytes(render_acceptance(unit, file, source))
