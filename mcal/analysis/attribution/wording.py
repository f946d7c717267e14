"""The words of attribution: recommendations, warnings and the decision rule, generated from
the typed verdict (:class:`mcal.analysis.results.UnitVerdict`) and the rule table
(:data:`mcal.analysis.decision.RULES`). Pure text, no PDF engine; the command line puts the
same sentences into verdict.json that the acceptance report prints.
"""

from __future__ import annotations

from ...physics.model import CONVENTIONS
from .decision import QUALIFIERS, REASONS, RULES
from .results import UnitVerdict

ANSWER_WORDS = {"yes": "≥ {t}", "no": "≤ {nt}"}


def _is(text: str) -> str:
    """'= 12.3 %' for a printed probability, or the bound itself ('< 0.1 %', '> 99.9 %'),
    or '—' for none: never '= < 0.1 %' or '= —'.
    """
    return text if text[:1] in "<>—" else f"= {text}"


def pct(p: float | None, digits: int = 1) -> str:
    """A probability as a percentage; values within 10^-digits % of 0 or 1 (an
    estimate of exactly 0 or 1 included, which a Monte Carlo estimate never justifies) are
    written as bounds, so that a 0.99996 is never printed as a certainty.

    Parameters
    ----------
    p : float or None
        The probability.
    digits : int
        Decimals of the percentage.

    Returns
    -------
    str
        '12.3 %', '< 0.1 %', '> 99.9 %', or '—' for None.
    """
    if p is None:
        return "—"
    step = 10.0**-digits  # the last printed digit [%]
    tiny = step / 100  # the same as a probability (compared as one: 1e-4 is '0.01 %')
    if p < tiny:
        return f"< {step:g} %"
    if p > 1 - tiny:
        return f"> {100 - step:g} %"
    return f"{100.0 * p:.{digits}f} %"


def stated(p: float | None, digits: int = 1) -> str:
    """A probability after its name, as in 'P(beyond) < 0.1 %'.

    Parameters
    ----------
    p : float or None
        The probability.
    digits : int
        Decimals of the percentage.

    Returns
    -------
    str
        '= 12.3 %', the bound (:func:`pct`), or '—' for None.
    """
    return _is(pct(p, digits))


def decision_rule(threshold: float, spec_arcsec: float) -> str:
    """The attribution's decision rule in words, generated from
    :data:`RULES` (what the code applies).

    Parameters
    ----------
    threshold : float
        The decision threshold t.
    spec_arcsec : float
        The turntable's levelling spec [arcsec].

    Returns
    -------
    str
    """
    t, nt = pct(threshold, 0), pct(1 - threshold, 0)
    q_beyond = f"P(table beyond its ±{spec_arcsec:g}″ levelling spec | data)"
    q_out = "P(any true coefficient out of tolerance once the tilt is removed | data)"
    rows = []
    for r in RULES:
        b = ANSWER_WORDS[r.beyond].format(t=t, nt=nt)
        o = ANSWER_WORDS[r.out].format(t=t, nt=nt)
        rows.append(f"{r.verdict} if {q_beyond} {b} and {q_out} {o} ({r.meaning})")
    return (
        "A unit whose measured coefficients are all within tolerance is accepted (unless the "
        "measurement fits no explanation). For a unit that fails, one Bayesian model answers "
        "two questions — is the table beyond its levelling spec (tilt prior: within spec, or "
        "beyond it), and which coefficients changed (each unchanged or changed, spike and "
        "slab) — and the verdict is: "
        + "; ".join(rows)
        + f". The table's answer must also be the data's: the likelihood ratio of the best "
        f"explanation beyond the spec against the best within it (without the tilt prior) must "
        f"reach the same odds ({threshold / (1 - threshold):.3g} : 1) in the same direction; "
        "where only the prior says the table is within spec, a unit that is out of tolerance in "
        "every explanation is still rejected, and the report says that the table's state is "
        "not decided by the data. Otherwise, or if the sampler did not converge, the "
        "measurement fits no explanation (fit check p < 0.001), or the data carry no "
        "information on the tilt, the result is inconclusive and the report says what would "
        "decide it."
    )


