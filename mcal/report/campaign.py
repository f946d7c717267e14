"""The campaign report: built from saved results only (summary.json, preview.parquet and the
resolved config), so ``mcal run`` and ``mcal report DIR`` produce it the same way.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd
import yaml

from ..config.schema import CampaignSpec
from ..engine.distributions import describe_config
from ..io.results import read_results
from ..physics.coefficients import (
    AXES,
    COEFFICIENTS,
    GROUPS,
    RAD_TO_ARCSEC,
    UNITS,
    convert,
    group_of,
)
from ..physics.model import CONVENTIONS
from ..physics.positions import specific_force
from . import format as fmt
from . import plots
from .render import issued_now, png_data_url, render, svg_data_url

if TYPE_CHECKING:
    from ..analysis.campaign_results import (
        CampaignSummary,
        CoefficientSummary,
        Conformity,
        RunSummary,
    )

TITLE = "Calibration uncertainty campaign report"
#: Sweeps with at most this many values also get the per-value detail tables and figures.
DETAIL_SWEEP_LIMIT = 4


@dataclass(frozen=True)
class CampaignReport:
    """What the campaign report is made of (frozen): the typed summary
    (:class:`~mcal.analysis.campaign_results.CampaignSummary`), the preview samples and the
    resolved config.

    Attributes
    ----------
    summary : CampaignSummary
        The typed summary.json.
    preview : pd.DataFrame
        The samples' preview.
    config_yaml : str
        The resolved config.
    issued : str
        The date of issue.
    config_spec : CampaignSpec | None
        The validated config when the caller has it (a run's own campaign); else it is read
        from ``config_yaml`` (a saved folder's config.yaml), once.
    """

    summary: CampaignSummary
    preview: pd.DataFrame = field(repr=False)
    config_yaml: str = field(repr=False)
    issued: str = ""

    #: The validated config when the caller has it (a run's own campaign); else it is read
    #: from ``config_yaml`` (a saved folder's config.yaml), once.
    config_spec: CampaignSpec | None = field(default=None, repr=False)

    @cached_property
    def spec(self) -> CampaignSpec:
        """The resolved config, typed (the sections the report describes)."""
        if self.config_spec is not None:
            return self.config_spec
        return CampaignSpec.model_validate(yaml.safe_load(self.config_yaml))


def describe_value(v, unit: str) -> str:
    """A config value in words (the registry's
    wording).

    Parameters
    ----------
    v : float, dict or distribution spec
        A number, a distribution mapping or its validated spec.
    unit : str
        Its unit.

    Returns
    -------
    str
    """
    return describe_config(v.model_dump() if hasattr(v, "model_dump") else v, unit)


def _nominal_rows(s: CampaignSummary) -> list[dict]:
    """The nominal coefficients in both forms (the summary's nominal is in its own form)."""
    first = s.results[0].coefficients
    nominal = np.array([first[n].nominal for n in COEFFICIENTS])
    out_form = convert(nominal, s.form, "output")
    norm_form = convert(nominal, s.form, "normalised")
    rows = []
    for i, name in enumerate(COEFFICIENTS):
        g = group_of(name)
        rows.append(
            {
                "name": name,
                "output": f"{fmt.sig(out_form[i], 8)} {UNITS['output'][g]}",
                "normalised": f"{fmt.sig(norm_form[i], 8)} {UNITS['normalised'][g]}",
                "arcsec": f"{fmt.sig(norm_form[i] * RAD_TO_ARCSEC, 6)}″" if g == "E" else "",
            }
        )
    return rows


def _scheme_rows(codes: list[str]) -> list[dict]:
    rows = []
    for k, code in enumerate(codes, 1):
        u = specific_force(code)
        rows.append(
            {
                "k": k,
                "code": code,
                "force": ", ".join(f"{int(round(x)):+d}" if round(x) else "0" for x in u),
            }
        )
    return rows


def _coefficient_rows(entry: RunSummary) -> list[dict]:
    rows = []
    n = entry.samples
    for name in COEFFICIENTS:
        c = entry.coefficients[name]
        std = c.std_err
        qse = fmt.quantile_se(std, n)
        rows.append(
            {
                "name": name,
                "unit": c.unit,
                "mean": fmt.noise_floor(c.mean_err, c.mean_err_se),
                "std": fmt.mc(std, std / math.sqrt(2 * max(n - 1, 1))),
                "ci": f"[{fmt.mc(c.ci95[0], qse)}, {fmt.mc(c.ci95[1], qse)}]",
                "max_abs": fmt.sig(c.max_abs_err, 3),
                "tolerance": c.tolerance or "not checked",
                "checked": c.checked,
                "pass": fmt.rate(c.pass_) if c.checked else "—",
                **_decision_cells(c),
            }
        )
    return rows


def _decision_cells(c: CoefficientSummary) -> dict:
    """The decision columns of one coefficient: u, U, w, acceptance limits, risks."""
    d, conf = c.decision, c.conformity
    if not c.checked:
        return {k: "—" for k in ("u", "U", "w", "accept", "rc", "rp", "rc_cond", "rp_cond")}
    out = {
        "rc": fmt.rate(conf.consumer_risk),
        "rp": fmt.rate(conf.producer_risk),
        "rc_cond": fmt.rate(conf.p_nonconforming_given_accepted),
        "rp_cond": fmt.rate(conf.p_rejected_given_conforming),
    }
    if d:
        out.update(
            u=fmt.mc(d.u, d.u_se),
            U=fmt.mc(d.U, d.k * d.u_se),
            w=fmt.sig(d.w, 3) if d.w else "0",
            accept=f"[{fmt.sig(d.accept_lower, 8)}, {fmt.sig(d.accept_upper, 8)}]"
            if d.w
            else "= tolerance",
        )
    else:
        out.update(u="—", U="—", w="0", accept="= tolerance")
    return out


def _statements(conf: Conformity) -> str | None:
    if not conf.statements:
        return None
    return "; ".join(f"{k} {fmt.rate(v)}" for k, v in conf.statements.items())


def _budget_context(entry: RunSummary, figures: bool) -> dict:
    """The budget table, the GUM reasons and the Pareto chart of one run (None without)."""
    sources = entry.budget_sources
    if not sources:
        return {"budget": None}
    rows, reasons, systematic = [], [], []
    for name in COEFFICIENTS:
        c = entry.coefficients[name]
        b, uc, g = c.budget, c.u_combined, c.gum
        assert b is not None and uc is not None and g is not None  # a run with a budget
        rows.append(
            {
                "name": name,
                "cells": [fmt.sig(b[s["name"]].u_mc, 2) for s in sources],
                "mc": fmt.sig(uc.mc, 3),
                "rss": fmt.sig(uc.one_at_a_time_rss, 3),
                "interaction": f"{100 * uc.interaction:+.1f} %",
                "gum_first": fmt.sig(uc.gum_first, 3),
                "gum_second": fmt.sig(uc.gum_second, 3),
                "validated": g.validated,
                "undecided": not g.decided,
                "higher": g.higher_order.validated,
                "higher_undecided": not g.higher_order.decided,
            }
        )
        if not g.validated:
            reasons.append((name, g.reason))
        for s in sources:
            t = b[s["name"]]
            if abs(t.mean_mc) > max(t.u_mc, 1e-300) and abs(t.mean_mc) > 0.05 * uc.mc:
                systematic.append(f"{name} {s['label']} {fmt.sig(t.mean_mc, 2)}")
    pareto = None
    if figures:
        shares = {}
        for group, names in GROUPS.items():
            var = np.array(
                [[_budget_of(entry, n)[s["name"]].u_mc ** 2 for s in sources] for n in names]
            )
            tot = var.sum(axis=1, keepdims=True)
            tot[tot == 0] = 1.0
            shares[group] = (var / tot).mean(axis=0)
        pareto = svg_data_url(plots.budget_pareto(shares, [s["label"] for s in sources]))
    return {
        "budget": rows,
        "budget_sources": sources,
        "budget_samples": entry.budget_samples,
        "gum_reasons": reasons,
        "systematic": "; ".join(systematic),
        "pareto_svg": pareto,
    }


def _budget_of(entry: RunSummary, name: str) -> dict:
    b = entry.coefficients[name].budget
    assert b is not None  # a run with a budget
    return b


def _run_context(entry: RunSummary, preview: pd.DataFrame, unit_of: dict, figures: bool) -> dict:
    pa = entry.pass_all
    ca = entry.conformity_all
    ctx: dict[str, Any] = {
        "sweep_value": entry.sweep_value,
        "rows": _coefficient_rows(entry),
        "pass_all": fmt.rate(pa),
        "pass_all_raw": pa.rate,
        "limiting": pa.limiting,
        "conformity": ca,
        "p_good": fmt.rate(ca.p_conforming),
        "rc_all": fmt.rate(ca.consumer_risk),
        "rp_all": fmt.rate(ca.producer_risk),
        "rc_cond_all": fmt.rate(ca.p_nonconforming_given_accepted),
        "rp_cond_all": fmt.rate(ca.p_rejected_given_conforming),
        "statements_all": _statements(ca),
        "quantile_method": entry.quantile_method,
        "path": entry.path,
        "samples": entry.samples,
        "hist_svg": None,
        "scatter_svg": None,
    }
    ctx.update(_budget_context(entry, figures))
    ctx["adaptive"] = entry.adaptive
    if figures:
        ctx["hist_svg"] = svg_data_url(plots.error_histograms(entry.coefficients, unit_of))
        if len(preview):
            ctx["scatter_svg"] = png_data_url(plots.errors_vs_tilt(preview, unit_of))
    return ctx


def _rel(e: RunSummary, n: str) -> float:
    v = e.coefficients[n].rel_mean_err
    return v if v is not None else float("nan")


def _rel_se(e: RunSummary, n: str) -> float:
    c = e.coefficients[n]
    return c.mean_err_se / abs(c.nominal) if c.nominal else float("nan")


def _est(e: RunSummary, n: str) -> float:
    """A coefficient's mean estimate: nominal + mean error."""
    c = e.coefficients[n]
    return c.nominal + c.mean_err


def _est_se(e: RunSummary, n: str) -> float:
    return e.coefficients[n].mean_err_se


def _sweep_context(summary: CampaignSummary, unit_of: dict) -> dict:
    entries = summary.results
    sweep = summary.sweep
    assert sweep is not None  # a sweep's context
    values = [float(e.sweep_value) for e in entries if e.sweep_value is not None]
    rows = []
    for e in entries:
        co = e.coefficients
        rows.append(
            {
                "value": fmt.sig(e.sweep_value, 6),
                "rel": [
                    fmt.noise_floor(_rel(e, n), _rel_se(e, n))
                    if co[n].rel_mean_err is not None
                    else "—"
                    for n in (*GROUPS["k0"], *GROUPS["k1"])
                ],
                "E": [fmt.mc(_est(e, n), _est_se(e, n)) for n in GROUPS["E"]],
                "pass_all": fmt.rate(e.pass_all),
            }
        )
    unit, angle = sweep.unit, sweep.angle
    xlabel = f"{'α = β = γ' if angle == 'equal' else angle} [{unit}]"
    figures = (
        ("bias_svg", _rel, _rel_se, "k0", "|relative error| of the bias",
         "Bias against tilt (cf. paper Fig. 5)", None),
        ("k1_svg", _rel, _rel_se, "k1", "|relative error| of the scale factor",
         "Scale factor against tilt (cf. paper Fig. 6)", None),
        ("E_svg", _est, None, "E", f"|calibrated misalignment| [{unit_of['E_xy']}]",
         "Misalignment against tilt (cf. paper Fig. 7)", entries[0].coefficients["E_xy"].upper),
    )  # fmt: skip
    return {
        "values": values,
        "angle": angle,
        "unit": unit,
        "rows": rows,
        **{
            key: svg_data_url(
                plots.sweep_curves(
                    values,
                    plots.axis_series(entries, fn, GROUPS[group]),
                    ylabel,
                    title,
                    limit=limit,
                    xlabel=xlabel,
                    se=plots.axis_series(entries, se_fn, GROUPS[group]) if se_fn else None,
                )
            )
            for key, fn, se_fn, group, ylabel, title, limit in figures
        },
    }


def _angles(spec: CampaignSpec, s: CampaignSummary) -> dict[str, str]:
    """The tilt's distributions in words (the swept angle as its values)."""
    tilt = spec.tilt
    tu = tilt.unit
    angles = (
        {"α = β = γ": describe_value(tilt.equal, tu)}
        if tilt.equal is not None
        else {
            a: describe_value(getattr(tilt, k), tu)
            for a, k in (("α", "alpha"), ("β", "beta"), ("γ", "gamma"))
        }
    )
    if s.sweep:
        angles = {
            (
                "α = β = γ" if s.sweep.angle == "equal" else s.sweep.angle
            ): f"swept over {len(s.sweep.values)} fixed values "
            f"({', '.join(fmt.sig(v, 4) for v in s.sweep.values)}) {tu}",
            **({} if s.sweep.angle == "equal" else angles),
        }
    return angles


def context(rep: CampaignReport) -> dict:
    """The campaign report's template context, read from
    the typed summary and the typed, validated config.

    Parameters
    ----------
    rep : CampaignReport
        The run's summary, preview and config.

    Returns
    -------
    dict
        The template's variables (user text as it is: the template escapes it).
    """
    s = rep.summary
    spec = rep.spec
    form = s.form
    unit_of = {n: UNITS[form][group_of(n)] for n in COEFFICIENTS}
    tol_rows = []
    for name in COEFFICIENTS:
        c = s.results[0].coefficients[name]
        if c.checked:
            tol_rows.append(
                {
                    "name": name,
                    "rule": c.tolerance,
                    "lower": fmt.sig(c.lower, 8),
                    "upper": fmt.sig(c.upper, 8),
                    "unit": c.unit,
                }
            )
    detail = (not s.sweep) or len(s.results) <= DETAIL_SWEEP_LIMIT
    runs = []
    if detail:
        for e in s.results:
            pv = rep.preview
            if s.sweep:
                pv = pv[pv["sweep_value"] == e.sweep_value]
            runs.append(_run_context(e, pv, unit_of, figures=True))
    overall = min(s.results, key=lambda e: e.pass_all.rate)
    return {
        "title": TITLE,
        "s": s,
        "serial": s.serial or "",
        "issued": rep.issued or issued_now(),
        "sha": s.config_sha256,
        "form": form,
        "nominal_rows": _nominal_rows(s),
        "spread_rows": [
            {"name": k, "text": describe_value(v, UNITS[form][group_of(k)])}
            for k, v in spec.unit.spread.items()
        ],
        "scheme_rows": _scheme_rows(s.scheme.codes),
        "scheme_name": s.scheme.name,
        "convention": spec.tilt.convention,
        "convention_words": _convention_words(spec.tilt.convention),
        "angles": _angles(spec, s),
        "noise": spec.noise,
        "tol_rows": tol_rows,
        "runs": runs,
        "detail": detail,
        "sweep": _sweep_context(s, unit_of) if s.sweep else None,
        "worst": {
            "value": overall.sweep_value,
            "rate": fmt.rate(overall.pass_all),
            "limiting": overall.pass_all.limiting,
        },
        "rule": s.decision_rule,
        "config_yaml": rep.config_yaml,
        "axes": AXES,
    }


def _convention_words(name: str) -> str:

    c = CONVENTIONS[name]
    return f"{c.description}. {c.angle_words}."


def render_campaign(rep: CampaignReport) -> str:
    """The campaign report as HTML.

    Parameters
    ----------
    rep : CampaignReport
        The run's typed summary and validated config (:func:`from_folder`, or a run's).

    Returns
    -------
    str
        The HTML (user text escaped as element content).
    """
    return render("campaign.html", **context(rep))


def from_folder(folder: str | Path) -> CampaignReport:
    """The report of a saved run folder.

    Parameters
    ----------
    folder : str or Path
        A ``mcal run`` folder (summary.json, preview.parquet, config.yaml).

    Returns
    -------
    CampaignReport
        Its typed summary, preview and resolved config YAML.

    Raises
    ------
    InputError
        A missing or unreadable file (:func:`mcal.io.results.read_results`).
    """
    summary, preview, config_yaml = read_results(folder)
    return CampaignReport(summary=summary, preview=preview, config_yaml=config_yaml)
