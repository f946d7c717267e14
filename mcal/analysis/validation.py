"""Validation of the attribution on simulated units with known truth.

- :func:`simulate_measurement`: a unit's measured coefficients (or raw outputs) from true
  coefficients and a tilt, through the same physics as the engine and the noise model.
- :func:`calibration`: simulation-based calibration (Talts et al. 2018, arXiv:1804.06788) of
  the tilt posterior under the turntable explanation: truths drawn from the priors, the rank
  of each truth among posterior draws (uniform if the posterior is right) and the coverage of
  the credible intervals.
- :func:`fleet`: attribution on fleets with known causes and the confusion matrix.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..engine.simulate import add_output_noise
from ..physics.coefficients import COEFFICIENTS, convert
from ..physics.model import lsq_estimate, noise_free_estimate, outputs, specific_forces
from ..physics.rotations import rotation_soa
from .attribution import (
    InferenceSettings,
    UnitData,
    attribute_units,
    design_for,
    fit_task,
    observation,
)
from .inference import ANGLES, ARCSEC
from .parallel import pmap


def simulate_measurement(campaign, true_c: np.ndarray, tilt_arcsec, rng, raw: bool = False):
    """(measured coefficients [12] in the config's form, raw outputs [P, 3] or None).

    The calibration is simulated per position (outputs with the engine's full-path noise,
    :func:`~mcal.engine.simulate.add_output_noise`, then least squares, paper eq. 9).
    """
    c_out = convert(np.asarray(true_c, dtype=float), campaign.form, "output")
    th = np.asarray(tilt_arcsec, dtype=float) * ARCSEC
    R = rotation_soa(*th)
    s = campaign.scheme
    noise = campaign.simulation_model().noise
    u = outputs(c_out, specific_forces(s, R, campaign.spec.tilt.convention))  # [P, 3]
    P = s.n_positions
    white = rng.standard_normal((P, 3)) if noise.white > 0 else None
    drift = rng.standard_normal((P - 1, 3)) if noise.bias_drift > 0 else None
    u = add_output_noise(u, noise, white, drift)
    est = convert(lsq_estimate(s, u), "output", campaign.form)
    return est, (u if raw else None)


def noise_free(campaign, true_c, tilt_arcsec) -> np.ndarray:
    """Noise-free measured coefficients (config form)."""
    c_out = convert(np.asarray(true_c, dtype=float), campaign.form, "output")
    R = rotation_soa(*(np.asarray(tilt_arcsec, dtype=float) * ARCSEC))
    est = noise_free_estimate(c_out, campaign.scheme, R, campaign.spec.tilt.convention)
    return convert(est, "output", campaign.form)


def calibration(
    campaign, settings: InferenceSettings, n_units: int, seed: int, draws: int = 99
) -> dict:
    """Simulation-based calibration of the turntable explanation's tilt posterior.

    For each simulated unit: θ ~ tilt prior, c ~ N(reference, reference_sigma²), data from
    :func:`simulate_measurement`; then the rank of each true angle among ``draws`` posterior
    draws (0 … draws) and whether the central ``credible`` interval holds it.
    """
    rng = np.random.default_rng(seed)
    turntable, _ = settings.hypotheses()
    truths, tasks = [], []
    for k in range(n_units):
        theta = settings.tilt_prior.sample(rng, 1)[0]
        c = settings.reference + settings.reference_sigma * rng.standard_normal(12)
        measured, _ = simulate_measurement(campaign, c, theta, rng)
        unit = UnitData(f"sbc-{k}", measured)
        obs, design = observation(unit, campaign), design_for(unit, campaign)
        truths.append(theta)
        tasks.append((turntable, design, obs, settings, seed + 7 * k))
    fits = pmap(fit_task, tasks, settings.workers)
    ranks = np.zeros((n_units, 3), dtype=int)
    inside = np.zeros((n_units, 3), dtype=bool)
    identifiable = np.zeros((n_units, 3), dtype=bool)
    converged = np.zeros(n_units, dtype=bool)
    for k, (theta, f) in enumerate(zip(truths, fits, strict=True)):
        post = f.chain.samples
        pick = post[rng.choice(len(post), size=draws, replace=False)]
        ranks[k] = (pick < theta).sum(axis=0)
        lo, hi = np.quantile(
            post, [(1 - settings.credible) / 2, (1 + settings.credible) / 2], axis=0
        )
        inside[k] = (lo <= theta) & (theta <= hi)
        identifiable[k] = post.std(axis=0) <= settings.spec_arcsec  # as in attribution
        converged[k] = f.chain.converged
    return {
        "ranks": ranks,
        "inside": inside,
        "identifiable": identifiable,
        "converged": converged,
        "draws": draws,
        "credible": settings.credible,
    }


def rank_uniformity(ranks: np.ndarray, draws: int, bins: int = 10) -> float:
    """χ² test p-value that ranks (0 … draws) are uniform, in ``bins`` equal bins."""
    from scipy.stats import chisquare

    counts = np.histogram(ranks, bins=bins, range=(-0.5, draws + 0.5))[0]
    return float(chisquare(counts).pvalue)


CAUSES = ("tilted", "changed", "healthy")
VERDICTS = ("accept", "suspect-turntable", "reject-unit", "inconclusive")


def fleet(
    campaign, settings: InferenceSettings, per_cause: int, seed: int, tilt_range=(4000.0, 7000.0)
) -> dict:
    """Attribution on a fleet with known causes; returns the confusion matrix and records.

    tilted
        healthy unit (c ~ reference prior), every tilt angle uniform in ``tilt_range`` [″]
        with a random sign;
    changed
        table within spec (angles uniform on ±spec), coefficients ~ N(reference,
        changed_sigma²) — the unit explanation's own prior;
    healthy
        table within spec, c ~ reference prior.

    A *clear* case is a tilted or changed unit that fails a tolerance (the question only
    arises then) or a healthy unit.
    """
    rng = np.random.default_rng(seed)
    lower, upper = campaign.limits
    fast = replace(settings, importance_samples=min(settings.importance_samples, 10000))
    cases, units = [], []
    for cause in CAUSES:
        for k in range(per_cause):
            if cause == "tilted":
                theta = rng.uniform(*tilt_range, 3) * rng.choice([-1, 1], 3)
                c = settings.reference + settings.reference_sigma * rng.standard_normal(12)
            else:
                theta = rng.uniform(-settings.spec_arcsec, settings.spec_arcsec, 3)
                sigma = settings.changed_sigma if cause == "changed" else settings.reference_sigma
                c = settings.reference + sigma * rng.standard_normal(12)
            measured, _ = simulate_measurement(campaign, c, theta, rng)
            fails = bool(np.any((measured < lower) | (measured > upper)))
            cases.append((cause, fails, theta))
            units.append(UnitData(f"{cause}-{k}", measured))
    verdicts = attribute_units(units, campaign, fast, [seed + 1000 * j for j in range(len(units))])
    records = [
        {
            "cause": cause,
            "fails": fails,
            "verdict": v.record["verdict"],
            "p_turntable": v.record["p_turntable"],
            "tilt": theta.tolist(),
        }
        for (cause, fails, theta), v in zip(cases, verdicts, strict=True)
    ]
    confusion = {c: {v: 0 for v in VERDICTS} for c in CAUSES}
    for r in records:
        confusion[r["cause"]][r["verdict"]] += 1
    right = {"tilted": "suspect-turntable", "changed": "reject-unit", "healthy": "accept"}
    wrong = {"tilted": "reject-unit", "changed": "suspect-turntable"}
    clear = [r for r in records if r["cause"] == "healthy" or r["fails"]]
    correct = sum(r["verdict"] == right[r["cause"]] for r in clear)
    confident_wrong = sum(r["verdict"] == wrong.get(r["cause"]) for r in records)
    return {
        "confusion": confusion,
        "clear": len(clear),
        "clear_correct": correct,
        "confident_wrong": confident_wrong,
        "n": len(records),
        "records": records,
    }


__all__ = [
    "ANGLES",
    "COEFFICIENTS",
    "calibration",
    "fleet",
    "rank_uniformity",
    "simulate_measurement",
]
