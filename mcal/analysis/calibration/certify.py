"""From a batch fit to the units' records: the decision per coefficient and the conformity
statement (ISO/IEC 17025 §7.8.6, ILAC-G8 rules of :mod:`mcal.conformity`), with the unit's
own expanded uncertainty.

The guard band of a guarded rule is ``w = r·U`` with this unit's U (k from its effective
degrees of freedom); a risk-based guard band is solved with the Gaussian u = U/k_configured
(≥ u_c, so it errs towards a wider band when ν is small).
"""

from __future__ import annotations

import hashlib

import numpy as np
from scipy import stats

from ...model.sources import References, force_sources
from ...physics.coefficients import AXES, COEFFICIENTS, group_of, units_of
from ...specbase import file_stem
from ..setup import CampaignSetup
from ..summary import _num
from .batch import BatchFit
from .results import (
    BudgetLine,
    CheckResult,
    CoefficientResult,
    DecisionResult,
    ResidualsResult,
    TermResult,
    TiltResult,
    UnitCalibration,
)
from .terms import (
    SHORT_JOINT_TILT,
    SHORT_LEVELLING,
    SHORT_NOISE_MODEL,
    SHORT_PER_POSITION,
    SHORT_RESIDUALS,
    Term,
    coverage_factor,
)
from .tilt import TILT_BOUND

STATEMENT_ORDER = ("accept", "pass", "conditional pass", "conditional fail", "reject", "fail")


def conformance_t(y, u, nu, lower, upper) -> np.ndarray:
    """The conformance probability of measured values, the true value's
    distribution a scaled t about the measured value.

    Parameters
    ----------
    y : array_like
        Measured values, in the coefficient's unit.
    u : array_like
        Their combined standard uncertainties (0: the value is taken as exact).
    nu : array_like
        Effective degrees of freedom (inf: normal).
    lower, upper : array_like
        Tolerance limits (±inf for one-sided).

    Returns
    -------
    ndarray
        p_c = P(lower ≤ Y ≤ upper | y), in [0, 1].

    References
    ----------
    JCGM 106:2012 §7.
    """
    y, u, nu = (np.asarray(a, dtype=float) for a in (y, u, nu))
    with np.errstate(divide="ignore", invalid="ignore"):
        zu, zl = (upper - y) / u, (lower - y) / u
    df = np.where(np.isfinite(nu), nu, 1e12)
    pc = stats.t.cdf(zu, df) - stats.t.cdf(zl, df)
    return np.where(u > 0, np.clip(pc, 0.0, 1.0), ((y >= lower) & (y <= upper)).astype(float))


def unit_decision(rule, y, U, lower, upper, priors, k_cfg) -> tuple[np.ndarray, np.ndarray]:
    """The guard bands and statements of one unit's coefficients under the
    decision rule.

    Parameters
    ----------
    rule : DecisionRule
        The config's rule.
    y : ndarray[12]
        The measured values, config form.
    U : ndarray[12]
        Their expanded uncertainties.
    lower, upper : ndarray[12]
        Tolerance limits, ±inf where unchecked.
    priors : list
        The true-value distributions, for a risk-based guard band (None each otherwise).
    k_cfg : float
        The configured coverage factor (u = U / k for the guard band).

    Returns
    -------
    w : ndarray[12]
        The guard bands, in each coefficient's unit.
    statements : ndarray[12] of object
        Each coefficient's statement (:data:`mcal.conformity.STATEMENTS`), None where unchecked.
    """
    w = np.zeros(12)
    checked = np.isfinite(lower) | np.isfinite(upper)
    for i in np.flatnonzero(checked):
        w[i] = rule.guard_band(int(i), float(U[i] / k_cfg), lower[i], upper[i], priors[i])
    st = rule.statement(y, lower, upper, w)
    return w, np.asarray(np.where(checked, st, None))


