"""The verdict of one unit from its tilt fit (:func:`summarise`): the posterior numbers under
the configured priors and the sensitivity check's variants, the convergence checks, the
posterior predictive fit check, the data-alone comparison of the pure explanations, and the
typed :class:`~.results.UnitVerdict` with its summaries per coefficient and per angle.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from ..._repr import compact
from ...conformity import conformance_probability
from ...physics.coefficients import COEFFICIENTS, UNITS, group_of
from .checks import data_alone, fit_check
from .decision import DecisionInput, decide
from .full import zeta_changed
from .numbers import CommonNumbers, Numbers, chain_p_beyond, numbers, pilot_p_beyond, within_mode_sd
from .posterior import PILOT_SLACK, TiltFit, UnitData
from .priors import ANGLES, PATTERNS, X_INDEX
from .problem import InferenceProblem
from .results import (
    AngleSummary,
    CoefficientSummary,
    Diagnostics,
    Interval,
    SensitivityCase,
    UnitVerdict,
)

#: The prior variants of the sensitivity check: (label, factor on the odds of p_change,
#: factor on the odds of prior_beyond_spec). Odds, so that a probability of 0.5 can double.
VARIANTS = (
    ("p_change halved", 0.5, 1.0),
    ("p_change doubled", 2.0, 1.0),
    ("prior_beyond_spec halved", 1.0, 0.5),
    ("prior_beyond_spec doubled", 1.0, 2.0),
)
#: Importance-sampling ESS below this: the proposal missed the posterior (not converged).
MIN_IMPORTANCE_ESS = 200
#: Allowed disagreement of the chain's P(beyond) with the importance estimate (a cross-check
#: for a missed mode, beyond the Monte Carlo errors of both).
CHAIN_SLACK = 0.05
#: Why the cause cannot be told from the data alone.
CAUSE_REASONS = {
    "rotation-symmetry": (
        "in the body convention a rotation of the unit's axes on the table is exactly a tilt: "
        "a tilt alone and a level table with {changes} changed fit the data equally well, so "
        "only the priors (p_change, prior_beyond_spec) could tell them apart"
    ),
    "pure-explanations-tie": (
        "a tilt alone and a level table with {changes} changed fit the data equally well, so "
        "only the priors (p_change, prior_beyond_spec) could tell them apart"
    ),
    "no-tilt-information": (
        "with this scheme and convention the data carry no information on the tilt (its "
        "first-order effect cancels), so P(beyond spec) restates the prior"
    ),
}


@dataclass(frozen=True)
class UnitAttribution:
    """One unit's verdict with the posterior samples behind it (for files and plots).

    Attributes
    ----------
    verdict : UnitVerdict
        The verdict (:class:`~.results.UnitVerdict`).
    posterior : pandas.DataFrame
        The tilt's posterior draws: alpha/beta/gamma_arcsec.
    corner : ndarray[n, d]
        The free angles' draws, thinned, for the corner plot [arcsec].
    corner_labels : tuple of str
        Their labels.
    """

    verdict: UnitVerdict
    posterior: pd.DataFrame = field(repr=False)  # tilt samples: alpha/beta/gamma_arcsec
    corner: np.ndarray = field(repr=False)  # [n, d] free angles, thinned, for the corner plot
    corner_labels: tuple[str, ...] = ()

    def __repr__(self) -> str:
        """One line: the verdict's (the posterior samples are not printed)."""
        return compact("UnitAttribution", repr(self.verdict), posterior_samples=len(self.posterior))


def odds_scaled(p, factor: float):
    """The probability whose odds are a factor times those of p.

    Parameters
    ----------
    p : float or ndarray
        Probabilities in [0, 1].
    factor : float
        The odds' factor, > 0.

    Returns
    -------
    float or ndarray
        p f / (1 − p + p f).
    """
    o = np.asarray(p, dtype=float) / (1.0 - np.asarray(p, dtype=float)) * factor
    return o / (1.0 + o)


# --- summaries of one unit ----------------------------------------------------------------------


def _interval(x: np.ndarray, credible: float) -> Interval:
    lo, med, hi = np.quantile(x, [(1 - credible) / 2, 0.5, (1 + credible) / 2])
    return Interval(median=float(med), lo=float(lo), hi=float(hi))


