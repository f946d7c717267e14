"""The design report (``mcal design``): risk against levelling spec per scheme, the
first-order sensitivities, the recommendation. Reads only design.json's content, the typed
:class:`~mcal.analysis.design_results.DesignFile`.
"""

from __future__ import annotations

from ..analysis.design_results import DesignFile
from . import format as fmt
from . import plots
from .render import issued_now, render, svg_data_url

TITLE = "Turntable and scheme design report"


def context(d: DesignFile, name: str, sha: str) -> dict:
    """The design report's template context.

    Parameters
    ----------
    d : DesignFile
        design.json's content.
    name : str
        The campaign's name.
    sha : str
        The config's SHA-256.

    Returns
    -------
    dict
        The template's variables (user text as it is: the template escapes it).
    """
    schemes = []
    for s, v in d.schemes.items():
        sens = [
            {"name": c, **{a: fmt.sig(x, 3) if abs(x) > 0 else "0" for a, x in row.items()}}
            for c, row in v.sensitivity.items()
        ]
        table = [
            {
                "spec": fmt.sig(r.spec_arcsec, 4),
                "rp": fmt.rate(r.producer_risk),
                "rc": fmt.rate(r.consumer_risk),
                "pass": fmt.rate(r.pass_),
            }
            for r in v.risks
        ]
        schemes.append(
            {
                "name": s,
                "codes": " ".join(v.codes),
                "sens": sens,
                "free": v.first_order_free,
                "max_spec": v.max_spec_arcsec,
                "table": table,
            }
        )
    return {
        "title": TITLE,
        "campaign_line": name,
        "issued": issued_now(),
        "sha": sha,
        "d": d,
        "schemes": schemes,
        "curves": svg_data_url(
            plots.risk_curves(
                {k: [r.as_dict() for r in v.risks] for k, v in d.schemes.items()},
                d.targets.as_dict(),
            )
        ),
        "sig": fmt.sig,
        "pct": fmt.percent,
    }


def render_design(d: DesignFile, name: str = "", sha: str = "") -> str:
    """The design report as HTML.

    Parameters
    ----------
    d : DesignFile
        design.json's content.
    name : str
        The campaign's name, for the header.
    sha : str
        The config's SHA-256, for the footer.

    Returns
    -------
    str
    """
    return render("design.html", **context(d, name, sha))