def decision_record(rule, statements, serial: str) -> DecisionResult:
    """The unit's conformity statement from its coefficients' statements.

    Parameters
    ----------
    rule : DecisionRule
        The config's rule.
    statements : ndarray[12] of object
        Per coefficient (None where unchecked).
    serial : str
        The unit.

    Returns
    -------
    DecisionResult
        Whether it conforms or fails, the failing coefficients and the statement's text.
    """
    checked = [(n, s) for n, s in zip(COEFFICIENTS, statements, strict=True) if s is not None]
    failed = [n for n, s in checked if s in ("reject", "fail")]
    conditional = [n for n, s in checked if s in ("conditional pass", "conditional fail")]
    worst = max((s for _, s in checked), key=STATEMENT_ORDER.index, default="accept")
    conforms = not failed and not conditional
    names = ", ".join(n for n, _ in checked) or "none"
    if not checked:
        text = f"No tolerance is configured: no statement of conformity is made for {serial}."
    elif conforms:
        text = (
            f"Unit {serial} meets the specification: every checked coefficient ({names}) is "
            "within its acceptance limits under the stated decision rule."
        )
    elif failed:
        text = (
            f"Unit {serial} does not meet the specification: {', '.join(failed)} "
            + ("is" if len(failed) == 1 else "are")
            + " outside the acceptance limits under the stated decision rule"
            + (f"; conditional: {', '.join(conditional)}" if conditional else "")
            + "."
        )
    else:
        text = (
            f"Unit {serial}: {', '.join(conditional)} "
            + ("lies" if len(conditional) == 1 else "lie")
            + " in the guard band (conditional statement, ILAC-G8 §4.2.3): conformity is "
            "neither confirmed nor rejected at the stated coverage."
        )
    return DecisionResult(
        rule=rule.rule,
        conforms=conforms,
        statement=worst,
        failed=failed,
        conditional=conditional,
        text=text,
    )


def budget_references(refs: References, station: str | None, spec_arcsec: float) -> dict:
    """Each budget line's reference standard or data, in words: each
    force source's own words (:attr:`mcal.model.sources.Source.reference`), the levelling's table
    and spec, and the station whose outputs give the Type A terms.

    Parameters
    ----------
    refs : References
        The lab's stated references (turntable, certificates, gravity's source).
    station : str or None
        The test station (``lab.station``).
    spec_arcsec : float
        The turntable's levelling spec [arcsec].

    Returns
    -------
    dict of str to str
        Budget line (its short label) to its reference.
    """
    station_words = f"test station {station or 'not identified (lab.station)'}"
    out = {
        SHORT_RESIDUALS: f"the unit's own outputs on {station_words} (Type A)",
        SHORT_PER_POSITION: f"the unit's own outputs on {station_words} (Type A)",
        SHORT_NOISE_MODEL: f"the noise model of {station_words} (noise section)",
        SHORT_JOINT_TILT: "estimated from the unit's own outputs (no external standard)",
        SHORT_LEVELLING: f"{refs.table()}: levelled to ±{spec_arcsec:g}″ (the tilt "
        "section's distributions)",
    }
    for s in force_sources():
        assert s.reference is not None and s.short is not None  # a force source has both
        out[s.short] = s.reference(refs)
    return out


def traceability_words(stated: str | None, terms: list[Term], references: dict, g: str) -> str:
    """The certificate's traceability statement: the lab's words,
    then g and the reference standards of the combined Type B lines.

    Parameters
    ----------
    stated : str or None
        ``lab.traceability``.
    terms : list of Term
        The budget's lines.
    references : dict of str to str
        :func:`budget_references`.
    g : str
        The gravity's reference in words.

    Returns
    -------
    str

    References
    ----------
    ISO/IEC 17025:2017 §7.8.4.1 c), §6.5.
    """
    head = stated or "Not stated by the laboratory (lab.traceability)"
    refs = [g] + [
        references[t.short] for t in terms if t.combined and t.kind == "B" and t.short in references
    ]
    return f"{head.rstrip('.')}. Reference standards of the budget: " + "; ".join(refs) + "."


def _budget(
    terms: list[Term], u: int, references: dict | None = None, names=COEFFICIENTS
) -> list[BudgetLine]:
    references = references or {}
    out = []
    for t in terms:
        uu = t.u[u]
        out.append(
            BudgetLine(
                source=t.source,
                short=t.short,
                type=t.kind,
                combined=t.combined,
                note=t.note,
                u={n: float(uu[i]) for i, n in enumerate(names)},
                dof={n: _num(t.dof[u, i]) for i, n in enumerate(names)},
                mean=None
                if t.mean is None
                else {n: float(t.mean[u, i]) for i, n in enumerate(names)},
                reference=references.get(t.short),
            )
        )
    return out


