"""Validation of attribution on simulated units with known truth.

- :func:`simulate_measurement`: a unit's measured coefficients (or raw outputs) from true
  coefficients and a tilt, through the same physics and noise model as the engine.
- :func:`prior_predictive_study`: units drawn from the model's own prior (tilt from the
  within/beyond mixture, each coefficient unchanged or changed): simulation-based calibration
  of the tilt intervals (Talts et al. 2018, arXiv:1804.06788) and of the model probabilities
  (Schad, Betancourt & Vasishth 2022, doi:10.1037/met0000275): over such units the mean
  posterior P(beyond spec) equals its prior, and among units given probability p the event
  happens at rate p (reliability table with binomial bands); the same for P(changed).
- :func:`fleet`: units built near every limit (tilts of 0.5-3 × spec, changes of 0.5-3 × the
  tolerance margin, two changes, a tilt and a change, rotation-shaped changes, healthy units
  whose reference sits just inside a limit), with the confusion matrix against the true
  cause and the confident-wrong verdicts per family.

Every unit's truth and measurement come from ``stream(seed, VALIDATION, study, family, k)``;
its fit from its own attribution stream (:func:`.attribution.attribute_task`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ...engine.simulate import add_output_noise
from ...parallel import pmap
from ...physics.coefficients import COEFFICIENTS, E_POSITIONS, INDEX, convert
from ...physics.model import lsq_estimate, noise_free_estimate, outputs, specific_forces
from ...physics.rotations import rotation_soa
from ...seeds import VALIDATION, generator, stream
from .attribute import attribute_task, coefficients_from_raw
from .decision import VERDICTS
from .likelihood import ARCSEC
from .pooling import attribute_pooled
from .posterior import UnitData
from .priors import ANGLES
from .problem import InferenceProblem


def simulate_measurement(
    problem: InferenceProblem, true_c: np.ndarray, tilt_arcsec, rng, raw: bool = False
):
    """One simulated calibration of a unit, per position: outputs
    with the engine's full-path noise (:func:`~mcal.engine.draws.add_output_noise`), then least
    squares (paper eq. 9).

    Parameters
    ----------
    problem : InferenceProblem
        The problem (scheme, convention, noise, form).
    true_c : ndarray[12]
        The unit's true coefficients, in the config's form.
    tilt_arcsec : array_like [3]
        The table's tilt (α, β, γ) [arcsec].
    rng : numpy.random.Generator
        The noise's generator.
    raw : bool
        Also return the raw outputs.

    Returns
    -------
    measured : ndarray[12]
        The measured coefficients, in the config's form.
    outputs : ndarray[P, 3] or None
        The raw per-position outputs [output units] where ``raw``.
    """
    c_out = convert(np.asarray(true_c, dtype=float), problem.form, "output")
    R = rotation_soa(*(np.asarray(tilt_arcsec, dtype=float) * ARCSEC))
    s, noise = problem.scheme, problem.noise
    u = outputs(c_out, specific_forces(s, R, problem.convention))  # [P, 3]
    P = s.n_positions
    white = rng.standard_normal((P, 3)) if noise.white > 0 else None
    drift = rng.standard_normal((P - 1, 3)) if noise.bias_drift > 0 else None
    u = add_output_noise(u, noise, white, drift)
    est = convert(lsq_estimate(s, u), "output", problem.form)
    return est, (u if raw else None)


def noise_free(problem: InferenceProblem, true_c, tilt_arcsec) -> np.ndarray:
    """The noise-free measured coefficients of a unit under a tilt.

    Parameters
    ----------
    problem : InferenceProblem
        The problem (scheme, convention, form).
    true_c : ndarray[12]
        The true coefficients, in the config's form.
    tilt_arcsec : array_like [3]
        The tilt (α, β, γ) [arcsec].

    Returns
    -------
    ndarray[12]
        The coefficients least squares gives, in the config's form.
    """
    c_out = convert(np.asarray(true_c, dtype=float), problem.form, "output")
    R = rotation_soa(*(np.asarray(tilt_arcsec, dtype=float) * ARCSEC))
    est = noise_free_estimate(c_out, problem.scheme, R, problem.convention)
    return convert(est, "output", problem.form)


__all__ = ["noise_free", "simulate_measurement"]


# --- studies -----------------------------------------------------------------------------------

PRIOR_STUDY, FLEET_STUDY, POOL_STUDY = 1, 2, 3


def _attribute_all(problem: InferenceProblem, units: list, problems=None, executor=None) -> list:
    """Attribute units (each with its own problem when ``problems`` is given) on the
    problem's workers, or on ``executor`` (a :mod:`mcal.compute` executor: a Dask cluster);
    unit k is fitted from its own stream whatever the worker count or backend.
    """
    problems = problems or [problem] * len(units)
    tasks = [(p, u, k) for k, (p, u) in enumerate(zip(problems, units, strict=True))]
    if executor is not None:
        return list(executor.imap(attribute_task, tasks))
    return pmap(attribute_task, tasks, problem.sampler.workers)


def prior_predictive_study(
    problem: InferenceProblem,
    n_units: int,
    seed: int,
    raw: bool = False,
    draws: int = 99,
    executor=None,
) -> dict:
    """Units drawn from the model's own prior, attributed (module
    docstring): per unit the tilt from the mixture prior, each coefficient unchanged or changed
    with probability p_change (spike or slab), a simulated calibration.

    Parameters
    ----------
    problem : InferenceProblem
        The problem.
    n_units : int
        Units.
    seed : int
        The study's seed.
    raw : bool
        Attribute from raw outputs (else from the coefficients).
    draws : int
        Posterior draws for the rank of the true angle.
    executor : optional
        Where the units are fitted (default this machine's ``inference.workers``; a Dask
        cluster gives the same records).

    Returns
    -------
    dict
        Per unit: P(beyond spec | data) with the truth of the same event, P(changed | data) per
        coefficient with the truth, and per sampled angle the rank of the true angle among the
        draws and whether the credible interval holds it.

    References
    ----------
    Talts et al., Validating Bayesian inference algorithms with simulation-based calibration,
    arXiv:1804.06788 (2018).
    """
    prior = problem.unit
    units, truths = [], []
    for k in range(n_units):
        rng = generator(stream(seed, VALIDATION, PRIOR_STUDY, 0, k))
        theta = problem.tilt.sample(rng, 1)[0]
        changed = rng.random(12) < prior.p_change
        c = prior.reference + prior.sample_changes(rng, changed)
        measured, outputs = simulate_measurement(problem, c, theta, rng, raw=raw)
        units.append(UnitData(f"prior-{k}", measured, outputs))
        truths.append((theta, changed))
    results = _attribute_all(problem, units, executor=executor)
    free = problem.tilt.free
    records = []
    withheld = 0  # units whose probabilities the fit check withheld (p < 0.001 under the model)
    for k, ((theta, changed), r) in enumerate(zip(truths, results, strict=True)):
        v = r.verdict
        if v.p_changed is None:
            withheld += 1
            continue
        idx = [ANGLES.index(a) for a in v.beyond_spec_angles]
        post = r.posterior.to_numpy()
        rng = generator(stream(seed, VALIDATION, PRIOR_STUDY, 1, k))
        pick = post[rng.choice(len(post), size=draws, replace=False)]
        lo, hi = np.quantile(post, [(1 - v.credible) / 2, (1 + v.credible) / 2], axis=0)
        records.append(
            {
                "p_beyond": v.p_tilt_beyond_spec,
                "beyond": bool(np.any(np.abs(theta[idx]) > problem.spec_arcsec)),
                "p_changed": [v.p_changed[n] for n in COEFFICIENTS],
                "changed": changed.tolist(),
                "ranks": [int((pick[:, j] < theta[j]).sum()) for j in free],
                "inside": [bool(lo[j] <= theta[j] <= hi[j]) for j in free],
                "identified": [v.identifiable[ANGLES[j]] for j in free],
                "converged": v.diagnostics.converged,
                "verdict": v.verdict,
            }
        )
    return {
        "records": records,
        "draws": draws,
        "credible": problem.credible,
        "withheld": withheld,
    }


def pooled_prior_predictive_study(
    problem: InferenceProblem, n_pools: int, units_per_pool: int, seed: int, raw: bool = True
) -> dict:
    """Pools drawn from the model's own prior, attributed
    pooled (:mod:`.pooling`): per pool one tilt from the mixture prior shared by
    ``units_per_pool`` units, each unit's coefficients unchanged or changed with probability
    p_change.

    Parameters
    ----------
    problem : InferenceProblem
        The problem.
    n_pools : int
        Pools.
    units_per_pool : int
        Units in each.
    seed : int
        The study's seed.
    raw : bool
        Attribute from raw outputs.

    Returns
    -------
    dict
        Per pool the pooled P(beyond spec | every unit) with the truth of the same event (the
        identified angles), for :func:`pooled_calibration_summary`.
    """
    prior = problem.unit
    units, truths = [], []
    for g in range(n_pools):
        rng = generator(stream(seed, VALIDATION, POOL_STUDY, 0, g))
        theta = problem.tilt.sample(rng, 1)[0]
        truths.append(theta)
        for k in range(units_per_pool):
            changed = rng.random(12) < prior.p_change
            c = prior.reference + prior.sample_changes(rng, changed)
            measured, outputs = simulate_measurement(problem, c, theta, rng, raw=raw)
            pool = {"session": f"pool-{g}"}
            units.append(UnitData(f"pool-{g}-{k}", measured, outputs, pool=pool))
    results = attribute_pooled(problem, units)
    records, withheld = [], 0
    for g, theta in enumerate(truths):
        vs = [r.verdict for r in results[g * units_per_pool : (g + 1) * units_per_pool]]
        told = [v for v in vs if v.withheld is None and not v.pool_excluded]
        if not told or told[0].p_tilt_beyond_spec is None:
            withheld += 1
            continue
        v = told[0]
        idx = [ANGLES.index(a) for a in v.beyond_spec_angles]
        records.append(
            {
                "p_beyond": v.p_tilt_beyond_spec,
                "beyond": bool(np.any(np.abs(theta[idx]) > problem.spec_arcsec)),
                "units": len(told),
                "converged": v.diagnostics.converged,
            }
        )
    return {"records": records, "withheld": withheld, "units_per_pool": units_per_pool}


def pooled_calibration_summary(study: dict) -> dict:
    """The checks of :func:`pooled_prior_predictive_study`: the
    mean pooled P(beyond) against the observed frequency, with the binomial sd of the frequency
    given the predictions (each pool its own Bernoulli), and the reliability table.

    Parameters
    ----------
    study : dict
        :func:`pooled_prior_predictive_study`'s result.

    Returns
    -------
    dict
    """
    recs = study["records"]
    p = np.array([r["p_beyond"] for r in recs])
    truth = np.array([r["beyond"] for r in recs])
    return {
        "pools": len(recs),
        "withheld": study["withheld"],
        "converged": int(sum(r["converged"] for r in recs)),
        "mean_p_beyond": float(p.mean()),
        "observed_beyond": float(truth.mean()),
        "sd_observed_given_p": float(np.sqrt((p * (1 - p)).sum()) / len(p)),
        "reliability_beyond": reliability(p, truth),
    }


def reliability(p: np.ndarray, outcome: np.ndarray, edges=(0, 0.05, 0.2, 0.5, 0.8, 0.95, 1)):
    """A reliability table: per bin of predicted probability, the count, the
    mean prediction, the observed frequency and its 3σ binomial band around the mean prediction.

    Parameters
    ----------
    p : ndarray
        Predicted probabilities.
    outcome : ndarray of bool
        Whether each event happened.
    edges : sequence of float
        The bins' edges.

    Returns
    -------
    list of dict
        One per non-empty bin.
    """
    p, outcome = np.clip(np.asarray(p, dtype=float), 0.0, 1.0), np.asarray(outcome, dtype=bool)
    rows = []
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        sel = (p >= lo) & ((p < hi) | (hi == edges[-1]))
        n = int(sel.sum())
        if n == 0:
            continue
        mean = float(p[sel].mean())
        freq = float(outcome[sel].mean())
        # The binomial sd of the frequency given the predictions (each its own Bernoulli).
        sd = float(np.sqrt((p[sel] * (1 - p[sel])).sum()) / n)
        rows.append(
            {"bin": [lo, hi], "n": n, "mean_p": mean, "observed": freq, "band_3sigma": 3 * sd}
        )
    return rows


def calibration_summary(study: dict) -> dict:
    """The checks of :func:`prior_predictive_study`: mean P(beyond)
    against its prior (3 s.e.), the reliability tables of P(beyond) and P(changed), tilt coverage
    and rank uniformity.

    Parameters
    ----------
    study : dict
        :func:`prior_predictive_study`'s result.

    Returns
    -------
    dict
    """
    from scipy.stats import chisquare

    recs = study["records"]
    # P(beyond) is about the identified angles; a unit with none has no such probability.
    told = [r for r in recs if r["p_beyond"] is not None]
    pb = np.array([r["p_beyond"] for r in told])
    tb = np.array([r["beyond"] for r in told])
    pc = np.array([r["p_changed"] for r in recs]).ravel()
    tc = np.array([r["changed"] for r in recs]).ravel()
    ranks = np.array([r["ranks"] for r in recs])
    inside = np.array([r["inside"] for r in recs])
    ident = np.array([r["identified"] for r in recs])
    draws = study["draws"]
    p_rank, histograms = [], []
    for j in range(ranks.shape[1]):
        counts = np.histogram(ranks[ident[:, j], j], bins=10, range=(-0.5, draws + 0.5))[0]
        histograms.append(counts.tolist())
        p_rank.append(float(chisquare(counts).pvalue) if counts.sum() >= 20 else None)
    return {
        "units": len(recs),
        "converged": int(sum(r["converged"] for r in recs)),
        "mean_p_beyond": float(pb.mean()),
        "mean_p_beyond_se": float(pb.std(ddof=1) / np.sqrt(len(pb))),
        "observed_beyond": float(tb.mean()),
        "reliability_beyond": reliability(pb, tb),
        "mean_p_changed": float(pc.mean()),
        "mean_p_changed_se": float(pc.std(ddof=1) / np.sqrt(len(pc))),
        "observed_changed": float(tc.mean()),
        "reliability_changed": reliability(pc, tc),
        "coverage": [float(inside[ident[:, j], j].mean()) for j in range(inside.shape[1])],
        "identified": ident.sum(axis=0).tolist(),
        "rank_chi2_p": p_rank,
        "rank_histograms": histograms,
        "verdicts": {
            v: sum(r["verdict"] == v for r in recs) for v in sorted({r["verdict"] for r in recs})
        },
    }


#: The fleet's families of marginal cases: name -> (kind, multiplier).
FAMILIES: dict[str, tuple[str, float | None]] = {
    **{f"tilt {m:g}x spec": ("tilt", m) for m in (0.5, 1.0, 1.5, 2.0, 3.0)},
    **{f"change {m:g}x margin": ("change", m) for m in (0.5, 1.0, 1.5, 2.0, 3.0, 10.0, 30.0)},
    "gross change, tilted table": ("gross-tilted", None),
    "two changes": ("two", None),
    "tilt and change": ("both", None),
    "rotation-shaped change": ("rotation", None),
    "healthy, reference near a limit": ("near-limit", None),
    "unobserved angle beyond spec, and a change": ("hidden-angle", None),
    # the chain path with chains too short to converge (emcee forced, 200 steps)
    "short chains, tilt and change": ("short", None),
    # one raw output off by 1000 noise σ (raw-output fleets only: in coefficients it is a change)
    "gross raw error (misfit data)": ("raw-error", None),
}
#: Families that need raw outputs (skipped in a fleet of coefficient data).
RAW_ONLY = ("gross raw error (misfit data)",)


def _margin(problem, c_ref, j):
    """(distance from the reference to the nearest tolerance limit, direction ±1)."""
    up, down = problem.upper[j] - c_ref[j], c_ref[j] - problem.lower[j]
    return (up, 1.0) if up <= down else (down, -1.0)


def _rotation(omega_arcsec) -> np.ndarray:
    return rotation_soa(*(np.asarray(omega_arcsec, dtype=float) * ARCSEC))


@dataclass(frozen=True)
class FleetUnit:
    """One unit of the validation fleet: its family, its truth and what a verdict should say.

    Attributes
    ----------
    family : str
        The validation family (a key of FAMILIES).
    tilt : ndarray
        [3] arcsec.
    true : ndarray
        [12] config form.
    table_beyond : bool
        The table (or, in the body convention, the fixture) beyond spec.
    unit_out : bool
        The true coefficients outside their tolerance.
    changed : tuple[str, ...]
        The coefficients truly changed.
    raw_error : tuple[int, int, float] | None
        (position, axis, size in noise σ) of an error added to one raw output, or None.
    """

    family: str
    tilt: np.ndarray  # [3] arcsec
    true: np.ndarray  # [12] config form
    table_beyond: bool  # the table (or, in the body convention, the fixture) beyond spec
    unit_out: bool  # the true coefficients outside their tolerance
    changed: tuple[str, ...]
    #: (position, axis, size in noise σ) of an error added to one raw output, or None
    raw_error: tuple[int, int, float] | None = None


def _fleet_unit(problem: InferenceProblem, family: str, rng) -> tuple[FleetUnit, InferenceProblem]:
    kind, m = FAMILIES[family]
    spec, tilt = problem.spec_arcsec, problem.tilt
    free = tilt.free
    prior = problem.unit
    checked = np.flatnonzero(problem.checked)
    theta = np.zeros(3)
    theta[free] = rng.uniform(-0.5 * spec, 0.5 * spec, len(free))
    ref = prior.reference.copy()
    c = ref + prior.reference_sigma * rng.standard_normal(12)
    changed: list[str] = []
    rotated_beyond = False
    own = None  # the unit's own coefficients where they differ from what is measured
    if kind in ("tilt", "both", "gross-tilted", "hidden-angle", "short"):
        # hidden-angle: every free angle in turn, so that the one a scheme cannot observe
        # (β of twelve-90 coefficients in the level convention) is beyond spec in some units
        k = rng.choice(free)
        size = m if (kind == "tilt" and m is not None) else rng.uniform(2, 3)
        theta[k] = size * spec * rng.choice([-1, 1])
    if kind in ("change", "two", "both", "gross-tilted", "hidden-angle", "short"):
        picks = rng.choice(checked, size=2 if kind == "two" else 1, replace=False)
        for j in picks:
            margin, direction = _margin(problem, ref, j)
            if kind == "change":
                size = m
            elif kind == "gross-tilted":
                size = float(np.exp(rng.uniform(np.log(3), np.log(30))))
            else:
                size = rng.uniform(1.5, 3)
            c[j] = ref[j] + direction * size * margin
            changed.append(COEFFICIENTS[j])
    if kind == "rotation":
        # The unit's axes rotated by ω (1.5-3 × spec about a random axis): K → K Rᵀ(ω).
        omega = np.zeros(3)
        omega[rng.integers(3)] = rng.uniform(1.5, 3) * spec * rng.choice([-1, 1])
        own = c.copy()
        c_out = convert(c, problem.form, "output")
        R = _rotation(omega)
        K = np.zeros((3, 3))
        for i in range(3):
            K[i, i] = c_out[3 + i]
        for name, (i, jj) in E_POSITIONS.items():
            K[i, jj] = c_out[INDEX[name]]
        K = K @ R.T
        for i in range(3):
            c_out[3 + i] = K[i, i]
        for name, (i, jj) in E_POSITIONS.items():
            c_out[INDEX[name]] = K[i, jj]
        c = convert(c_out, "output", problem.form)
        changed = ["rotation"]
        # In the body convention a rotation of the unit on the table IS the body tilt: the
        # table or fixture is beyond spec and the unit's own coefficients are those before
        # the rotation. In the level convention it is a change of the unit.
        rotated_beyond = problem.convention == "body"
        if not rotated_beyond:
            own = None
    if kind == "near-limit":
        j = rng.choice(checked)
        margin, direction = _margin(problem, ref, j)
        ref[j] = ref[j] + direction * (margin - rng.uniform(0.5, 2) * prior.reference_sigma[j])
        c = ref + prior.reference_sigma * rng.standard_normal(12)
        problem = replace(
            problem,
            unit=prior.with_reference(ref),
        )
    if kind == "short":
        problem = problem.with_sampler(sampler="emcee", steps=200, max_steps=200)
    raw_error = None
    if kind == "raw-error":
        raw_error = (int(rng.integers(problem.scheme.n_positions)), int(rng.integers(3)), 1000.0)
    table_beyond = bool(np.any(np.abs(theta[free]) > spec)) or rotated_beyond
    intrinsic = c if own is None else own
    unit_out = bool(np.any((intrinsic < problem.lower) | (intrinsic > problem.upper)))
    truth = FleetUnit(family, theta, c, table_beyond, unit_out, tuple(changed), raw_error)
    return truth, problem


def confidently_wrong(verdict: str, table_beyond: bool, unit_out: bool, qualifiers=()) -> bool:
    """Whether a verdict's confident claims contradict the truth
    (inconclusive is never wrong; a table claim qualified as prior-decided is not a confident
    claim).

    Parameters
    ----------
    verdict : str
        The verdict.
    table_beyond : bool
        The table was truly beyond its spec.
    unit_out : bool
        The unit was truly out of tolerance with the tilt removed.
    qualifiers : sequence of str
        The verdict's qualifiers.

    Returns
    -------
    bool
    """
    table_claimed = not {"table-prior-decided", "table-not-observable"} & set(qualifiers)
    if verdict == "suspect-turntable":
        return not table_beyond or unit_out
    if verdict == "reject-unit":
        return (table_claimed and table_beyond) or not unit_out
    if verdict == "turntable-and-unit":
        return not table_beyond or not unit_out
    return False


def _beyond_claimed(problem: InferenceProblem, t: FleetUnit, v) -> bool:
    """The truth of the table's state over the angles the verdict speaks of (its
    ``beyond_spec_angles``): a verdict says nothing about an angle the data do not identify.
    A rotation of the unit in the body convention is the fixture beyond spec, whatever angle.
    """
    if "rotation" in t.changed and problem.convention == "body":
        return t.table_beyond
    idx = [ANGLES.index(a) for a in v.beyond_spec_angles]
    return bool(np.any(np.abs(t.tilt[idx]) > problem.spec_arcsec))


def fleet(
    problem: InferenceProblem, per_family: int, seed: int, raw: bool = False, executor=None
) -> dict:
    """Units near every limit (:data:`FAMILIES`), attributed: the confusion matrix
    per family against the true cause and the confident-wrong verdicts.

    Parameters
    ----------
    problem : InferenceProblem
        The problem.
    per_family : int
        Units per family.
    seed : int
        The study's seed.
    raw : bool
        Attribute from raw outputs.
    executor : optional
        As for :func:`prior_predictive_study`.

    Returns
    -------
    dict
        ``families`` (per family the verdicts against the true cause), ``n``,
        ``confident_wrong`` with its ``wrong_records``, and every unit's ``records``.
    """
    units, truths, problems = [], [], []
    families_run = [f for f in FAMILIES if raw or f not in RAW_ONLY]
    for f, family in enumerate(FAMILIES):
        if family not in families_run:
            continue
        for k in range(per_family):
            rng = generator(stream(seed, VALIDATION, FLEET_STUDY, f, k))
            truth, prob = _fleet_unit(problem, family, rng)
            measured, outputs = simulate_measurement(prob, truth.true, truth.tilt, rng, raw=raw)
            if truth.raw_error is not None:
                pos, axis, size = truth.raw_error
                outputs = outputs.copy()
                outputs[pos, axis] += size * prob.noise.white
                measured = coefficients_from_raw(prob, outputs)
            units.append(UnitData(f"{family}-{k}", measured, outputs))
            truths.append(truth)
            problems.append(prob)
    results = _attribute_all(problem, units, problems, executor)
    records = []
    for t, r in zip(truths, results, strict=True):
        v = r.verdict
        records.append(
            {
                "family": t.family,
                "tilt": t.tilt.tolist(),
                "changed": list(t.changed),
                "table_beyond": t.table_beyond,
                "unit_out": t.unit_out,
                "fails": v.measured_fails,
                "verdict": v.verdict,
                "reasons": v.reasons,
                "qualifiers": v.qualifiers,
                "p_beyond": v.p_tilt_beyond_spec,
                "p_out": (v.p_out_of_tolerance or {}).get("any"),
                "table_beyond_claimed": _beyond_claimed(problem, t, v),
                "wrong": confidently_wrong(
                    v.verdict, _beyond_claimed(problem, t, v), t.unit_out, v.qualifiers
                ),
            }
        )

    families = {}
    for family in families_run:
        rs = [r for r in records if r["family"] == family]
        families[family] = {
            "n": len(rs),
            "verdicts": {v: sum(r["verdict"] == v for r in rs) for v in VERDICTS},
            "confident_wrong": sum(r["wrong"] for r in rs),
            "table_prior_decided": sum("table-prior-decided" in r["qualifiers"] for r in rs),
            "failing": sum(r["fails"] for r in rs),
        }
    return {
        "families": families,
        "n": len(records),
        "confident_wrong": sum(r["wrong"] for r in records),
        "wrong_records": [r for r in records if r["wrong"]],
        "records": records,
    }


__all__ += [
    "FAMILIES",
    "calibration_summary",
    "pooled_calibration_summary",
    "pooled_prior_predictive_study",
    "confidently_wrong",
    "fleet",
    "prior_predictive_study",
    "reliability",
]
