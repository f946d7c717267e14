"""The reproduction report of the seed paper's Table 1 (``mcal reproduce xu2019 -o DIR``)."""

from __future__ import annotations

import numpy as np

from ..analysis.summary import mean_estimate
from ..paper.xu2019 import K0_COLUMNS, K1_COLUMNS, PRINTED_PRECISION, errata_residuals
from ..physics.coefficients import AXES, GROUPS
from . import format as fmt
from . import plots
from .render import issued_now, render, svg_data_url

TITLE = "Reproduction of Xu et al. 2019, Table 1"


def _column_rows(rep, columns) -> list[dict]:
    rows = []
    for r in range(len(rep.table)):
        cells = []
        for c in columns:
            cells += [
                f"{rep.table[c].iloc[r]:.8f}",
                f"{rep.mcal[c].iloc[r]:.9f}",
                f"{rep.deviation[c].iloc[r]:+.1e}",
            ]
        rows.append({"tilt": fmt.sig(rep.table["tilt_arcsec"].iloc[r], 6), "cells": cells})
    return rows


def _paper_figure(rep, mine, columns, symbol: str, ylabel: str, title: str) -> str:
    """The paper's printed column (markers) against mcal's ``mine`` (lines), per axis."""
    pairs = list(zip(AXES, columns, strict=True))
    return svg_data_url(
        plots.paper_vs_mcal(
            rep.table["tilt_arcsec"].to_numpy(),
            {f"{symbol}_{a}": rep.table[c] for a, c in pairs},
            {f"{symbol}_{a}": mine[c] for a, c in pairs},
            ylabel,
            title,
        )
    )


def context(rep) -> dict:
    """The reproduction report's template context.

    Parameters
    ----------
    rep : Reproduction
        ``mcal reproduce xu2019``'s result.

    Returns
    -------
    dict
        The template's variables (user text as it is: the template escapes it).
    """
    s = rep.summary
    tilts = rep.table["tilt_arcsec"].to_numpy()
    est_E = plots.axis_series(s["results"], mean_estimate, GROUPS["E"])
    claims = rep.claims
    fits = [
        {
            "names": f.names,
            "coefs": [f"{v:+.8f}" for v in f.values],
            "residual": f"{f.max_residual:.1e}",
            "condition": f"{f.condition:.0f}",
        }
        for f in rep.fits.values()
    ]
    display = [
        {
            "axis": a,
            "step": f"{d.step:.6e}",
            "offset": f"{d.offset:.3f}",
            "range": f"[{d.offset_range[0]:.3f}, {d.offset_range[1]:.3f}]",
        }
        for a, d in rep.display.items()
    ]
    causes = []
    for r in range(len(rep.table)):
        causes.append(
            {"tilt": fmt.sig(tilts[r], 6), "cells": [rep.causes[c].iloc[r] for c in K0_COLUMNS]}
        )
    errata = errata_residuals()
    return {
        "title": TITLE,
        "campaign_line": s["name"],
        "issued": issued_now(),
        "sha": s["config_sha256"],
        "s": s,
        "k1_rows": _column_rows(rep, K1_COLUMNS),
        "k0_rows": _column_rows(rep, K0_COLUMNS),
        "k1_max": [f"{rep.max_deviation[c]:.1e}" for c in K1_COLUMNS],
        "k0_max": [f"{rep.max_deviation[c]:.1e}" for c in K0_COLUMNS],
        "precision": f"{PRINTED_PRECISION:g}",
        "all_within": all(v < PRINTED_PRECISION for v in rep.max_deviation.values()),
        "fits": fits,
        "display": display,
        "causes": causes,
        "output_bias_max": f"{np.abs(rep.output_bias[list(K0_COLUMNS)].to_numpy()).max():.1e}",
        "claims": claims,
        "errata": {k: f"{v:.1e}" for k, v in errata.items()},
        "axes": AXES,
        "fig5": _paper_figure(
            rep, rep.exact_bias, K0_COLUMNS, "Δk0", "|relative error of K0|", "Fig. 5 redrawn: bias"
        ),
        "fig6": _paper_figure(
            rep,
            rep.mcal,
            K1_COLUMNS,
            "Δk1",
            "|relative error of k1|",
            "Fig. 6 redrawn: scale factor",
        ),
        "fig7": svg_data_url(
            plots.sweep_curves(
                tilts,
                est_E,
                "|calibrated misalignment| [rad, k1 = 1]",
                "Fig. 7 redrawn: misalignment",
                limit=0.02,
                xlabel="tilt α = β = γ [arcsec]",
            )
        ),
    }


def render_reproduction(rep) -> str:
    """The seed paper's reproduction report as HTML.

    Parameters
    ----------
    rep : Reproduction
        ``mcal reproduce xu2019``'s result (:mod:`mcal.paper.reproduce`).

    Returns
    -------
    str
    """
    return render("reproduction.html", **context(rep))