def _term_results(fit: BatchFit, u: int) -> dict[str, TermResult] | None:
    """Unit ``u``'s fitted terms (the parameters after the twelve: the IEEE 1293 terms, the
    drift), None without.
    """
    if len(fit.names) == 12:
        return None
    out = {}
    for j in range(12, len(fit.names)):
        name = fit.names[j]
        unit, words = fit.estimator.describe(name)
        out[name] = TermResult(
            value=float(fit.estimate[u, j]),
            unit=unit,
            words=words,
            u=float(fit.u[u, j]),
            dof_eff=_num(fit.nu_eff[u, j]),
            k=float(fit.k[u, j]),
            U=float(fit.U[u, j]),
            least_squares=float(fit.eq9[u, j]),
        )
    return out


def _temperature_finding(temps: np.ndarray, codes, span_limit: float | None) -> CheckResult:
    """The run's temperatures in words: their mean and span, and a warning naming the
    positions furthest from the median where the span exceeds ``checks.temperature_span``.
    """
    span = float(np.max(temps) - np.min(temps))
    words = f"temperature {np.mean(temps):.2f} °C (span {span:.2f} °C over the positions"
    if span_limit is None or span <= span_limit:
        limit = (
            "checks.temperature_span not set"
            if span_limit is None
            else f"within checks.temperature_span {span_limit:g} °C"
        )
        return CheckResult(kind="temperature", severity="info", message=f"{words}; {limit})")
    mid = float(np.median(temps))
    far = [p for p in np.argsort(-np.abs(temps - mid)) if abs(temps[p] - mid) > span_limit / 2]
    named = ", ".join(f"{p + 1} ({codes[p]}, {temps[p]:.2f} °C)" for p in sorted(far))
    return CheckResult(
        kind="temperature",
        severity="warning",
        message=words + f", beyond checks.temperature_span {span_limit:g} °C): positions "
        f"{named} lie more than half the span from the median {mid:.2f} °C; the unit was not "
        "at one temperature during the run",
    )


def _noise_finding(noise: dict) -> CheckResult:
    """The time series' noise in words (an info line of the checks, on the certificate)."""
    parts = []
    for axis, a in noise.items():
        if a["minimum_reached"]:
            where = (
                f"lowest {a['adev_min']:.3g} at τ = {a['tau_min_s']:.3g} s (the recommended "
                f"dwell), bias instability {a['bias_instability']:.3g}, rate random walk "
                f"{a['rate_random_walk']:.3g}"
            )
        else:
            where = (
                f"still falling at the longest τ = {a['tau_min_s']:.3g} s ({a['adev_min']:.3g}):"
                " a longer dwell lowers the noise further"
            )
        parts.append(f"{axis}: white {a['white']:.3g} output·√s, {where}")
    return CheckResult(
        kind="noise",
        severity="info",
        message="the noise of the time series (overlapping Allan deviation pooled over the "
        "positions, IEEE Std 952): " + "; ".join(parts),
    )


def certificate_id(prefix: str, date: str, serial: str, sha: str) -> str:
    """A unique certificate number.

    Parameters
    ----------
    prefix : str
        ``lab.certificate_prefix``.
    date : str
        The date of issue, YYYY-MM-DD.
    serial : str
        The unit's serial.
    sha : str
        The SHA-256 (hex) of the unit's input rows.

    Returns
    -------
    str
        prefix-date-serial-the first 6 hex digits of ``sha``.
    """
    return f"{prefix}-{date.replace('-', '')}-{file_stem(serial)}-{sha[:6]}"


#: Findings that make the data not valid whatever their p-value: exchanged or mis-set positions.
INVALID_KINDS = ("orientation",)
#: A scale factor further than this factor from its nominal is implausible (a wrong unit, a
#: wrong column or a wrong sign).
SCALE_FACTOR_RANGE = 2.0


def _invalidates(finding, p_invalid: float) -> bool:
    """Whether a check's finding makes the measurement not valid: exchanged or mis-set
    positions, or a residual level beyond the noise model at p < ``checks.p_invalid``.
    """
    if finding.kind in INVALID_KINDS:
        return True
    return finding.kind == "noise-level" and finding.p is not None and finding.p < p_invalid