def _within(draws: np.ndarray, problem: InferenceProblem) -> np.ndarray:
    """P(true coefficient within tolerance) per coefficient and 'all' (index 12), [13]."""
    ok = (draws >= problem.lower) & (draws <= problem.upper)
    return np.append(ok.mean(axis=0), ok.all(axis=1).mean())


def _map_patterns(fit: TiltFit, k: int, problem: InferenceProblem) -> np.ndarray:
    """The most probable change pattern of each accelerometer at the posterior mode, [3]."""
    if fit.map_terms is not None:
        return np.argmax(fit.map_terms[k] + problem.unit.log_pattern_prior, axis=-1)

    assert fit.map_zeta is not None  # the full path keeps its mode
    changed = zeta_changed(fit.map_zeta[None], problem.unit, problem.shape)[0] > 0.5
    blocks = changed[X_INDEX]  # [3, 4]
    return np.array([int(np.flatnonzero((PATTERNS == blocks[i]).all(axis=1))[0]) for i in range(3)])


def _decision_input(
    problem, measured_fails, num: Numbers, converged, misfit, informative, undecided
):
    p_all = _within(num.draws, problem)[12]
    return DecisionInput(
        measured_fails=measured_fails,
        p_beyond=num.p_beyond,
        p_any_out=1.0 - p_all,
        converged=converged,
        misfit=misfit,
        tilt_informative=informative,
        log_lr_beyond=num.log_lr_beyond,
        data_undecided=undecided,
    )


def _convergence(fit: TiltFit, main: Numbers, tilt, beyond_idx: list[int]):
    """(converged, notes, P(beyond) of the cross-check): the chain's or the importance
    sampler's own convergence, the importance ESS floor, and the agreement of the pilot's (or
    the re-weighted chain's) P(beyond) with the final estimate.
    """
    notes = list(fit.chain.notes)
    converged = fit.chain.converged
    if fit.pilot is not None:  # adaptive importance sampling: its pilot is the cross-check
        p_chain, se_pilot = pilot_p_beyond(fit, tilt, beyond_idx)
        ess_chain = 0.0
        if (
            beyond_idx
            and abs(p_chain - main.p_beyond)
            > 4 * np.hypot(se_pilot, main.p_beyond_se) + PILOT_SLACK
        ):
            converged = False
            notes.append(
                f"P(beyond spec) is {main.p_beyond:.3f} by the final importance draws but "
                f"{p_chain:.3f} by the pilot's: a mode may be missing"
            )
    else:
        p_chain, efficiency = chain_p_beyond(fit, tilt, beyond_idx)
        ess = fit.chain.ess
        ess_chain = efficiency * float(np.min(ess)) if ess is not None else 0.0
    if main.importance_ess < MIN_IMPORTANCE_ESS:
        converged = False
        notes.append(
            f"importance sampling effective sample size {main.importance_ess:.0f} is below "
            f"{MIN_IMPORTANCE_ESS}: the proposal does not cover the posterior"
        )
    if ess_chain > 0:
        # A missed mode shows as a gross disagreement; the chain rarely visits a region the
        # prior boosts (just inside the spec), so its count gets a floor of one sample and
        # the check a slack of 0.05.
        var_chain = (p_chain * (1 - p_chain) + 1.0 / ess_chain) / ess_chain
        band = 4 * np.sqrt(main.p_beyond_se**2 + var_chain) + CHAIN_SLACK
        if abs(p_chain - main.p_beyond) > band:
            converged = False
            notes.append(
                f"P(beyond spec) is {main.p_beyond:.3f} by importance sampling but "
                f"{p_chain:.3f} from the re-weighted chain: a mode may be missing"
            )
    return converged, notes, p_chain


def _sensitivity(problem, fit, k, liks, crn, beyond_idx, decided, verdict: str):
    """The verdict under each of :data:`VARIANTS`' priors, with the same draws (common random
    numbers), so that a change of verdict is the prior's, not Monte Carlo noise. ``decided``:
    the posterior numbers to (decision input, decision), the fit's other evidence fixed.
    """
    tilt, prior = problem.tilt, problem.unit
    sensitivity = []
    for label, fc, fb in VARIANTS:
        up = prior.with_p_change(odds_scaled(prior.p_change, fc))
        tp = tilt.with_beyond(float(odds_scaled(tilt.prior_beyond_spec, fb)))
        num = numbers(fit, k, liks, tp, up, crn, problem.shape, beyond_idx)
        xv, dv = decided(num)
        sensitivity.append(
            SensitivityCase(
                label=label,
                p_change=float(np.mean(up.p_change)),
                prior_beyond_spec=tp.prior_beyond_spec,
                verdict=dv.verdict,
                p_tilt_beyond_spec=num.p_beyond if beyond_idx else None,
                p_out_of_tolerance_any=xv.p_any_out,
                verdict_changed=dv.verdict != verdict,
            )
        )
    return sensitivity