def _coef_list(names: list[str], v: UnitVerdict) -> str:
    p = v.p_changed or {}
    return ", ".join(f"{n} (P(changed) {_is(pct(p.get(n)))})" for n in names)


def _corrected(names: list[str], v: UnitVerdict) -> str:
    parts = []
    for n in names:
        c = v.coefficients[n].corrected
        if c is not None:
            parts.append(f"{n} = {c.median:.6g} [{c.lo:.6g}, {c.hi:.6g}]")
    return ", ".join(parts)


NEXT_STEPS = {
    "not-converged": "rerun with more sampler steps (inference.max_steps): the chain did not "
    "converge",
    "misfit": "check the measurement and the set-up: the data fit no explanation",
    "no-tilt-information": "calibrate with a heading-diverse scheme (twelve-90, twentyfour) "
    "and pass the raw per-position outputs (--raw), so that the data identify the tilt",
    "table-undecided": "re-level the table and recalibrate: if the failure persists, it is "
    "the unit",
    "prior-decided": "re-level the table and recalibrate: the data alone cannot tell the two "
    "explanations apart, the repeat can (a unit that still fails has changed)",
    "unit-undecided": "repeat the calibration or measure longer per position: the true "
    "coefficient is too close to its limit to decide",
    "hidden-failure": "re-level the table and recalibrate: on a level table the measurement "
    "shows whether the unit changed",
    "unit-within-tolerance": "level the table better than its spec and recalibrate (the spec "
    "is too loose for these tolerances), or repeat the calibration",
}


def _angle_scope(v: UnitVerdict) -> tuple[str, str]:
    """Statements about the table name the angles the data identify, and only those: the
    scope (" in α") where an angle is unidentified, and the note on what would identify it.
    """
    unidentified = [k.split("_")[0] for k, a in v.tilt.items() if a.sampled and not a.identified]
    scope = f" in {', '.join(v.beyond_spec_angles)}" if unidentified else ""
    prior_note = ""
    if unidentified and v.beyond_spec_angles:
        prior_note = (
            f" The tilt angle{'s' if len(unidentified) > 1 else ''} {', '.join(unidentified)} "
            "cannot be told from these data; a heading-diverse scheme (twelve-90, twentyfour) "
            "with the raw per-position outputs (--raw) would identify "
            f"{'them' if len(unidentified) > 1 else 'it'}."
        )
    return scope, prior_note


def _reject_words(v: UnitVerdict, spec, scope, pb, p_out, changed, prior_note) -> str:
    """The recommendation of a ``reject-unit`` verdict (with its qualifiers)."""
    if "table-not-observable" in v.qualifiers:
        return (
            f"Reject the unit: it is out of tolerance with probability {p_out} in every "
            f"explanation of the data; most probably changed: {_coef_list(changed, v)}. "
            f"About the table nothing is said: {QUALIFIERS['table-not-observable']}. To "
            "check its level, calibrate with a heading-diverse scheme (twelve-90, "
            "twentyfour) and pass the raw per-position outputs (--raw)."
        )
    if "table-prior-decided" in v.qualifiers:
        return (
            f"Reject the unit: it is out of tolerance with probability {p_out} once the "
            f"tilt is removed, in every explanation of the data; most probably changed: "
            f"{_coef_list(changed, v)}. Whether the table is within its {spec} spec the "
            f"data cannot tell: {QUALIFIERS['table-prior-decided']} (P(beyond) {_is(pb)}, "
            "from the prior). To settle it, re-level and recalibrate, or calibrate another "
            "unit on the same table."
        )
    return (
        f"Reject the unit: {_coef_list(changed, v)} changed. The table is within its "
        f"{spec} levelling spec{scope} (P(beyond) {_is(pb)}), and the unit is out of "
        f"tolerance with probability {p_out} once the tilt is removed." + prior_note
    )