def _implausible(y: np.ndarray, nominal: np.ndarray) -> list[CheckResult]:
    """Findings of implausible values: an estimate that is not finite, a scale factor off
    its nominal by more than :data:`SCALE_FACTOR_RANGE` (or of the other sign).
    """
    out = []
    bad = [n for n, v in zip(COEFFICIENTS, y, strict=True) if not np.isfinite(v)]
    if bad:
        out.append(
            CheckResult(
                kind="implausible",
                severity="warning",
                invalidates=True,
                message=f"the fit gives no finite value for {', '.join(bad)}",
            )
        )
    for axis, k1, k1_nominal in zip(AXES, y[3:6], nominal[3:6], strict=True):
        ratio = k1 / k1_nominal if k1_nominal else np.nan
        if np.isfinite(ratio) and not 1 / SCALE_FACTOR_RANGE <= ratio <= SCALE_FACTOR_RANGE:
            out.append(
                CheckResult(
                    kind="implausible",
                    severity="warning",
                    invalidates=True,
                    axis=axis,
                    message=f"accelerometer {axis}: scale factor {k1:.6g} is {ratio:.3g}× its "
                    f"nominal {k1_nominal:.6g} (outside 1/{SCALE_FACTOR_RANGE:g}-"
                    f"{SCALE_FACTOR_RANGE:g}×): a wrong output unit, axis column or sign",
                )
            )
    return out


def _cmc_vector(cmc: dict) -> np.ndarray:
    """lab.cmc per coefficient (groups expanded, a name overriding its group; 0 where none)."""
    out = np.zeros(12)
    for i, n in enumerate(COEFFICIENTS):
        g = group_of(n)
        out[i] = cmc.get(n, cmc.get(g, 0.0))
    return out


def _tur(lower: float, upper: float, U: float) -> float | None:
    """The test uncertainty ratio of a two-sided tolerance: half-width / U (None one-sided)."""
    if not (np.isfinite(lower) and np.isfinite(upper)) or not U > 0:
        return None
    return float(0.5 * (upper - lower) / U)


def _capability(coeffs: dict, min_tur: float) -> list[CheckResult]:
    """The statement simple acceptance owes at a low capability (JCGM 106 §8, ILAC-G8
    §4.2.1): the coefficients whose TUR is below ``decision.min_tur``.
    """
    low = [(n, c.tur) for n, c in coeffs.items() if c.tur is not None and c.tur < min_tur]
    if not low:
        return []
    listed = ", ".join(f"{n} (TUR {t:.2g})" for n, t in low)
    return [
        CheckResult(
            kind="capability",
            severity="warning",
            message=f"simple acceptance at a test uncertainty ratio below {min_tur:g} "
            f"(decision.min_tur): {listed}. At this capability simple acceptance shares the "
            "risk of a wrong decision between the laboratory and the customer (JCGM 106 §8; "
            "ILAC-G8:09/2019 §4.2.1); a guarded rule or a smaller U would bound it",
        )
    ]


def _coefficient_results(fit, u, setup, w, st, U_rep, pc, cmc, unit_of) -> dict:
    """Unit ``u``'s :class:`CoefficientResult` per coefficient: value, u, U (never below the
    CMC), the plain least squares, the tolerance with its limits and the statement.
    """
    lower, upper = setup.limits
    tol = setup.tolerances
    y = fit.estimate[u, :12]
    coeffs = {}
    for i, n in enumerate(COEFFICIENTS):
        checked = st[i] is not None
        g = group_of(n)
        coeffs[n] = CoefficientResult(
            value=float(y[i]),
            unit=unit_of[g],
            u=float(fit.u[u, i]),
            dof_eff=_num(fit.nu_eff[u, i]),
            k=float(fit.k[u, i]),
            U=float(U_rep[i]),
            least_squares=float(fit.eq9[u, i]),
            lower=_num(lower[i]),
            upper=_num(upper[i]),
            tolerance=tol[n].describe(unit_of[g], g) if n in tol else None,
            w=float(w[i]),
            statement=None if not checked else str(st[i]),
            p_c=float(pc[i]) if checked else None,
            tur=_tur(lower[i], upper[i], float(U_rep[i])) if checked else None,
            nominal=float(setup.nominal[i]),
            cmc_floor=bool(cmc[i] > fit.U[u, i]),
        )
    return coeffs


