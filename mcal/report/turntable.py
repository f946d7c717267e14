"""``turntable_<id>.pdf``: a turntable's tilt per session on its control charts, with the alarms
(``mcal history status --report DIR``; :mod:`mcal.analysis.control`).
"""

from __future__ import annotations

from . import plots
from .render import issued_now, render, svg_data_url

#: The reference-unit charts a report draws per unit: its coefficients with alarms, at most.
MAX_REFERENCE_FIGURES = 4


def _reference_context(ref) -> dict:
    """One reference unit's table rows and figures (the coefficients with alarms)."""
    rows: list[dict] = []
    figures: dict[str, str] = {}
    for coef, (c, times) in ref.charts.items():
        alarmed = bool((c.shewhart_alarm | c.ewma_alarm).any())
        rows.append(
            {
                "name": coef,
                "n": len(times),
                "centre": f"{c.centre:.6g}",
                "sigma": f"{c.sigma:.2g}",
                "last": f"{c.values[-1]:.6g}",
                "ewma": f"{c.ewma[-1]:.6g}",
                "state": "alarm" if alarmed else "in control",
            }
        )
        if alarmed and len(figures) < MAX_REFERENCE_FIGURES:
            figures[coef] = svg_data_url(plots.control_chart(c, times, coef, None, ylabel=coef))
    return {
        "serial": ref.serial,
        "calibrations": ref.calibrations,
        "rows": rows,
        "figures": figures,
        "alarms": ref.alarms,
    }


def turntable_context(
    name: str, sessions, charts: dict, alarms: list[str], url: str, spec, refs=()
):
    """A turntable report's template context.

    Parameters
    ----------
    name : str
        The table's id.
    sessions : pandas.DataFrame
        Its rows of :meth:`mcal.io.history.History.session_tilts`.
    charts : dict of str to Chart
        Angle to its :class:`~mcal.analysis.control.Chart`.
    alarms : list of str
        The charts' alarms in words.
    url : str
        The history's URL.
    spec : float or None
        The levelling spec [arcsec].
    refs : sequence
        The reference units calibrated on this table (``mcal history status --reference``).

    Returns
    -------
    dict
        The template's variables (user text as it is: the template escapes it).
    """
    return {
        "references": [_reference_context(r) for r in refs],
        "max_reference_figures": MAX_REFERENCE_FIGURES,
        "title": f"Turntable {name}: levelling across sessions",
        "campaign_line": f"turntable {name} · {len(sessions)} sessions",
        "issued": issued_now(),
        "sha": "—",
        "url": url,
        "spec": spec,
        "alarms": alarms,
        "figures": {
            a: svg_data_url(plots.control_chart(c, list(sessions.session), a, spec))
            for a, c in charts.items()
        },
        "rows": [
            {
                "session": r.session,
                "units": int(r.units),
                "alpha": f"{r.alpha:+.2f} ± {r.u_alpha:.2f}",
                "beta": f"{r.beta:+.2f} ± {r.u_beta:.2f}",
            }
            for r in sessions.itertuples()
        ],  # fmt: skip
    }


def turntable_pdf(*args) -> bytes:
    """A turntable's report as PDF.

    Parameters
    ----------
    *args
        :func:`turntable_context`'s arguments.

    Returns
    -------
    bytes
    """
    from .pdf import pdf_bytes  # WeasyPrint, loaded only when a PDF is made

    return pdf_bytes(render("turntable.html", **turntable_context(*args)))


__all__ = ["turntable_context", "turntable_pdf"]