def _inconclusive_words(v: UnitVerdict, spec, scope, pb, p_out, prior_note) -> str:
    """The recommendation of an ``inconclusive`` verdict: why, and what would decide it."""
    steps = "; ".join(NEXT_STEPS[r] for r in v.reasons)
    if "hidden-failure" in v.reasons:
        return (
            "Inconclusive: every measured coefficient is within its tolerance, but a tilt may "
            f"hide a change: P(out) {_is(p_out)} once the tilt is removed (P(table beyond its "
            f"{spec} spec{scope}) {_is(pb)}); an accept needs P(out) ≤ "
            f"{pct(1 - v.threshold)}. What would decide it: {steps}." + prior_note
        )
    why = "; ".join(REASONS[r] for r in v.reasons)
    if v.p_tilt_beyond_spec is None:
        table = "the table's level is not observed by these data"
    else:
        table = f"P(table beyond its {spec} spec{scope}) {_is(pb)}"
    return (
        f"Inconclusive: {why} ({table}, P(out of tolerance once the tilt is removed) = "
        f"{p_out}). What would decide it: {steps}." + prior_note
    )


def recommendation(v: UnitVerdict) -> str:
    """What to do, in words, with the numbers behind it.

    Parameters
    ----------
    v : UnitVerdict
        The unit's verdict (:class:`~.results.UnitVerdict`).

    Returns
    -------
    str
    """
    spec = f"±{v.turntable_spec_arcsec:g}″"
    if v.withheld:
        return (
            f"Inconclusive: {REASONS['misfit']}, so no probability is given ({v.withheld}: a "
            "probability from a rejected model would be more confident than the data). What "
            f"would decide it: {NEXT_STEPS['misfit']} — {misfit_advice(v)}"
        )
    pb = pct(v.p_tilt_beyond_spec)
    p_ok = pct((v.p_within_tolerance or {}).get("all"))
    p_out = pct((v.p_out_of_tolerance or {}).get("any"))
    failed = ", ".join(v.failed)
    p_changed = v.p_changed or {}
    changed = v.changed or sorted(p_changed, key=lambda n: -p_changed[n])[:1]
    scope, prior_note = _angle_scope(v)
    if v.verdict == "accept":
        text = "Accept the unit: every measured coefficient is within its tolerance."
        if (v.p_tilt_beyond_spec or 0.0) > 0.5:
            text += (
                f" The table is probably out of its {spec} levelling spec{scope} (P {_is(pb)}): "
                "re-level it before the next calibration."
            )
        return text + prior_note
    if v.verdict == "suspect-turntable":
        return (
            f"Re-level the turntable and recalibrate. The failure of {failed} is explained by "
            f"the table's tilt: P(table beyond its {spec} spec{scope}) {_is(pb)}; with the tilt "
            f"removed every coefficient is within tolerance with probability {p_ok} "
            f"({_corrected(v.failed, v)}, {100 * v.credible:g} % intervals)." + prior_note
        )
    if v.verdict == "reject-unit":
        return _reject_words(v, spec, scope, pb, p_out, changed, prior_note)
    if v.verdict == "turntable-and-unit":
        return (
            f"Re-level the turntable, and reject the unit: the table is beyond its {spec} "
            f"spec{scope} (P {_is(pb)}) and even with the tilt removed the unit is out of "
            f"tolerance (P {_is(p_out)}); changed: {_coef_list(changed, v)}." + prior_note
        )
    return _inconclusive_words(v, spec, scope, pb, p_out, prior_note)