def _tilt_result(fit, u, levelling_spec: float, k_tilt: float) -> TiltResult:
    """Unit ``u``'s tilt: the joint estimate with its u and the angles beyond the levelling
    spec by more than their U, or the budget's statement where it was not estimated.
    """
    ident = fit.identifiability
    if fit.tilt is None or fit.tilt_cov is None:
        return TiltResult(
            mode="budget",
            identified=ident.identified,
            reason=ident.reason,
            fraction_outside=ident.fraction,
            levelling_spec_arcsec=levelling_spec,
        )
    ua, ub = np.sqrt(np.diag(fit.tilt_cov[u]))
    a, b = fit.tilt[u]
    beyond = [
        name
        for name, v, uv in (("alpha", a, ua), ("beta", b, ub))
        if abs(v) - k_tilt * uv > levelling_spec
    ]
    return TiltResult(
        mode="joint",
        identified=True,
        reason=ident.reason,
        fraction_outside=ident.fraction,
        alpha=float(a),
        beta=float(b),
        u_alpha=float(ua),
        u_beta=float(ub),
        correlation=float(fit.tilt_cov[u, 0, 1] / (ua * ub)) if ua * ub > 0 else 0.0,
        levelling_spec_arcsec=levelling_spec,
        beyond_spec=beyond,
    )


def _tilt_checks(tilt: TiltResult, levelling_spec: float, k_tilt: float) -> list[CheckResult]:
    """A joint tilt at the fit's bound (the data are not valid), or beyond the levelling spec
    by more than its U (re-level the table).
    """
    if tilt.mode == "joint" and max(abs(tilt.alpha or 0), abs(tilt.beta or 0)) > 0.999 * (
        TILT_BOUND
    ):
        return [
            CheckResult(
                kind="tilt-bound",
                severity="warning",
                invalidates=True,
                message=f"the joint tilt estimate reached the fit's bound ±{TILT_BOUND:g}″: "
                "the outputs do not fit a tilted table (see the outliers), and the tilt and "
                "the coefficients of this fit are not meaningful",
            )
        ]
    if tilt.beyond_spec:
        return [
            CheckResult(
                kind="tilt",
                severity="warning",
                message="the base tilt estimated from the outputs is beyond the levelling "
                f"spec ±{levelling_spec:g}″ by more than its expanded uncertainty: "
                + ", ".join(
                    f"{n} = {getattr(tilt, n):+.2f}″ ± {k_tilt * getattr(tilt, 'u_' + n):.2f}″"
                    for n in tilt.beyond_spec
                )
                + "; the coefficients are corrected for it, but the table should be "
                "re-levelled",
            )
        ]
    return []


def _unit_checks(fit, u, station, setup, coeffs, tilt, levelling_spec, k_tilt, p_invalid):
    """Unit ``u``'s checks: the fit's findings, implausible values, capability under simple
    acceptance, the tilt, the noise and the temperatures.
    """
    checks = [
        CheckResult(
            kind=f.kind,
            severity=f.severity,
            message=f.message,
            position=f.position,
            axis=f.axis,
            p_value=f.p,
            invalidates=_invalidates(f, p_invalid),
        )
        for f in fit.findings[u]
    ]
    checks += _implausible(fit.estimate[u, :12], setup.nominal)
    if setup.decision_rule.rule == "simple":
        checks += _capability(coeffs, setup.min_tur)
    checks += _tilt_checks(tilt, levelling_spec, k_tilt)
    if station.noise:
        checks.append(_noise_finding(station.noise))
    if station.temperature is not None:
        span = setup.temperature_span
        checks.append(_temperature_finding(station.temperature, setup.scheme.codes, span))
    return checks


#: Warnings that hold the certificate back until the data are resolved.
DATA_PROBLEMS = ("outlier", "orientation", "tilt-bound")


