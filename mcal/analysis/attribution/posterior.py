"""The posterior of attribution: one tilt fit (the numbers a verdict needs from it are in
:mod:`.numbers`, the full-dimensional path in :mod:`.full`).

Fit (:func:`fit_closed_form`, :func:`.full.fit_full`)
    emcee samples the tilt in the unbounded coordinates of :class:`~.priors.TiltPrior` under
    the actual mixture prior (within spec / beyond spec) and the spike-and-slab marginal
    likelihood of :mod:`.likelihood` (closed form: the coefficients integrated out), or the
    tilt and the 12 standardised coefficient offsets together (full path: for non-Gaussian,
    uniform spikes and slabs). From the chain an importance proposal is fitted
    (:func:`.sampling.cell_mixture_draws`), and the draws keep what is needed to re-weight them:
    the per-pattern log-likelihoods (closed form) or the coefficient offsets (full path).

Numbers (:func:`.numbers.numbers`)
    For given priors (the configured ones, or the prior-sensitivity variants), the importance
    weights ``p(y | θ) π(θ) / q`` give the evidence, ``P(beyond spec | y)`` (the weight
    outside the spec box: the ratio of the within- and beyond-spec evidences), ``P(changed)``
    per coefficient (Rao-Blackwellised over the patterns), and posterior draws of the true
    coefficients (draws resampled by weight, a pattern drawn per accelerometer, then the
    coefficients from their Gaussian conditional) from which P(within tolerance) and the
    corrected coefficients follow. All from one weighted sample, so the numbers of one unit
    are consistent with each other; the variants use the same random numbers (common random
    numbers), so their differences are the priors', not Monte Carlo noise.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ...seeds import child, generator
from . import modes as modes_mod
from . import sampling
from .likelihood import (
    BATCH,
    SpikeSlabLikelihood,
    TiltDesign,
    coefficient_observation,
    combine,
    raw_observation,
)
from .priors import TiltPrior, UnitPrior
from .problem import InferenceProblem

_LOG2PI = np.log(2.0 * np.pi)


@dataclass(frozen=True)
class UnitData:
    """One unit's measurement: coefficients in the config's form, optional raw outputs.

    Attributes
    ----------
    serial : str
        The unit.
    measured : ndarray[12]
        Its measured coefficients, config form.
    raw : ndarray[P, 3] or None
        Its outputs per position [output units], where given.
    pool : dict of str to str or None
        The pooling columns' values: units with the same values share one tilt; None: fitted
        alone.
    """

    serial: str
    measured: np.ndarray  # [12]
    raw: np.ndarray | None = None  # [P, 3] outputs per position
    #: The pooling columns' values ({table: T-01, session: 2026-12-01}): units with the same
    #: values share one tilt (:mod:`.pooling`); None: the unit is fitted alone.
    pool: dict[str, str] | None = None


def likelihood_of(problem: InferenceProblem, unit: UnitData, prior: UnitPrior | None = None):
    """The spike-and-slab likelihood of one unit's data (raw outputs where
    given, else the coefficients).

    Parameters
    ----------
    problem : InferenceProblem
        The problem.
    unit : UnitData
        The unit.
    prior : UnitPrior, optional
        The unit's prior (default the problem's).

    Returns
    -------
    SpikeSlabLikelihood
    """
    prior = problem.unit if prior is None else prior
    # the turntable's errors through the reference unit's response (a first-order term: the
    # unit's own response differs by its tolerances, 1e-4 of it at most)
    K = prior.x_ref[:, 1:]
    if unit.raw is not None:
        obs = raw_observation(unit.raw, problem.scheme, problem.noise, problem.table, K)
    else:
        obs = coefficient_observation(
            unit.measured, problem.form, problem.scheme, problem.noise, problem.table, K
        )
    design = TiltDesign(problem.scheme, problem.convention, obs.kind)
    return SpikeSlabLikelihood(design, obs, prior, kernel=problem.sampler.kernel)


# --- starting points ---------------------------------------------------------------------------


def gauss_newton_start(lik: SpikeSlabLikelihood, iterations: int = 8) -> np.ndarray:
    """A starting tilt: Gauss-Newton on the predicted mean D(θ) x_ref
    against y, weighted by the unchanged unit's marginal covariance at zero tilt; for small tilts
    the data are nearly linear in θ, so a few steps reach the mode's neighbourhood from θ = 0.

    Parameters
    ----------
    lik : SpikeSlabLikelihood
        The unit's likelihood.
    iterations : int
        Gauss-Newton steps.

    Returns
    -------
    ndarray[3]
        The tilt [arcsec].
    """
    theta = np.zeros(3)
    h = 1.0  # arcsec
    _, cov = lik.predictive(theta, np.zeros(3, dtype=int))
    W = np.linalg.inv(cov)  # [3, m, m]
    x_ref = lik.prior.x_ref
    y = lik.obs.y
    for _ in range(iterations):
        th = theta[None] + np.vstack([np.zeros(3), h * np.eye(3)])
        D = lik.design(th)  # [4, m, 4]
        pred = np.einsum("nmk,ik->nim", D, x_ref)
        base = pred[0]
        J = np.moveaxis((pred[1:] - base[None]) / h, 0, -1)  # [3, m, 3]
        r = y - base
        A = np.einsum("imk,imp,ipl->kl", J, W, J)
        b = np.einsum("imk,imp,ip->k", J, W, r)
        step = np.linalg.lstsq(A, b, rcond=1e-12)[0]
        theta = theta + step
        if np.max(np.abs(step)) < 1e-3:
            break
    return theta


# --- fits ----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class TiltFit:
    """One tilt posterior (one unit, or several units sharing the table).

    Attributes
    ----------
    chain : sampling.Chain
        Samples of θ [arcsec] (``chain.samples`` [n, 3]) under the *sampling* posterior (the
        continuous prior ∏ h, no cliff at ±spec), and the sampler's diagnostics; no samples
        when adaptive importance sampling needed no chain (``chain.sampler == 'importance'``).
        Posterior numbers come from the importance draws, weighted to the actual prior.
    modes : ndarray[k, 3]
        Local maxima of the posterior (θ); the first is the best.
    theta, log_q : ndarray
        Importance draws θ [N, 3] and their log proposal density [N] (over the free angles,
        and ζ on the full path; :func:`.sampling.cell_mixture_draws`).
    terms : ndarray[U, N, 3, 16] or None
        Closed form: per unit, log N_z(y | θ) of every draw and pattern.
    zeta, log_like : ndarray or None
        Full path: standardised coefficient offsets [N, 12] and log p(y | θ, ζ) [N].
    map_terms : ndarray[U, 3, 16] or None
        Closed form: the pattern terms at ``chain.map_point``, the mode of the sampling
        posterior (continuous prior; the best polished mode, or the best importance draw
        where that beats it), for the fit check.
    """

    chain: sampling.Chain
    modes: np.ndarray
    theta: np.ndarray
    log_q: np.ndarray
    terms: np.ndarray | None = None
    zeta: np.ndarray | None = None
    log_like: np.ndarray | None = None
    map_terms: np.ndarray | None = None
    map_zeta: np.ndarray | None = None
    chain_zeta: np.ndarray | None = None
    #: Adaptive importance sampling: the pilot's draws θ [n, 3] and log weights [n] under the
    #: configured priors (the cross-check that stands in for the chain's).
    pilot: tuple[np.ndarray, np.ndarray] | None = None
    #: Per-fit memo of the pattern sums (closed form): the numbers of every prior variant
    #: reuse ``exp(terms − max)`` and, for the same unit prior, the log-likelihood.
    memo: dict = dataclasses.field(default_factory=dict, repr=False, compare=False)


def _batched(fn, x: np.ndarray, axis: int = 0):
    parts = [fn(x[i : i + BATCH]) for i in range(0, len(x), BATCH)]
    return np.concatenate(parts, axis=axis)


#: Modes whose log posterior (under the sampling or the actual prior) is more than this below
#: the best are dropped: e^-12 of the mass cannot move a probability reported to 0.1 %.
MODE_WINDOW = 12.0
#: Chains start from the modes within this of the best sampling-posterior mode.
CHAIN_WINDOW = 3.0
MAX_MODES = 6
#: A mode visited by fewer chain samples gets its proposal width from the Laplace
#: approximation instead of the samples.
MIN_SAMPLES = 50


@dataclass(frozen=True)
class Modes:
    """The candidate tilts of a fit, scored under the sampling and the actual prior.

    Attributes
    ----------
    theta : ndarray
        [k, 3].
    score_sampling : ndarray
        [k] log posterior, sampling prior.
    score_actual : ndarray
        [k] log posterior, actual prior.
    """

    theta: np.ndarray  # [k, 3]
    score_sampling: np.ndarray  # [k] log posterior, sampling prior
    score_actual: np.ndarray  # [k] log posterior, actual prior


def find_tilt_modes(log_like, liks, tilt: TiltPrior, extra_starts=()) -> Modes:
    """Candidate tilts (every change pattern with up to two changes,
    θ = 0, sign flips of α and β of the best), scored under the sampling and the actual prior,
    de-duplicated.

    Parameters
    ----------
    log_like : callable
        log p(y | θ) of points [n, 3] (every unit of the fit).
    liks : list of SpikeSlabLikelihood
        The fit's units.
    tilt : TiltPrior
        The tilt's prior.
    extra_starts : sequence of ndarray
        More candidates [arcsec].

    Returns
    -------
    Modes
    """
    free = tilt.free
    cands = [np.zeros((1, 3)), modes_mod.pattern_candidates(liks, free)]
    cands += [np.atleast_2d(x) for x in extra_starts]
    theta = np.vstack(cands)
    lo = np.array([tilt.angles[k].low if k in free else 0.0 for k in range(3)])
    hi = np.array([tilt.angles[k].high if k in free else 0.0 for k in range(3)])
    span = hi - lo
    theta = np.clip(theta, lo + 1e-6 * span, hi - 1e-6 * span)
    ll = log_like(theta)
    s_samp = ll + _log_h(tilt, theta)
    best = theta[int(np.argmax(s_samp))]
    flips = [best * np.array(f) for f in ((-1, 1, 1), (1, -1, 1), (-1, -1, 1))]
    theta = np.vstack([theta, flips])
    ll = np.r_[ll, log_like(np.array(flips))]
    return _scored(theta, ll, tilt)


def _scored(theta: np.ndarray, ll: np.ndarray, tilt: TiltPrior) -> Modes:
    """Candidate tilts [k, 3] with their log-likelihoods, scored under the sampling and the
    actual prior; those within MODE_WINDOW of the best under either, de-duplicated.
    """
    s_samp = ll + _log_h(tilt, theta)
    s_act = ll + tilt.logpdf(theta)
    rel = np.maximum(s_samp - np.max(s_samp), s_act - np.max(s_act))
    scale = np.full(3, 0.1 * tilt.spec)
    keep = modes_mod.distinct(theta, np.where(rel > -MODE_WINDOW, rel, -np.inf), scale, MAX_MODES)
    return Modes(theta[keep], s_samp[keep], s_act[keep])


def _log_h(tilt: TiltPrior, theta: np.ndarray) -> np.ndarray:
    """Log of the sampling prior density ∏ h_k(θ_k) [arcsec⁻ᵈ]."""
    return sum(tilt.sampling[k].logpdf(theta[:, k]) for k in tilt.free)


def _components(chain_x, modes_x, lp_x, score_actual, fallback_sd):
    """(weight, mean, covariance) per mode for the importance proposal: the chain samples
    nearest the mode where there are enough, else the Laplace approximation.
    """
    labels = _nearest(chain_x, modes_x)
    comps = []
    for m, x0 in enumerate(modes_x):
        near = chain_x[labels == m]
        if len(near) >= MIN_SAMPLES:
            mu, cov = near.mean(axis=0), np.atleast_2d(np.cov(near.T))
        else:
            mu = x0
            cov = modes_mod.laplace_covariance(lp_x, x0, 0.2 * fallback_sd)
            if cov is None:
                cov = np.diag(fallback_sd**2)
        cov = _jittered(cov)
        log_mass = score_actual[m] + 0.5 * np.linalg.slogdet(cov)[1]
        comps.append([log_mass, mu, cov])
    log_mass = np.array([c[0] for c in comps])
    w = _floored(np.exp(log_mass - log_mass.max()))
    return [(float(wi), c[1], c[2]) for wi, c in zip(w, comps, strict=True)]


def _jittered(cov: np.ndarray) -> np.ndarray:
    """A proposal covariance with a relative 1e-3 of each sd added (never singular)."""
    sd = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    return cov + np.diag((1e-3 * sd + 1e-9) ** 2)


def _floored(mass: np.ndarray) -> np.ndarray:
    """Mixture weights from unnormalised masses, each at least 5 % before renormalising:
    every mode is covered, whatever its estimated mass.
    """
    w = np.maximum(mass / max(float(mass.sum()), 1e-300), 0.05)
    return w / w.sum()


def _chain_from(lp_u, tilt, modes: Modes, x0_all: np.ndarray, cap, problem, seed):
    """Emcee from the modes within CHAIN_WINDOW of the best (sampling posterior) — their
    coordinates in the sampler's space are ``x0_all`` [k, dim].
    """
    s = problem.sampler
    take = modes.score_sampling >= modes.score_sampling.max() - CHAIN_WINDOW
    x0 = x0_all[take].copy()
    x0[0] = sampling.find_map(lp_u, [x0[0]], cap * 1e-3)
    scale = sampling.local_scale(lp_u, x0[0], cap)
    walkers = max(s.walkers, 2 * x0.shape[1] + 2)
    walkers += walkers % 2
    chain = sampling.sample(lp_u, x0, scale, walkers, s.steps, s.max_steps, child(seed, 0))
    notes = chain.notes
    if len(modes.theta) > 1:
        where = "; ".join(", ".join(f"{v:.1f}" for v in m[tilt.free]) for m in modes.theta)
        notes = notes + (f"{len(modes.theta)} local modes of the tilt (″): {where}",)
    return dataclasses.replace(chain, notes=notes)


def fit_closed_form(
    liks: list[SpikeSlabLikelihood],
    tilt: TiltPrior,
    problem: InferenceProblem,
    seed: np.random.SeedSequence,
) -> TiltFit:
    """The tilt posterior of one or more units (a shared tilt) in closed
    form: by adaptive importance sampling from its modes (``sampler.sampler == 'importance'``,
    the default), with emcee where that fails its checks or when asked for (``'emcee'``).

    Parameters
    ----------
    liks : list of SpikeSlabLikelihood
        The units sharing the tilt.
    tilt : TiltPrior
        The tilt's prior.
    problem : InferenceProblem
        The problem (sampler settings).
    seed : numpy.random.SeedSequence
        The fit's stream.

    Returns
    -------
    TiltFit
        The draws with their proposal densities, the pattern terms, the modes and the
        diagnostics.
    """

    def log_like(theta):
        return sum(lk.log_like(theta) for lk in liks)

    def lp_x(x):  # the sampling posterior in θ (free angles), for the Laplace widths
        th = _embed(tilt, np.atleast_2d(x))
        return log_like(th) + _log_h(tilt, th)

    modes = find_tilt_modes(log_like, liks, tilt, [gauss_newton_start(lk) for lk in liks])
    modes = _polished(modes, log_like, lp_x, tilt)
    best = modes.theta[int(np.argmax(modes.score_sampling))]
    chain, pilot, terms = None, None, None
    if problem.sampler.sampler == "importance":
        found = _importance_first(liks, log_like, lp_x, tilt, modes, problem, seed)
        if found is not None:
            theta, log_q, chain, pilot, terms = found
    if chain is None:
        theta, log_q, chain = _chain_then_importance(log_like, lp_x, tilt, modes, problem, seed)
    if terms is None:
        terms = np.stack([_batched(lk.pattern_terms, theta) for lk in liks])
    # The explanation the fit check tests: the best-fitting tilt under the continuous
    # sampling prior (the actual prior's cliff at ±spec would pull a tilt just beyond the
    # spec onto it, a compromise the data need not fit) — the best polished mode, or the
    # best importance draw where that beats it.
    lp = sum(combine(t, lk.prior.log_pattern_prior) for t, lk in zip(terms, liks, strict=True))
    lp = lp + _log_h(tilt, theta)
    i = int(np.argmax(lp))
    if lp[i] > (log_like(best[None]) + _log_h(tilt, best[None]))[0]:
        best = theta[i]
    map_terms = np.stack([lk.pattern_terms(best[None])[0] for lk in liks])
    return TiltFit(
        chain=dataclasses.replace(chain, map_point=best),
        modes=modes.theta,
        theta=theta,
        log_q=log_q,
        terms=terms,
        map_terms=map_terms,
        pilot=pilot,
    )


def _polished(modes: Modes, log_like, lp_x, tilt: TiltPrior) -> Modes:
    """The modes moved to the sampling posterior's local maxima (Newton's method from each,
    Nelder-Mead where it does not converge, scaled by the local curvature's widths), rescored
    and de-duplicated. The candidates are linearised solutions: under a tilt of hundreds of
    arcseconds they sit many posterior widths off their maximum, where neither a Laplace
    proposal nor a chain started there covers the posterior.
    """
    free = tilt.free
    cap = np.asarray(tilt.std)[free]
    xs = []
    for x0 in modes.theta[:, free]:
        scale = sampling.local_scale(lp_x, x0, cap)
        x, converged = sampling.newton_max(lp_x, x0, scale)
        # Nelder-Mead where Newton's method does not settle (a ridge, a flat or kinked
        # posterior): slower, but it needs no curvature
        xs.append(x if converged else sampling.find_map(lp_x, [x0], scale))
    theta = _embed(tilt, np.array(xs))
    return _scored(theta, log_like(theta), tilt)


def _chain_then_importance(log_like, lp_x, tilt: TiltPrior, modes: Modes, problem, seed):
    """Emcee from the modes, then the importance draws from a proposal fitted to the chain
    near each mode (the Laplace approximation where the chain did not visit one).
    """
    free = tilt.free

    def lp_u(u):  # the sampling posterior in u: continuous prior, no cliff at ±spec
        u = np.atleast_2d(u)
        return tilt.log_sampling_u(u) + log_like(tilt.to_theta(u))

    chain = _chain_from(lp_u, tilt, modes, tilt.to_u(modes.theta), tilt.u_scale(), problem, seed)
    chain_theta = tilt.to_theta(chain.samples)
    comps = _components(
        chain_theta[:, free],
        modes.theta[:, free],
        lp_x,
        modes.score_actual,
        np.maximum(chain_theta[:, free].std(axis=0), 1e-3 * tilt.spec),
    )
    x, log_q = _draws(comps, tilt, problem.sampler.importance_samples, child(seed, 1), log_like)
    return _embed(tilt, x), log_q, dataclasses.replace(chain, samples=chain_theta)


def _draws(comps, tilt: TiltPrior, n: int, seed, log_like=None) -> tuple[np.ndarray, np.ndarray]:
    """Importance draws of the free angles from the cell mixture of ``comps`` and the prior;
    given ``log_like`` (θ [n, 3] -> [n]), the cell copies where the posterior has no mass are
    left out.
    """

    def log_target(x):
        th = _embed(tilt, x)
        return log_like(th) + tilt.logpdf(th)

    return sampling.cell_mixture_draws(
        comps,
        tilt.spec,
        tilt.d,
        n,
        generator(seed),
        prior=(
            lambda rng, n: tilt.sample(rng, n)[:, tilt.free],
            lambda x: tilt.logpdf(_embed(tilt, x)),
        ),
        log_target=None if log_like is None else log_target,
    )


#: Adaptive importance sampling: the pilot's share of the importance samples (it grows by as
#: much again, up to four times that, until its ESS reaches :data:`.sampling.MIN_PILOT_ESS`:
#: a broad posterior straddling the spec draws at 10-15 % efficiency, and 10 000 draws cost
#: a tenth of the chain that would replace them), the
#: final draws' chunk (a share of the importance samples, drawn until their ESS reaches
#: :data:`TARGET_ESS` or the importance samples are spent), and the most the pilot's P(any
#: angle beyond spec) may differ from the final draws' beyond both standard errors (4σ) before
#: emcee is run instead — the check that replaces the chain's cross-check.
PILOT_SHARE = 0.125
CHUNK_SHARE = 0.125
PILOT_SLACK = 0.02
#: The final draws' effective sample size that ends the sampling: the standard error of a
#: probability of 0.5 is then 0.007, of 0.95 (the default threshold) 0.003.
TARGET_ESS = 5000


def _importance_first(liks, log_like, lp_x, tilt: TiltPrior, modes: Modes, problem, seed):
    """Adaptive importance sampling: a pilot from the Laplace approximation at every mode
    (t's, cell copies and the prior, :func:`.sampling.cell_mixture_draws`), the proposal
    refitted to the pilot's weighted draws near each mode, then the final draws, in chunks
    until their ESS reaches :data:`TARGET_ESS`. Returns (θ, log q, a sample-less
    :class:`~.sampling.Chain` for the diagnostics, the pilot's (θ, log w), the final draws'
    pattern terms per unit), or None when the checks fail (importance ESS of either stage
    below :data:`.sampling.MIN_PILOT_ESS`, or the two stages' P(beyond spec) disagree by more
    than 4σ + :data:`PILOT_SLACK`): then the caller runs emcee.
    """
    free = tilt.free
    n = problem.sampler.importance_samples
    x_modes = modes.theta[:, free]

    scale = sampling.local_scale(lp_x, x_modes[0], np.asarray(tilt.std)[free])
    # the Laplace approximation at every mode (no chain samples to fit instead)
    comps = _components(np.empty((0, len(free))), x_modes, lp_x, modes.score_actual, scale)

    def weighted(x, log_q):  # the pattern terms per unit, the log weights
        th = _embed(tilt, x)
        terms = np.stack([_batched(lk.pattern_terms, th) for lk in liks])
        ll = sum(combine(t, lk.prior.log_pattern_prior) for t, lk in zip(terms, liks, strict=True))
        return terms, ll + tilt.logpdf(th) - log_q

    def grown(comps, chunk, cap, target, key):  # draws in chunks until the ESS reaches target
        xs, qs, ts, ws = [], [], [], []
        while True:
            x, log_q = _draws(comps, tilt, chunk, child(seed, key, len(xs)), log_like)
            terms, log_w = weighted(x, log_q)
            for part, value in zip((xs, qs, ts, ws), (x, log_q, terms, log_w), strict=True):
                part.append(value)
            log_w = np.concatenate(ws)
            ess = sampling.evidence(log_w).ess
            if ess >= target or (len(xs) + 1) * chunk > cap:
                break
        beyond = (np.abs(np.concatenate(xs)[:, : tilt.d]) > tilt.spec).any(axis=1)
        p = sampling.weighted_probability(log_w, beyond)
        return np.concatenate(xs), np.concatenate(qs), np.concatenate(ts, axis=1), log_w, p, ess

    n_pilot = max(int(PILOT_SHARE * n), 1000)
    x1, _, _, lw1, (p1, se1), ess1 = grown(comps, n_pilot, 4 * n_pilot, sampling.MIN_PILOT_ESS, 2)
    if not ess1 >= sampling.MIN_PILOT_ESS:
        return None
    comps = _refitted(x1, lw1, x_modes, comps)
    chunk = max(int(CHUNK_SHARE * n), 1000)
    x, log_q, terms, lw, (p2, se2), ess2 = grown(comps, chunk, max(n, chunk), TARGET_ESS, 1)
    if not ess2 >= sampling.MIN_PILOT_ESS:
        return None
    if abs(p1 - p2) > 4 * np.hypot(se1, se2) + PILOT_SLACK:
        return None
    theta = _embed(tilt, x)
    chain = sampling.Chain(  # the diagnostics' record: no chain ran, so no chain samples
        samples=np.empty((0, 3)),
        log_prob=np.empty(0),
        map_point=modes.theta[0],
        tau=None,
        acceptance=None,
        steps=0,
        walkers=0,
        converged=True,
        ess=None,
        notes=(
            f"adaptive importance sampling: a pilot of {len(x1)} draws (ESS {ess1:.0f}) and "
            f"{len(x)} from the refitted proposal (ESS {ess2:.0f}) agree; no chain needed",
        ),
        sampler="importance",
    )
    if len(modes.theta) > 1:
        where = "; ".join(", ".join(f"{v:.1f}" for v in m[free]) for m in modes.theta)
        chain = dataclasses.replace(
            chain, notes=chain.notes + (f"{len(modes.theta)} local modes of the tilt (″): {where}",)
        )
    return theta, log_q, chain, (_embed(tilt, x1), lw1), terms


def _refitted(x, log_w, x_modes, comps):
    """The proposal's components refitted to weighted draws: each mode's weighted mean and
    covariance of the draws nearest it (its Laplace component where they carry fewer than
    :data:`MIN_SAMPLES` effective draws), the weights their posterior masses (floor 5 %).
    """
    w = np.exp(log_w - log_w.max())
    labels = _nearest(x, x_modes)
    out, mass = [], []
    for m, (_, mu0, cov0) in enumerate(comps):
        wm = w[labels == m]
        xm = x[labels == m]
        total = wm.sum()
        ess = total**2 / (wm**2).sum() if total > 0 else 0.0
        mass.append(total)
        if ess >= MIN_SAMPLES:
            mu = (wm[:, None] * xm).sum(axis=0) / total
            cov = _jittered(np.atleast_2d(np.cov(xm.T, aweights=wm, bias=True)))
        else:
            mu, cov = mu0, cov0
        out.append((mu, cov))
    share = _floored(np.array(mass))
    return [(float(s), mu, cov) for s, (mu, cov) in zip(share, out, strict=True)]


def _embed(tilt: TiltPrior, x: np.ndarray) -> np.ndarray:
    """Free-angle coordinates [n, d] -> θ [n, 3] (fixed angles 0)."""
    th = np.zeros((len(x), 3))
    th[:, tilt.free] = x[:, : tilt.d]
    return th


def _nearest(x: np.ndarray, modes: np.ndarray) -> np.ndarray:
    """Index of the nearest mode of each sample (distance scaled by the samples' spread)."""
    if len(modes) == 1 or len(x) == 0:
        return np.zeros(len(x), dtype=int)
    scale = np.maximum(x.std(axis=0), 1e-12)
    dist = (((x[:, None, :] - modes[None]) / scale) ** 2).sum(axis=-1)
    return np.argmin(dist, axis=1)


__all__ = [
    "TiltFit",
    "UnitData",
    "fit_closed_form",
    "find_tilt_modes",
    "gauss_newton_start",
    "likelihood_of",
]