def misfit_advice(v: UnitVerdict) -> str:
    """What to check when no explanation fits (the report's section 2 of a
    withheld unit).

    Parameters
    ----------
    v : UnitVerdict
        The unit's verdict (:class:`~.results.UnitVerdict`).

    Returns
    -------
    str
    """
    worst = ", ".join(v.fit.worst[:4]) or "no single value stands out: the whole set"
    if v.data.startswith("raw"):
        where = (
            "the outputs named — a position measured in the wrong orientation or exchanged "
            "with another, a channel read into the wrong column, a transient at that position"
        )
    else:
        where = (
            "the coefficients named — their units and form (unit.form), the serial (another "
            "unit's reference?), the scheme the calibration used"
        )
    return (
        f"Check {where}. Furthest from the best explanation: {worst}. Then repeat the "
        "calibration; with the raw per-position outputs (--raw) the positions at fault are named."
        if not v.data.startswith("raw")
        else f"Check {where}. Furthest from the best explanation: {worst}. Then repeat the "
        "calibration at those positions."
    )


def warnings(v: UnitVerdict) -> list[str]:
    """Facts a reviewer must see next to the verdict.

    Parameters
    ----------
    v : UnitVerdict
        The unit's verdict (:class:`~.results.UnitVerdict`).

    Returns
    -------
    list of str
    """
    out = []
    for key, a in ({} if v.withheld else v.tilt).items():
        name = key.split("_")[0]
        if not a.sampled:
            note = CONVENTIONS[v.convention].fixed_angle_note
            out.append(f"The tilt angle {name} is not sampled: {note}.")
        elif not a.identified:
            if a.sd_within_modes > 0.5 * a.prior_sd:
                what = (
                    "hardly at all (its posterior is about as wide as its prior): its interval "
                    "restates the prior, not a measurement"
                )
            else:
                what = (
                    f"only to ±{a.sd_within_modes:.0f}″ (posterior standard deviation), coarser "
                    "than the "
                    f"±{v.turntable_spec_arcsec:g}″ levelling spec: this angle cannot tell a "
                    "level table from a tilted one, and P(beyond spec) leaves it out"
                )
            out.append(f"The data constrain the tilt angle {name} {what}.")
    if v.pool is not None:
        where = ", ".join(f"{c} {x}" for c, x in v.pool.items())
        if v.pool_excluded:
            out.append(
                f"Left out of the pooled tilt of {where}: the pooled model does not fit this "
                "unit's data, so it is attributed alone."
            )
        elif v.units_sharing > 1:
            out.append(
                f"The tilt is pooled over the {v.units_sharing} units of {where}: the table's "
                "tilt and P(beyond spec) are given all their data, and this unit's "
                "probabilities are conditioned on that shared tilt."
            )
    if v.cause_identifiable_reason:
        out.append(f"Cause not identifiable from the data alone: {v.cause_identifiable_reason}.")
    if v.fit.misfit:
        worst = ", ".join(v.fit.worst[:4]) or "no single value"
        out.append(
            f"The measurement fits no explanation: χ² = {v.fit.chi2:.1f} on {v.fit.dof} "
            f"degrees of freedom, p = {v.fit.p_value:.2g}; worst: {worst}."
        )
    if v.fit.implausible:
        out.append(
            f"{', '.join(v.fit.implausible)}: more than 20 standard deviations from the "
            "reference under every explanation — check the data (units, form, unit serial)."
        )
    for s in v.prior_sensitivity:
        if s.verdict_changed:
            out.append(
                f"The verdict depends on the priors: with {s.label} (p_change = "
                f"{s.p_change:.3g}, prior_beyond_spec = {s.prior_beyond_spec:.3g}) it would be "
                f"{s.verdict}."
            )
    out += [f"Sampler: {n}" for n in v.diagnostics.notes]
    return out


def with_words(v: UnitVerdict) -> UnitVerdict:
    """The verdict with its recommendation and warnings filled in.

    Parameters
    ----------
    v : UnitVerdict
        The unit's verdict (:class:`~.results.UnitVerdict`).

    Returns
    -------
    UnitVerdict
        A copy.
    """
    return v.model_copy(update={"recommendation": recommendation(v), "warnings": warnings(v)})


__all__ = [
    "decision_rule",
    "misfit_advice",
    "pct",
    "recommendation",
    "stated",
    "warnings",
    "with_words",
]