def _coefficient_summaries(problem, unit, main: Numbers, within, residuals: dict, lik):
    """Each coefficient's summary: the measurement against its tolerance (with the decision
    rule's statement, u, U and p_c where one is configured), P(changed), P(within tolerance)
    and the corrected value's interval.
    """
    checked = problem.checked
    passes = problem.measured_passes(unit.measured)
    statements = problem.statements(unit.measured)
    acc = problem.acceptance
    if acc is not None:
        p_c = np.asarray(
            conformance_probability(unit.measured, acc.u, problem.lower, problem.upper).p_c
        )
    coefficients = {}
    for j, name in enumerate(COEFFICIENTS):
        extra: dict[str, Any] = {}
        if acc is not None and checked[j]:
            assert statements is not None  # a decision rule gives a statement per coefficient
            extra = dict(
                decision=statements[j],
                u=float(acc.u[j]),
                U=float(acc.U[j]),
                k=float(acc.rule.k),
                guard_band=float(acc.w[j]),
                conformance_probability=float(p_c[j]),
            )
        coefficients[name] = CoefficientSummary(
            **extra,
            unit=UNITS[problem.form][group_of(name)],
            measured=float(unit.measured[j]),
            lower=float(problem.lower[j]) if np.isfinite(problem.lower[j]) else None,
            upper=float(problem.upper[j]) if np.isfinite(problem.upper[j]) else None,
            tolerance=problem.tolerances[j],
            measured_passes=bool(passes[j]) if checked[j] else None,
            p_changed=float(main.p_changed[j]),
            p_within_tolerance=float(within[j]) if checked[j] else None,
            corrected=_interval(main.draws[:, j], problem.credible),
            standardised_residual=residuals.get(name, float("nan"))
            if lik.obs.kind == "coefficients"
            else None,
        )
    return coefficients


def _tilt_summaries(problem, theta, sd, sd_modes, identified: dict) -> dict:
    """Each angle's posterior summary (median and interval, sd within and across modes,
    P(beyond spec)) against its prior sd.
    """
    tilt, spec = problem.tilt, problem.spec_arcsec
    tilt_summary = {}
    prior_sd = tilt.std
    for j, a in enumerate(ANGLES):
        sampled = j in tilt.free
        iv = _interval(theta[:, j], problem.credible)
        tilt_summary[f"{a}_arcsec"] = AngleSummary(
            median=iv.median,
            lo=iv.lo,
            hi=iv.hi,
            sd=float(sd[j]),
            sd_within_modes=float(sd_modes[j]),
            prior_sd=float(prior_sd[j]),
            p_beyond_spec=float(np.mean(np.abs(theta[:, j]) > spec)) if sampled else None,
            identified=identified[a],
            sampled=sampled,
        )
    return tilt_summary


def _diagnostics(fit: TiltFit, main: Numbers, tilt, converged, p_chain, beyond_idx, notes):
    """The sampler's diagnostics of the verdict (the free angles' only)."""
    names = [f"{a}_arcsec" for a in ANGLES]
    d = fit.chain.diagnostics(names)
    return Diagnostics(
        steps=d["steps"],
        walkers=d["walkers"],
        acceptance_fraction=d["acceptance_fraction"],
        sampler=d["sampler"],
        converged=bool(converged),
        autocorrelation_time=_free_only(d["autocorrelation_time"], tilt.free),
        effective_sample_size=_free_only(d["effective_sample_size"], tilt.free),
        importance_ess=round(main.importance_ess, 1),
        log_evidence=main.log_z,
        log_evidence_se=main.log_z_se,
        p_tilt_beyond_spec_chain=p_chain if beyond_idx else None,
        notes=notes,
    )


