"""The design study's ranking and levers (:mod:`.design`): the schemes ranked at the table's
levelling spec, the largest spec that meets both risk targets, the constraint that binds the
best scheme, and the levers in words with their numbers (the guard band, the levelling spec,
the IEEE 1293 terms).
"""

from __future__ import annotations

import numpy as np

from ..physics.coefficients import COEFFICIENTS, convert
from ..physics.ieee1293 import observability
from ..physics.schemes import SCHEMES, build_scheme

#: A left-out term whose bias is at least this share of a tolerance half-width matters.
TERM_SHARE = 0.1


def term_effects(setup, scheme) -> dict | None:
    """What the configured IEEE 1293 terms do on a scheme, exactly
    (:func:`mcal.physics.ieee1293.observability`): which it identifies when fitted together,
    and, left out of the linear fit, the bias each nonzero one leaves per coefficient in the
    config's form with its share of the tolerance half-width.

    Parameters
    ----------
    setup : CampaignSetup
        The campaign's config resolved for the analysis (``model.terms``, ``model.values``,
        tolerances).
    scheme : Scheme
        The scheme.

    Returns
    -------
    dict or None
        ``identified`` (names), ``unidentified`` (name to what it is confounded with) and
        ``biases``; None without terms.
    """
    terms = setup.terms
    if not terms:
        return None
    o = observability(scheme, terms)
    values = setup.term_values
    lower, upper = setup.limits
    k1 = convert(setup.nominal, setup.form, "output")[3:6]
    biases = []
    for a in o.aliases:
        v = values.get(a.term, 0.0)
        if not v:
            continue
        i = COEFFICIENTS.index(a.coefficient)
        # the factor is in the normalised form (K0 in g, k1 relative, e in rad): a scale
        # factor, or any coefficient of the output form, carries k1 of its accelerometer
        axis = "xyz".index(a.coefficient.split("_")[1][0])
        scale = k1[axis] if (setup.form == "output" or a.coefficient.startswith("k1")) else 1.0
        bias = a.factor * v * scale
        half = 0.5 * (upper[i] - lower[i])
        share = abs(bias) / half if np.isfinite(half) and half > 0 else None
        biases.append(
            {"term": a.term, "coefficient": a.coefficient, "bias": float(bias), "share": share}
        )
    return {
        "identified": [n for n, ok in o.identified.items() if ok],
        "unidentified": {n: why for n, why in o.confounded.items()},
        "biases": biases,
    }


def terms_lever(schemes: dict, best: str, setup) -> str | None:
    """The IEEE 1293 terms as a lever: the left-out terms whose bias matters
    (≥ :data:`TERM_SHARE` of a tolerance) on the best scheme, and the schemes, of the study and
    of the named tumbles, that identify every configured term with a nonzero value.

    Parameters
    ----------
    schemes : dict of str to dict
        The design's record of each scheme.
    best : str
        The best scheme's name.
    setup : CampaignSetup
        The campaign's config resolved for the analysis
        (:func:`mcal.config.resolve.campaign_setup`).

    Returns
    -------
    str or None
        The lever in words; None where no term matters.
    """
    effects = schemes[best].get("terms")
    if not effects:
        return None
    big = [b for b in effects["biases"] if b["share"] is not None and b["share"] >= TERM_SHARE]
    if not big:
        return None
    worst = max(big, key=lambda b: b["share"])
    needed = {n for n, v in setup.term_values.items() if v}
    separating = [n for n, v in schemes.items() if needed <= set(v["terms"]["identified"])]
    for n in SCHEMES:
        if n.startswith("tumble-") and n not in schemes:
            e = term_effects(setup, build_scheme(n))
            if e is not None and needed <= set(e["identified"]):
                separating.append(n)
    return (
        f"the IEEE 1293 terms: left out of the fit, {worst['term']} moves "
        f"{worst['coefficient']} by {worst['bias']:.3g} ({100 * worst['share']:.0f} % of its "
        f"tolerance half-width) on {best}"
        + (f" and {len(big) - 1} more term effect(s) of 10 % or more" if len(big) > 1 else "")
        + f"; {', '.join(separating[:3]) or 'no named scheme'} identif"
        + ("ies" if len(separating[:3]) == 1 else "y")
        + " every configured term (mcal calibrate does not fit them yet)"
    )


def row_at(scheme: dict, spec: float) -> dict:
    """The scheme's risk row at the spec of its grid nearest ``spec``.

    Parameters
    ----------
    scheme : dict
        The design's record of one scheme (its ``risks`` rows).
    spec : float
        The levelling spec [arcsec].

    Returns
    -------
    dict
    """
    return min(scheme["risks"], key=lambda r: abs(r["spec_arcsec"] - spec))


def rank_schemes(schemes: dict, spec: float, producer: float, consumer: float) -> list[dict]:
    """The schemes at the table's levelling spec, best first: by how many
    times the worse of the two joint risks exceeds its target (max(R_C/target, R_P/target);
    below 1 both are met), then by R_C, then by R_P. A plain R_C-then-R_P order would put a
    scheme first whose R_P is 47 % (the seed paper's six positions on the demo lot) for a 0.1 %
    lower R_C.

    Parameters
    ----------
    schemes : dict of str to dict
        The design's record of each scheme (its ``risks`` rows, one per spec).
    spec : float
        The table's levelling spec [arcsec] (a spec of the curves' grid).
    producer, consumer : float
        The joint risk targets, probabilities.

    Returns
    -------
    list of dict
        Per scheme, best first: ``scheme``, ``spec_arcsec``, ``consumer_risk``,
        ``producer_risk``, ``worst_over_target`` and ``tur_min``.
    """
    rows = []
    for name, v in schemes.items():
        r = row_at(v, spec)
        rc, rp = r["consumer_risk"]["rate"], r["producer_risk"]["rate"]
        rows.append(
            {
                "scheme": name,
                "spec_arcsec": r["spec_arcsec"],
                "consumer_risk": rc,
                "producer_risk": rp,
                "worst_over_target": max(rc / consumer, rp / producer),
                "tur_min": r.get("tur_min"),
            }
        )
    return sorted(
        rows, key=lambda r: (r["worst_over_target"], r["consumer_risk"], r["producer_risk"])
    )


