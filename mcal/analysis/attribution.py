"""Attribution: is a unit's tolerance failure the turntable's or the unit's? (DESIGN §2.7)

Two explanations of one unit's measurement are compared:

turntable
    the unit is healthy — true coefficients ~ N(reference, reference_sigma²) — and the tilt is
    unknown (``tilt_prior``, wide);
unit
    the table is within its levelling spec (each angle uniform on ±turntable_spec) and the
    unit's coefficients have changed — true coefficients ~ N(reference, changed_sigma²).

Each explanation's evidence Z (the coefficients integrated out in closed form, the tilt by
importance sampling from its emcee posterior) gives P(turntable | data) =
O Z_T / (O Z_T + Z_U) with the prior odds O. With ``shared_tilt`` several units measured on
the same table share one tilt; each unit is then healthy with prior probability O/(1 + O) or
changed, and P(turntable | data) for a unit is its posterior probability of being healthy
(a mixture model over the units, sampled with the one shared tilt).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy.special import expit

from ..engine.distributions import Uniform
from ..physics.coefficients import COEFFICIENTS, UNITS, convert, group_of
from . import sampling
from .inference import (
    ANGLES,
    ARCSEC,
    Hypothesis,
    Observation,
    TiltDesign,
    TiltPrior,
    coefficient_observation,
    coefficients_from_full,
    conditional,
    from_blocks,
    full_log_posterior,
    gauss_newton_start,
    in_u,
    log_marginal,
    raw_observation,
    with_prior,
)
from .parallel import pmap
from .verdict import AcceptanceResult, AngleInterval, CoefficientCheck

#: A posterior standard deviation above this fraction of the prior's restates the prior.
IDENTIFIABLE_RATIO = 0.5
#: Why γ is not sampled in the level convention (printed with its interval).
AZIMUTH_NOTE = (
    "not sampled: in the level convention the azimuth offset γ only turns the tilt direction "
    "in the table frame, which α and β at γ = 0 already span; the data cannot separate it"
)
#: Posterior samples used for the corrected coefficients (thinned from the chain).
CORRECTED_SAMPLES = 4000


@dataclass(frozen=True)
class InferenceSettings:
    """The config's ``inference`` section resolved to numbers (config form, arcsec)."""

    form: str
    reference: np.ndarray  # [12]
    reference_sigma: np.ndarray  # [12]
    changed_sigma: np.ndarray  # [12]
    tilt_prior: TiltPrior
    spec_arcsec: float
    prior_odds: float
    threshold: float
    credible: float
    walkers: int
    steps: int
    max_steps: int
    shared_tilt: bool
    shape: str  # 'normal' or 'uniform'
    method: str  # 'closed-form' or 'full'
    importance_samples: int
    seed: int
    workers: int = 1  # processes for independent fits (see .parallel)

    def hypotheses(self) -> tuple[Hypothesis, Hypothesis]:
        spec = Uniform(-self.spec_arcsec, self.spec_arcsec)
        turntable = Hypothesis(
            "turntable", self.tilt_prior, self.reference, self.reference_sigma, self.form
        )
        # The unit explanation's table is within spec; an angle that is not sampled (γ in the
        # level convention) stays fixed.
        unit_tilt = TiltPrior(tuple(d if d.is_fixed else spec for d in self.tilt_prior.angles))
        unit = Hypothesis("unit", unit_tilt, self.reference, self.changed_sigma, self.form)
        return turntable, unit


@dataclass(frozen=True)
class UnitData:
    """One unit's measurement: coefficients in the config's form, optional raw outputs."""

    serial: str
    measured: np.ndarray  # [12]
    raw: np.ndarray | None = None  # [P, 3] outputs per position


@dataclass(frozen=True)
class HypothesisFit:
    name: str
    chain: sampling.Chain
    evidence: sampling.Evidence | None
    coefficients: np.ndarray  # [n, 12] posterior draws of the true coefficients, config form