def unit_records(
    fit: BatchFit,
    stations: list,
    setup: CampaignSetup,
    date: str,
    prefix: str,
    levelling_spec: float,
    p_invalid: float = 1e-6,
    references: dict | None = None,
) -> list[UnitCalibration]:
    """The record of every unit of a batch fit. A unit whose checks find its
    data not valid (:func:`_invalidates`, :func:`_implausible`, a tilt at the fit's bound) gets
    status 'invalid', no certificate number and no decision.

    Parameters
    ----------
    fit : BatchFit
        The batch's fits, budgets and checks.
    stations : list of StationData
        The units' station data, in the fit's order.
    setup : CampaignSetup
        The campaign's config resolved for the analysis (tolerances, decision rule, priors,
        lab): :func:`mcal.config.resolve.campaign_setup`.
    date : str
        The date of issue, YYYY-MM-DD.
    prefix : str
        The certificate numbers' prefix.
    levelling_spec : float
        The turntable's levelling spec [arcsec].
    p_invalid : float
        ``checks.p_invalid``: the residual level's p-value below which the data are not valid.
    references : dict, optional
        :func:`budget_references`, for the budget's lines.

    Returns
    -------
    list of UnitCalibration
    """
    rule = setup.decision_rule
    k_cfg = rule.k  # the configured coverage factor (decision.coverage_factor)
    lower, upper = setup.limits
    priors = setup.priors()
    unit_of = units_of(setup.form, setup.output_unit)
    k_tilt = float(coverage_factor(np.array([fit.dof]), fit.coverage)[0])
    cmc = _cmc_vector(setup.cmc)
    records = []
    c12 = slice(0, 12)  # the coefficients; the fitted IEEE 1293 terms follow (fit.names)
    pc_all = conformance_t(fit.estimate[:, c12], fit.u[:, c12], fit.nu_eff[:, c12], lower, upper)
    for u, serial in enumerate(fit.serials):
        # ILAC-P14 §5.2: no U below the laboratory's CMC; the decision uses the U reported
        U_rep = np.maximum(fit.U[u, c12], cmc)
        w, st = unit_decision(rule, fit.estimate[u, c12], U_rep, lower, upper, priors, k_cfg)
        coeffs = _coefficient_results(fit, u, setup, w, st, U_rep, pc_all[u], cmc, unit_of)
        decision = decision_record(rule, st, serial)
        residuals = ResidualsResult(
            positions=list(setup.scheme.codes),
            values=fit.residuals[u].tolist(),
            studentised=[[_num(x) for x in row] for row in fit.studentised[u]],
            s={a: float(fit.s[u, i]) for i, a in enumerate(AXES)},
            dof=fit.dof_acc,
        )
        tilt = _tilt_result(fit, u, levelling_spec, k_tilt)
        station = stations[u]
        checks = _unit_checks(
            fit, u, station, setup, coeffs, tilt, levelling_spec, k_tilt, p_invalid
        )
        if any(c.severity == "warning" and c.kind in DATA_PROBLEMS for c in checks):
            decision = decision.model_copy(
                update={
                    "text": decision.text
                    + " The residual checks found a problem with the data (below): resolve it "
                    "before the result is certified."
                }
            )
        sha = hashlib.sha256("\n".join(station.lines).encode("utf-8")).hexdigest()
        invalid = any(c.invalidates for c in checks)
        temps = station.temperature
        records.append(
            UnitCalibration(
                serial=serial,
                status="invalid" if invalid else "valid",
                # no certificate number and no conformity statement on data that are not valid
                certificate_id=None if invalid else certificate_id(prefix, date, serial, sha),
                layout=station.layout,
                positions=setup.scheme.n_positions,
                coefficients=coeffs,
                terms=_term_results(fit, u),
                covariance=fit.cov[u, c12, c12].tolist(),
                budget=_budget(fit.terms, u, references, fit.names),
                residuals=residuals,
                tilt=tilt,
                checks=checks,
                decision=None if invalid else decision,
                input_sha256=sha,
                noise=station.noise,
                temperature_c=None if temps is None else float(np.mean(temps)),
                item=station.item,
            )
        )
    return records


__all__ = [
    "budget_references",
    "traceability_words",
    "certificate_id",
    "conformance_t",
    "decision_record",
    "unit_decision",
    "unit_records",
]