def _probabilities(main: Numbers, within, checked, beyond_idx, t: float) -> dict:
    """The verdict's probabilities (each conditional on the data, under the priors):
    P(beyond spec) over the identified angles, P(changed) per coefficient, P(within and out
    of tolerance) per checked coefficient and jointly, and the coefficients changed at the
    threshold ``t``.
    """
    return {
        "p_tilt_beyond_spec": main.p_beyond if beyond_idx else None,
        "p_tilt_beyond_spec_se": main.p_beyond_se if beyond_idx else None,
        "beyond_spec_angles": [ANGLES[j] for j in beyond_idx],
        "p_changed": {n: float(v) for n, v in zip(COEFFICIENTS, main.p_changed, strict=True)},
        "p_within_tolerance": {
            **{n: float(within[j]) for j, n in enumerate(COEFFICIENTS) if checked[j]},
            "all": float(within[12]),
        },
        "p_out_of_tolerance": {
            **{n: float(1 - within[j]) for j, n in enumerate(COEFFICIENTS) if checked[j]},
            "any": float(1 - within[12]),
        },
        "changed": [n for n, v in zip(COEFFICIENTS, main.p_changed, strict=True) if v >= t],
    }


def _cause(informative: bool, tie: bool, convention: str) -> str | None:
    """Why the cause is not identifiable from the data alone (a key of
    :data:`CAUSE_REASONS`), or None when it is.
    """
    if not informative:
        return "no-tilt-information"
    if tie:
        return "rotation-symmetry" if convention == "body" else "pure-explanations-tie"
    return None


def _settings(problem: InferenceProblem, unit: UnitData, units_sharing: int) -> dict:
    """The verdict's record of what it was computed with: the priors' parameters, the
    threshold and credible level, the table's spec and convention, the sharing, the data.
    """
    return {
        "prior_beyond_spec": problem.tilt.prior_beyond_spec,
        "p_change": float(np.mean(problem.unit.p_change)),
        "threshold": problem.threshold,
        "credible": problem.credible,
        "turntable_spec_arcsec": problem.spec_arcsec,
        "convention": problem.convention,
        "shared_tilt": units_sharing > 1,
        "units_sharing": units_sharing,
        "measured": {n: float(v) for n, v in zip(COEFFICIENTS, unit.measured, strict=True)},
    }


