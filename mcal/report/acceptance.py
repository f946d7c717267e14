"""The acceptance report of one unit (filled in by ``mcal infer``)."""

from __future__ import annotations

from ..analysis.verdict import AcceptanceResult, decision_rule
from . import format as fmt
from . import plots
from .render import issued_now, png_data_url, render

TITLE = "Accelerometer acceptance report"


def context(acc: AcceptanceResult) -> dict:
    rows = []
    for c in acc.checks:
        if c.passed is None:
            result = "not checked"
        else:
            result = "PASS ✓" if c.passed else "FAIL ✗"
        rows.append(
            {
                "name": c.name,
                "unit": c.unit,
                "measured": fmt.sig(c.measured, 8),
                "lower": fmt.sig(c.lower, 6) if c.lower is not None else "—",
                "upper": fmt.sig(c.upper, 6) if c.upper is not None else "—",
                "tolerance": c.tolerance or "—",
                "result": result,
                "failed": c.passed is False,
                "corrected": (
                    f"{fmt.sig(c.corrected[0], 6)} [{fmt.sig(c.corrected[1], 6)}, "
                    f"{fmt.sig(c.corrected[2], 6)}]"
                    if c.corrected
                    else "—"
                ),
                "p_within": fmt.percent(c.p_within) if c.p_within is not None else "—",
            }
        )
    corner = None
    if acc.posterior is not None and len(acc.posterior):
        corner = png_data_url(
            plots.corner(
                acc.posterior,
                acc.posterior_labels,
                levels=(0.5, acc.credible),
                spec=acc.turntable_spec_arcsec,
            )
        )
    return {
        "title": TITLE,
        "campaign_line": f"{acc.campaign} · unit {acc.serial}",
        "issued": issued_now(),
        "sha": acc.config_sha256,
        "acc": acc,
        "rows": rows,
        "corner": corner,
        "rule": decision_rule(acc.threshold, acc.turntable_spec_arcsec),
        "pct": fmt.percent,
        "credible_pct": f"{100 * acc.credible:g} %",
        "diagnostics": acc.diagnostics,
    }


def render_acceptance(acc: AcceptanceResult) -> str:
    return render("acceptance.html", **context(acc))