@dataclass(frozen=True)
class UnitVerdict:
    """Everything inferred about one unit."""

    serial: str
    record: dict  # verdict.json entry
    acceptance: AcceptanceResult
    posterior: pd.DataFrame  # tilt samples per explanation


# --- building blocks ---------------------------------------------------------------------


def observation(unit: UnitData, campaign) -> Observation:
    if unit.raw is not None:
        return raw_observation(unit.raw, campaign.scheme, campaign.simulation_model().noise)
    return coefficient_observation(
        unit.measured, campaign.form, campaign.scheme, campaign.simulation_model().noise
    )


def design_for(unit: UnitData, campaign) -> TiltDesign:
    kind = "raw" if unit.raw is not None else "coefficients"
    return TiltDesign(campaign.scheme, campaign.spec.tilt.convention, kind)


def _clip_to(theta: np.ndarray, prior: TiltPrior) -> np.ndarray:
    out = theta.copy()
    for k, (lo, hi) in enumerate(prior.bounds):
        span = hi - lo if np.isfinite(hi - lo) else 0.0
        out[k] = np.clip(out[k], lo + 1e-6 * span, hi - 1e-6 * span) if span else out[k]
    return out


def _tilt_starts(tilt: TiltPrior, points) -> list[np.ndarray]:
    """Starting points in u: each given θ and its sign flips (symmetric modes appear when the
    tilt enters the data at second order, e.g. 180° pairs in the level convention)."""
    out = []
    for x in points:
        x = np.asarray(x, dtype=float)
        for signs in ((1, 1, 1), (-1, 1, 1), (1, -1, 1), (-1, -1, 1)):
            out.append(tilt.to_u(_clip_to(x * np.array(signs), tilt))[0])
            if not np.any(x[:2]):
                break
    return out


def _sample_tilt(tilt: TiltPrior, lp_theta, starts, s: InferenceSettings, seed: int):
    """Sample a tilt posterior in the unbounded coordinates u; returns the chain with its
    samples mapped back to θ [arcsec], and the evidence."""
    lp_u = in_u(tilt, lp_theta)
    cap = tilt.u_scale()
    modes = sampling.find_modes(lp_u, _tilt_starts(tilt, starts), cap * 1e-3)
    scale = sampling.local_scale(lp_u, modes[0], cap)
    chain = sampling.sample(lp_u, modes, scale, s.walkers, s.steps, s.max_steps, seed)

    def prior_sample(rng, n):
        return tilt.to_u(tilt.sample(rng, n))

    def prior_logpdf(u):
        return tilt.logpdf(tilt.to_theta(u)) + tilt.log_jacobian(u)

    evidence = sampling.log_evidence(
        lp_u,
        chain.samples,
        s.importance_samples,
        seed + 1,
        floor=1e-3 * scale,
        prior=(prior_sample, prior_logpdf),
    )
    notes = chain.notes
    if len(modes) > 1:
        where = "; ".join(", ".join(f"{v:.0f}" for v in tilt.to_theta(m[None])[0]) for m in modes)
        notes = notes + (
            f"{len(modes)} tilt solutions fit about equally well (α, β, γ in ″: "
            f"{where}); the data do not tell them apart",
        )
    theta_chain = dataclasses.replace(
        chain,
        samples=tilt.to_theta(chain.samples),
        map_point=tilt.to_theta(modes[:1])[0],
        notes=notes,
    )
    return theta_chain, evidence


def _closed_form_fit(
    hyp: Hypothesis, design: TiltDesign, obs: Observation, s: InferenceSettings, seed: int
) -> HypothesisFit:
    lp = hyp.log_posterior(design, obs)
    gn = gauss_newton_start(design, obs, hyp.prior)
    chain, evidence = _sample_tilt(hyp.tilt, lp, [np.zeros(3), gn], s, seed)
    coefficients = _coefficient_draws(hyp, design, obs, chain.samples, s.form, seed + 2)
    return HypothesisFit(hyp.name, chain, evidence, coefficients)