def binding_constraint(schemes, ranking, spec, producer, consumer, setup, guard=None) -> tuple:
    """What limits the best scheme, the unit (its spread under the
    rule, the measurement's U) or the tilt, in words with its numbers, and the levers that would
    move it.

    Parameters
    ----------
    schemes : dict of str to dict
        The design's record of each scheme.
    ranking : list of dict
        :func:`rank_schemes`.
    spec : float
        The table's levelling spec [arcsec].
    producer, consumer : float
        The joint risk targets.
    setup : CampaignSetup
        The campaign's config resolved for the analysis (its decision rule).
    guard : dict, optional
        :func:`~.design.guard_lever`'s band for the best scheme at ``spec``.

    Returns
    -------
    binding : str
        The constraint in words.
    levers : list of str
        The levers with their numbers.
    """
    best = ranking[0]["scheme"]
    v = schemes[best]
    level = v["risks"][0]  # the smallest spec of the grid: a level table when it is 0
    at = row_at(v, spec)
    rc0, rp0 = level["consumer_risk"]["rate"], level["producer_risk"]["rate"]
    conf = level["p_conforming"]["rate"]
    tur, worst = level.get("tur_min"), level.get("tur_min_coefficient")
    tur_words = f"; the smallest TUR is {tur:.2g} ({worst})" if tur is not None else ""
    rule = setup.decision_rule
    levers = []
    if rc0 > consumer or rp0 > producer:
        binding = (
            f"the unit, not the tilt: even on a level table ({level['spec_arcsec']:g}″) {best} "
            f"has R_C = {rc0:.3g} (target {consumer:g}) and R_P = {rp0:.3g} (target "
            f"{producer:g}), from the lot's spread (P(conforming) = {conf:.3g}) under the "
            f"{rule.rule} rule and the measurement's U{tur_words}"
        )
        if rc0 > consumer and guard is not None:
            levers.append(guard_words(guard, consumer, producer))
        levers.append(
            "a smaller U (more samples per position, a scheme with more positions)" + tur_words
        )
        if conf < 0.999:
            levers.append(
                f"a narrower lot (P(conforming) = {conf:.3g}): fewer units near the limits"
            )
    elif v["max_spec_arcsec"] is not None and v["max_spec_arcsec"] < spec:
        binding = (
            f"the tilt: {best} meets both targets up to ±{v['max_spec_arcsec']:.3g}″, tighter "
            f"than the table's ±{spec:g}″ (there R_C = {at['consumer_risk']['rate']:.3g}, "
            f"R_P = {at['producer_risk']['rate']:.3g})"
        )
        levers.append(f"re-level the table to ±{v['max_spec_arcsec']:.3g}″")
        if guard is not None and at["consumer_risk"]["rate"] > consumer:
            levers.append(guard_words(guard, consumer, producer))
    else:
        binding = (
            f"none: {best} meets both targets at the table's ±{spec:g}″ (R_C = "
            f"{at['consumer_risk']['rate']:.3g}, R_P = {at['producer_risk']['rate']:.3g})"
        )
    return binding, levers


def guard_words(g: dict, consumer: float, producer: float) -> str:
    """The guard-band lever in words with its numbers.

    Parameters
    ----------
    g : dict
        :func:`~.design.guard_lever`'s record.
    consumer, producer : float
        The joint risk targets.

    Returns
    -------
    str
    """
    rc, rp, rp0 = (g[k]["rate"] for k in ("consumer_risk", "producer_risk", "producer_risk_simple"))
    if not g["feasible"]:
        return (
            f"a guard band alone cannot meet R_C ≤ {consumer:g} for {g['scheme']} at "
            f"±{g['spec_arcsec']:g}″: it would need w = {g['r']:.3g}·U, wider than a tolerance"
        )
    cost = "within" if rp <= producer else "over"
    return (
        f"a guard band w = {g['r']:.3g}·U (decision.rule: guarded, guard.r: {g['r']:.3g}) "
        f"brings {g['scheme']}'s R_C at ±{g['spec_arcsec']:g}″ to {rc:.3g} (target "
        f"{consumer:g}) at the cost of R_P {rp0:.3g} → {rp:.3g} ({cost} its target {producer:g})"
    )


def largest_spec(curve: list[dict], producer: float, consumer: float) -> float | None:
    """The largest levelling spec of a risk curve's grid that meets both
    targets at it and at every smaller spec.

    Parameters
    ----------
    curve : list of dict
        :func:`~.design.scheme_curves`' ``curve`` rows, in increasing spec.
    producer, consumer : float
        The joint risk targets.

    Returns
    -------
    float or None
        The spec [arcsec]; None when even the smallest (the noise alone) misses a target.
    """
    best = None
    for row in curve:
        ok = row["producer_risk"]["rate"] <= producer and row["consumer_risk"]["rate"] <= consumer
        if not ok:
            break
        best = row["spec_arcsec"]
    return best


__all__ = [
    "TERM_SHARE",
    "binding_constraint",
    "guard_words",
    "largest_spec",
    "rank_schemes",
    "row_at",
    "term_effects",
    "terms_lever",
]