def summarise(
    problem: InferenceProblem,
    unit: UnitData,
    k: int,
    fit: TiltFit,
    liks: list,
    crn: CommonNumbers,
    units_sharing: int = 1,
) -> UnitAttribution:
    """The verdict of one unit of a fit: its probabilities (conditional on the
    data, under the stated priors, and under the other reasonable priors), the checks (fit,
    convergence, identifiability, the data-alone comparison) and the decision.

    Parameters
    ----------
    problem : InferenceProblem
        The problem.
    unit : UnitData
        The unit.
    k : int
        Its index in the fit.
    fit : TiltFit
        The fit (one unit, or several sharing the tilt).
    liks : list of SpikeSlabLikelihood
        The fit's units' likelihoods.
    crn : CommonNumbers
        The resampling's common random numbers.
    units_sharing : int
        The units sharing the tilt.

    Returns
    -------
    UnitAttribution
        The verdict (probabilities withheld where the fit check rejects the model), the tilt's
        posterior draws [arcsec] and the corner plot's data.
    """
    tilt, prior = problem.tilt, problem.unit
    t = problem.threshold
    main = numbers(fit, k, liks, tilt, prior, crn, problem.shape)
    beyond_idx = main.beyond_angles
    informative = bool(main.identified)
    identified = {a: j in main.identified for j, a in enumerate(ANGLES)}
    theta = main.theta  # posterior draws of the tilt
    sd = theta.std(axis=0)
    sd_modes = within_mode_sd(theta, fit.modes, tilt.free)
    within = _within(main.draws, problem)

    converged, notes, p_chain = _convergence(fit, main, tilt, beyond_idx)

    patterns = _map_patterns(fit, k, problem)
    # the closed form's best-fitting mode (its patterns are those at it); the full path's first
    mode = fit.chain.map_point if fit.map_terms is not None else fit.modes[0]
    check, residuals = fit_check(problem, liks[k], mode, patterns, len(beyond_idx))
    measured_fails = bool(problem.failed(unit.measured))
    alone = data_alone(problem, liks[k], np.vstack([mode[None], fit.modes]))
    tie = alone.undecided(t)

    def decided(num: Numbers):
        x = _decision_input(problem, measured_fails, num, converged, check.misfit, informative, tie)
        return x, decide(x, t)

    _, decision = decided(main)
    sensitivity = _sensitivity(problem, fit, k, liks, crn, beyond_idx, decided, decision.verdict)

    cause = _cause(informative, tie, problem.convention)
    changes = ", ".join(alone.change_pattern) or "no coefficient"

    failed = problem.failed(unit.measured)
    coefficients = _coefficient_summaries(problem, unit, main, within, residuals, liks[k])
    tilt_summary = _tilt_summaries(problem, theta, sd, sd_modes, identified)
    names = [f"{a}_arcsec" for a in ANGLES]
    diagnostics = _diagnostics(fit, main, tilt, converged, p_chain, beyond_idx, notes)
    verdict = UnitVerdict(
        serial=unit.serial,
        data="raw per-position outputs" if unit.raw is not None else "coefficients",
        verdict=decision.verdict,
        reasons=list(decision.reasons),
        qualifiers=list(decision.qualifiers),
        measured_fails=measured_fails,
        failed=failed,
        **_probabilities(main, within, problem.checked, beyond_idx, t),
        coefficients=coefficients,
        tilt=tilt_summary,
        identifiable=identified,
        cause_identifiable=cause is None,
        cause_identifiable_reason=CAUSE_REASONS[cause].format(changes=changes) if cause else None,
        data_alone=alone.record(tie),
        fit=check,
        prior_sensitivity=sensitivity,
        verdict_robust=not any(s.verdict_changed for s in sensitivity),
        log_bayes_factor_beyond_within=main.log_z_beyond - main.log_z_within,
        log_bayes_factor_se=main.log_bf_se if np.isfinite(main.log_bf_se) else None,
        log_likelihood_ratio_beyond_within=main.log_lr_beyond,
        diagnostics=diagnostics,
        **_settings(problem, unit, units_sharing),
    )
    posterior = pd.DataFrame(theta, columns=names)
    thin = max(1, len(theta) // 5000)
    corner = theta[::thin][:, tilt.free]
    if check.misfit:
        verdict, corner = withheld(verdict), corner[:0]  # no figure from a rejected model
    return UnitAttribution(
        verdict=verdict,
        posterior=posterior,
        corner=corner,
        corner_labels=tuple(("α [″]", "β [″]", "γ [″]")[j] for j in tilt.free),
    )


#: The words of :attr:`UnitVerdict.withheld` when the fit check rejects the model.
WITHHELD = "the fit check rejects every explanation"


def withheld(v: UnitVerdict) -> UnitVerdict:
    """A verdict with every posterior probability null, the model that would
    give them failing the fit check; the data, the fit check and the diagnostics stay.

    Parameters
    ----------
    v : UnitVerdict
        The verdict.

    Returns
    -------
    UnitVerdict
        A copy, ``withheld`` set to :data:`WITHHELD`.
    """
    coefficients = {
        n: c.model_copy(update={"p_changed": None, "p_within_tolerance": None, "corrected": None})
        for n, c in v.coefficients.items()
    }
    tilt = {n: a.model_copy(update={"p_beyond_spec": None}) for n, a in v.tilt.items()}
    diagnostics = v.diagnostics.model_copy(update={"p_tilt_beyond_spec_chain": None})
    return v.model_copy(
        update={
            "withheld": WITHHELD,
            "p_tilt_beyond_spec": None,
            "p_tilt_beyond_spec_se": None,
            "p_changed": None,
            "p_within_tolerance": None,
            "p_out_of_tolerance": None,
            "changed": [],
            "coefficients": coefficients,
            "tilt": tilt,
            "diagnostics": diagnostics,
            "prior_sensitivity": [],
            "verdict_robust": None,
            "log_bayes_factor_beyond_within": None,
            "log_bayes_factor_se": None,
            "log_likelihood_ratio_beyond_within": None,
        }
    )


def _free_only(d: dict | None, free) -> dict | None:
    if d is None:
        return None
    keep = {f"{ANGLES[j]}_arcsec" for j in free}
    return {k: v for k, v in d.items() if k in keep}


__all__ = [
    "CAUSE_REASONS",
    "VARIANTS",
    "WITHHELD",
    "UnitAttribution",
    "odds_scaled",
    "summarise",
    "withheld",
]