def _coefficient_draws(hyp, design, obs, theta, form, seed) -> np.ndarray:
    """True coefficients [n, 12] (config form) drawn from p(c | θ, y) for posterior θ."""
    rng = np.random.default_rng(seed)
    idx = rng.choice(len(theta), size=min(CORRECTED_SAMPLES, len(theta)), replace=False)
    mean, cov = conditional(design(theta[idx]), obs, hyp.prior)  # [n, 3, 4], [n, 3, 4, 4]
    w, V = np.linalg.eigh(cov)  # cov can be a hair from singular: no Cholesky
    L = V * np.sqrt(np.clip(w, 0.0, None))[..., None, :]
    x = mean + (L @ rng.standard_normal(mean.shape + (1,)))[..., 0]
    c_out = from_blocks(np.moveaxis(x, 0, -1))  # [12, n]
    return convert(c_out, "output", form).T


def _full_fit(
    hyp: Hypothesis, design: TiltDesign, obs: Observation, s: InferenceSettings, seed: int
) -> HypothesisFit:
    """The full-dimensional path: emcee over tilt (in u) and the 12 standardised coefficients."""
    if not np.all(np.linalg.eigvalsh(obs.S) > 0):
        from ..errors import ConfigError

        raise ConfigError(
            "inference.method: full needs measurement noise (noise.white > 0): without it the "
            "likelihood of the coefficients is singular"
        )
    tilt = hyp.tilt
    closed = in_u(tilt, hyp.log_posterior(design, obs))
    gn = gauss_newton_start(design, obs, hyp.prior)
    starts = [tilt.to_u(_clip_to(x, tilt))[0] for x in (np.zeros(3), gn)]
    u0 = sampling.find_map(closed, starts, tilt.u_scale() * 1e-3)
    theta0 = tilt.to_theta(u0[None])
    mean, _ = conditional(design(theta0), obs, hyp.prior)
    c0 = convert(from_blocks(np.moveaxis(mean, 0, -1))[:, 0], "output", hyp.form)
    z0 = (c0 - hyp.centre) / hyp.sigma
    if s.shape == "uniform":
        z0 = np.clip(z0, -np.sqrt(3) * 0.99, np.sqrt(3) * 0.99)
    full = full_log_posterior(hyp, design, obs, s.shape)

    def lp(params):
        params = np.atleast_2d(params)
        theta = tilt.to_theta(params[:, :3])
        return full(np.column_stack([theta, params[:, 3:]])) + tilt.log_jacobian(params[:, :3])

    x0 = np.r_[u0, z0]
    scale = sampling.local_scale(lp, x0, np.r_[tilt.u_scale(), np.ones(12)])
    walkers = max(s.walkers, 2 * 15 + 2)
    chain = sampling.sample(lp, x0, scale, walkers + walkers % 2, s.steps, s.max_steps, seed)
    evidence = sampling.log_evidence(
        lp, chain.samples, s.importance_samples, seed + 1, floor=1e-3 * scale
    )
    theta = tilt.to_theta(chain.samples[:, :3])
    c_out = coefficients_from_full(np.column_stack([theta, chain.samples[:, 3:]]), hyp)
    coefficients = convert(c_out.T, "output", hyp.form).T
    tilt_chain = dataclasses.replace(
        chain,
        samples=theta,
        map_point=tilt.to_theta(u0[None])[0],
        tau=None if chain.tau is None else chain.tau[:3],
        ess=None if chain.ess is None else chain.ess[:3],
    )
    return HypothesisFit(hyp.name, tilt_chain, evidence, coefficients)


def fit(hyp, design, obs, s: InferenceSettings, seed: int) -> HypothesisFit:
    if s.method == "full":
        return _full_fit(hyp, design, obs, s, seed)
    return _closed_form_fit(hyp, design, obs, s, seed)


# --- summaries -----------------------------------------------------------------------------


def _interval(x: np.ndarray, credible: float) -> dict:
    lo, med, hi = np.quantile(x, [(1 - credible) / 2, 0.5, (1 + credible) / 2])
    return {"median": float(med), "lo": float(lo), "hi": float(hi)}


def _within(coefficients: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Fraction of draws within the limits, per coefficient and 'all' (index 12), [13]."""
    ok = (coefficients >= lower) & (coefficients <= upper)
    return np.append(ok.mean(axis=0), ok.all(axis=1).mean())


def _checks(measured, campaign, lower, upper, p_within, corrected) -> tuple:
    out = []
    for i, name in enumerate(COEFFICIENTS):
        checked = np.isfinite(lower[i]) or np.isfinite(upper[i])
        tol = campaign.tolerances.get(name)
        unit = UNITS[campaign.form][group_of(name)]
        out.append(
            CoefficientCheck(
                name=name,
                unit=unit,
                measured=float(measured[i]),
                lower=float(lower[i]) if checked else None,
                upper=float(upper[i]) if checked else None,
                tolerance=tol.describe(unit) if tol else None,
                passed=bool(lower[i] <= measured[i] <= upper[i]) if checked else None,
                p_within=float(p_within[i]) if checked else None,
                corrected=tuple(corrected[name].values()),
            )
        )
    return tuple(out)


def _recommendation(
    verdict: str,
    failed: list[str],
    p_within_t: float,
    corrected: dict,
    identifiable: dict,
    s: InferenceSettings,
    converged: bool,
) -> str:
    if verdict == "accept":
        return "Accept the unit: every measured coefficient is within its tolerance."
    if verdict == "suspect-turntable":
        parts = ", ".join(
            f"{n} = {corrected[n]['median']:.6g} [{corrected[n]['lo']:.6g}, "
            f"{corrected[n]['hi']:.6g}]"
            for n in failed
        )
        return (
            f"Re-level the turntable and recalibrate. The failure of {', '.join(failed)} is "
            "explained by the table's tilt; with the tilt removed the coefficients are "
            f"{parts} ({100 * s.credible:g} % intervals), and all of them are within tolerance "
            f"with probability {100 * p_within_t:.1f} %."
        )
    if verdict == "reject-unit":
        return (
            f"Reject the unit: {', '.join(failed)} out of tolerance and not explained by a "
            f"tilt within the table's ±{s.spec_arcsec:g}″ levelling spec; the unit's "
            "coefficients have changed."
        )
    what = []
    if not converged:
        what.append("the sampler did not converge (see the diagnostics): rerun with more steps")
    what.append("re-level the table and recalibrate: if the failure persists, it is the unit")
    if not any(identifiable.values()):
        what.append(
            "the coefficients carry almost no tilt information with this scheme and "
            "convention: calibrate with a heading-diverse scheme (twelve-90, twentyfour) and "
            "pass the raw per-position outputs (--raw) so the tilt is identified by the data"
        )
    else:
        what.append("pass the raw per-position outputs (--raw) to constrain the tilt further")
    return "Inconclusive. What would decide it: " + "; ".join(what) + "."


def summarise(
    unit: UnitData,
    campaign,
    s: InferenceSettings,
    fits: dict,
    p_turntable: float,
    p_unit: float,
    extra: dict | None = None,
) -> UnitVerdict:
    """verdict.json entry, acceptance result and posterior table of one unit."""
    lower, upper = campaign.limits
    t_fit, u_fit = fits["turntable"], fits["unit"]
    theta_t = t_fit.chain.samples
    prior_sd = s.tilt_prior.std
    post_sd = theta_t.std(axis=0)
    free = s.tilt_prior.free
    # An angle is identifiable when the data resolve it at the scale of the question: the
    # posterior standard deviation is within the table's levelling spec.
    identifiable = {
        a: bool(k in free and post_sd[k] <= s.spec_arcsec) for k, a in enumerate(ANGLES)
    }
    tilt = {f"{a}_arcsec": _interval(theta_t[:, k], s.credible) for k, a in enumerate(ANGLES)}
    for k in sorted(set(range(3)) - set(free)):
        tilt[f"{ANGLES[k]}_arcsec"]["note"] = AZIMUTH_NOTE
    beyond_t = float(np.mean(np.any(np.abs(theta_t) > s.spec_arcsec, axis=1)))
    beyond_u = float(np.mean(np.any(np.abs(u_fit.chain.samples) > s.spec_arcsec, axis=1)))
    p_beyond = p_turntable * beyond_t + p_unit * beyond_u
    w_t = _within(t_fit.coefficients, lower, upper)
    w_u = _within(u_fit.coefficients, lower, upper)
    p_within = p_turntable * w_t + p_unit * w_u
    corrected = {
        n: _interval(t_fit.coefficients[:, i], s.credible) for i, n in enumerate(COEFFICIENTS)
    }
    passed = (unit.measured >= lower) & (unit.measured <= upper)
    failed = [n for n, ok in zip(COEFFICIENTS, passed, strict=True) if not ok]
    converged = t_fit.chain.converged and u_fit.chain.converged
    if not failed:
        verdict = "accept"
    elif not converged:
        verdict = "inconclusive"
    elif p_turntable >= s.threshold:
        verdict = "suspect-turntable"
    elif p_unit >= s.threshold:
        verdict = "reject-unit"
    else:
        verdict = "inconclusive"
    warnings = []
    if verdict == "accept" and p_beyond > 0.5:
        warnings.append(
            f"P(|tilt| > {s.spec_arcsec:g}″) = {100 * p_beyond:.1f} %: the table is probably "
            "out of level although the unit passes; re-level it before the next calibration."
        )
    for name, f in fits.items():
        warnings += [f"{name} explanation: {n}" for n in f.chain.notes]
    for k in free:
        lo, hi = s.tilt_prior.bounds[k]
        span = hi - lo
        med = np.median(theta_t[:, k])
        if np.isfinite(span) and min(med - lo, hi - med) < 1e-3 * span:
            warnings.append(
                f"The turntable explanation needs more tilt in {ANGLES[k]} than its prior "
                f"allows (bound {lo if med - lo < hi - med else hi:g}″): its tilt interval sits "
                "on that bound and is not a measurement."
            )
    for k in free:
        if identifiable[ANGLES[k]]:
            continue
        if post_sd[k] > IDENTIFIABLE_RATIO * prior_sd[k]:
            what = "hardly at all (posterior about as wide as the prior): its interval restates "
            what += "the prior, not a measurement"
        else:
            what = (
                f"only to ±{post_sd[k]:.0f}″ (posterior standard deviation), coarser than "
                f"the ±{s.spec_arcsec:g}″ levelling spec: it cannot tell a level table from "
                "a tilted one"
            )
        warnings.append(f"The data constrain the tilt angle {ANGLES[k]} {what}.")
    recommendation = _recommendation(
        verdict, failed, float(w_t[12]), corrected, identifiable, s, converged
    )
    names = [f"{a}_arcsec" for a in ANGLES]
    diagnostics = {name: f.chain.diagnostics(names) for name, f in fits.items()}
    for name, f in fits.items():
        if f.evidence is not None:
            diagnostics[name]["log_evidence"] = f.evidence.log_z
            diagnostics[name]["log_evidence_se"] = f.evidence.se
            diagnostics[name]["importance_ess"] = round(f.evidence.ess, 1)
    diagnostics["converged"] = bool(converged)
    record = {
        "verdict": verdict,
        "p_turntable": p_turntable,
        "p_unit": p_unit,
        "p_within_tolerance": {
            **{
                n: float(p_within[i])
                for i, n in enumerate(COEFFICIENTS)
                if np.isfinite(lower[i]) or np.isfinite(upper[i])
            },
            "all": float(p_within[12]),
        },
        "p_tilt_beyond_spec": p_beyond,
        "tilt": tilt,
        "corrected": corrected,
        "diagnostics": diagnostics,
        "identifiable": identifiable,
        "failed": failed,
        "measured": {n: float(v) for n, v in zip(COEFFICIENTS, unit.measured, strict=True)},
        "data": "raw per-position outputs" if unit.raw is not None else "coefficients",
        "recommendation": recommendation,
        "warnings": warnings,
        **(extra or {}),
    }
    acceptance = AcceptanceResult(
        serial=unit.serial,
        campaign=campaign.name,
        description=campaign.spec.description,
        form=campaign.form,
        convention=campaign.spec.tilt.convention,
        scheme=campaign.scheme.name,
        checks=_checks(unit.measured, campaign, lower, upper, p_within, corrected),
        verdict=verdict,
        p_turntable=p_turntable,
        p_unit=p_unit,
        p_tilt_beyond_spec=p_beyond,
        p_within_all=float(p_within[12]),
        threshold=s.threshold,
        credible=s.credible,
        turntable_spec_arcsec=s.spec_arcsec,
        tilt=tuple(
            AngleInterval(
                a,
                tilt[f"{a}_arcsec"]["median"],
                tilt[f"{a}_arcsec"]["lo"],
                tilt[f"{a}_arcsec"]["hi"],
                identifiable=identifiable[a],
                note=tilt[f"{a}_arcsec"].get("note", ""),
            )
            for a in ANGLES
        ),
        recommendation=recommendation,
        warnings=tuple(warnings),
        diagnostics=_flat_diagnostics(diagnostics),
        posterior=theta_t[:: max(1, len(theta_t) // 5000)][:, free],
        posterior_labels=tuple(("α [″]", "β [″]", "γ [″]")[k] for k in free),
        config_sha256=campaign.sha256,
    )
    frames = []
    for name, f in fits.items():
        df = pd.DataFrame(f.chain.samples, columns=names)
        df.insert(0, "explanation", name)
        frames.append(df)
    return UnitVerdict(unit.serial, record, acceptance, pd.concat(frames, ignore_index=True))


def _flat_diagnostics(d: dict) -> dict:
    out = {}
    for name, v in d.items():
        if not isinstance(v, dict):
            out[name] = "yes" if v is True else ("no" if v is False else v)
            continue
        out[f"{name}: steps × walkers"] = f"{v['steps']} × {v['walkers']}"
        out[f"{name}: acceptance fraction"] = f"{v['acceptance_fraction']:.3f}"
        if v["autocorrelation_time"]:
            out[f"{name}: autocorrelation time [steps]"] = ", ".join(
                f"{k.split('_')[0]} {t:.1f}" for k, t in v["autocorrelation_time"].items()
            )
            out[f"{name}: effective sample size"] = ", ".join(
                f"{k.split('_')[0]} {e}" for k, e in v["effective_sample_size"].items()
            )
        if "log_evidence" in v:
            out[f"{name}: log evidence"] = (
                f"{v['log_evidence']:.3f} ± {v['log_evidence_se']:.3f} "
                f"(importance ESS {v['importance_ess']:.0f})"
            )
        out[f"{name}: converged"] = "yes" if v["converged"] else "no"
    return out


def posterior_odds(log_z_t: float, log_z_u: float, prior_odds: float) -> tuple[float, float]:
    """P(turntable | data), P(unit | data) from the two log evidences."""
    p_t = float(expit(np.log(prior_odds) + log_z_t - log_z_u))
    return p_t, 1.0 - p_t


# --- per unit and shared tilt ------------------------------------------------------------------


def fit_task(task) -> HypothesisFit:
    """One explanation of one unit (a picklable unit of work for :func:`.parallel.pmap`)."""
    return fit(*task)


def attribute_units(
    units: list[UnitData], campaign, s: InferenceSettings, seeds: list[int], progress=None
) -> list[UnitVerdict]:
    """Both explanations for each unit, their evidences and the verdicts, in order.

    The 2 × len(units) fits are independent (explanation k of a unit with seed ``seed`` uses
    ``seed + 10 k``) and run on ``s.workers`` processes; the numbers do not depend on it.
    ``progress(done, total)`` counts the fits.
    """
    hyps = s.hypotheses()
    tasks = []
    for unit, seed in zip(units, seeds, strict=True):
        obs, design = observation(unit, campaign), design_for(unit, campaign)
        tasks += [(h, design, obs, s, seed + 10 * k) for k, h in enumerate(hyps)]
    fitted = pmap(fit_task, tasks, s.workers, progress)
    out = []
    for i, unit in enumerate(units):
        fits = {h.name: fitted[len(hyps) * i + k] for k, h in enumerate(hyps)}
        t, u = fits["turntable"].evidence, fits["unit"].evidence
        p_t, p_u = posterior_odds(t.log_z, u.log_z, s.prior_odds)
        extra = {
            "log_bayes_factor": t.log_z - u.log_z,
            "log_bayes_factor_se": float(np.hypot(t.se, u.se)),
        }
        out.append(summarise(unit, campaign, s, fits, p_t, p_u, extra=extra))
    return out


def attribute_unit(unit: UnitData, campaign, s: InferenceSettings, seed: int) -> UnitVerdict:
    """Both explanations for one unit, their evidences and the verdict."""
    return attribute_units([unit], campaign, s, [seed])[0]


def attribute_shared(
    units: list[UnitData], campaign, s: InferenceSettings, seed: int
) -> list[UnitVerdict]:
    """Several units on one table: one shared tilt, each unit healthy or changed."""
    turntable, changed = s.hypotheses()
    rho = s.prior_odds / (1.0 + s.prior_odds)
    data = [(observation(u, campaign), design_for(u, campaign)) for u in units]
    p_h, p_c = turntable.prior, changed.prior

    def components(theta):
        lh = np.stack([log_marginal(d(theta), o, p_h) for o, d in data])  # [units, n]
        lc = np.stack([log_marginal(d(theta), o, p_c) for o, d in data])
        return np.log(rho) + lh, np.log1p(-rho) + lc

    def mixture(theta):
        a, b = components(theta)
        return np.logaddexp(a, b).sum(axis=0)

    lp = with_prior(s.tilt_prior, mixture)

    starts = [np.zeros(3)] + [
        _clip_to(gauss_newton_start(d, o, p_h), s.tilt_prior) for o, d in data
    ]
    cap = s.tilt_prior.std
    x0 = sampling.find_map(lp, starts, cap * 1e-3)
    scale = sampling.local_scale(lp, x0, cap)
    chain = sampling.sample(lp, x0, scale, s.walkers, s.steps, s.max_steps, seed)
    a, b = components(chain.samples)
    healthy = expit(a - b)  # P(unit k healthy | θ), [units, n]
    n = len(chain.samples)
    rng = np.random.default_rng(seed + 1)

    def resample(w):
        """Chain samples drawn with weights w (uniformly where every weight is 0)."""
        return chain.samples[rng.choice(n, size=n, p=w / w.sum() if w.sum() > 0 else None)]

    out = []
    for k, (unit, (obs, design)) in enumerate(zip(units, data, strict=True)):
        p_t = float(healthy[k].mean())
        theta = {"turntable": resample(healthy[k]), "unit": resample(1 - healthy[k])}
        fits = {
            hyp.name: HypothesisFit(
                hyp.name,
                chain,
                None,
                _coefficient_draws(hyp, design, obs, theta[hyp.name], s.form, seed + 2 + j + k),
            )
            for j, hyp in enumerate((turntable, changed))
        }
        out.append(
            summarise(
                unit,
                campaign,
                s,
                fits,
                p_t,
                1.0 - p_t,
                extra={"shared_tilt": True, "units_sharing": len(units)},
            )
        )
    return out


def attribute(
    units: list[UnitData], campaign, s: InferenceSettings, progress=None
) -> list[UnitVerdict]:
    """Attribution for every unit, in order (reproducible: seeds derive from the config)."""
    if s.shared_tilt and len(units) > 1:
        return attribute_shared(units, campaign, s, s.seed)
    seeds = [s.seed + 1000 * k for k in range(len(units))]
    return attribute_units(units, campaign, s, seeds, progress)


__all__ = [
    "ARCSEC",
    "InferenceSettings",
    "UnitData",
    "UnitVerdict",
    "attribute",
    "attribute_unit",
    "attribute_units",
]
