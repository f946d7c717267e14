"""The posterior of attribution: one tilt fit, and every number a verdict needs from it.

Fit (:func:`fit_closed_form`, :func:`fit_full`)
    emcee samples the tilt in the unbounded coordinates of :class:`~.priors.TiltPrior` under
    the actual mixture prior (within spec / beyond spec) and the spike-and-slab marginal
    likelihood of :mod:`.likelihood` (closed form: the coefficients integrated out), or the
    tilt and the 12 standardised coefficient offsets together (full path: for non-Gaussian,
    uniform spikes and slabs). From the chain an importance proposal is fitted
    (:func:`.sampling.cell_mixture_draws`), and the draws keep what is needed to re-weight them:
    the per-pattern log-likelihoods (closed form) or the coefficient offsets (full path).

Numbers (:func:`numbers`)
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
from scipy.special import logsumexp

from ..physics.coefficients import convert
from ..seeds import child, generator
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
from .priors import PATTERNS, TiltPrior, UnitPrior, from_blocks, to_blocks
from .problem import InferenceProblem

_LOG2PI = np.log(2.0 * np.pi)


@dataclass(frozen=True)
class UnitData:
    """One unit's measurement: coefficients in the config's form, optional raw outputs."""

    serial: str
    measured: np.ndarray  # [12]
    raw: np.ndarray | None = None  # [P, 3] outputs per position
    #: The pooling columns' values ({table: T-01, session: 2026-12-01}): units with the same
    #: values share one tilt (:mod:`.pooling`); None: the unit is fitted alone.
    pool: dict[str, str] | None = None


def likelihood_of(problem: InferenceProblem, unit: UnitData, prior: UnitPrior | None = None):
    """The spike-and-slab likelihood of one unit's data (raw outputs where given)."""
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
    """A starting tilt [arcsec]: Gauss-Newton on the predicted mean D(θ) x_ref against y,
    weighted by the unchanged unit's marginal covariance at zero tilt; for small tilts the
    data are nearly linear in θ, so a few steps reach the mode's neighbourhood from θ = 0.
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
    theta: np.ndarray  # [k, 3]
    score_sampling: np.ndarray  # [k] log posterior, sampling prior
    score_actual: np.ndarray  # [k] log posterior, actual prior


def find_tilt_modes(log_like, liks, tilt: TiltPrior, extra_starts=()) -> Modes:
    """Candidate tilts (every change pattern with up to two changes, θ = 0, sign flips of α
    and β of the best), scored under the sampling and the actual prior, de-duplicated.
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
    """The tilt posterior of one or more units (a shared tilt) in closed form: by adaptive
    importance sampling from its modes (``sampler.sampler == 'importance'``, the default),
    with emcee where that fails its checks or when asked for (``'emcee'``).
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


# --- the full-dimensional path -----------------------------------------------------------------


def _zeta_terms(zeta: np.ndarray, prior: UnitPrior, shape: str) -> tuple[np.ndarray, np.ndarray]:
    """Log densities of ζ = (c − reference)/reference_sigma under the spike and under the
    slab, each [n, 12]: the spike normal or uniform (``shape``), the slab the unit prior's
    own (:meth:`.priors.UnitPrior.log_slab`; under the normal slab ``shape`` shapes it too).
    """
    h = np.sqrt(3.0)
    if shape == "normal":
        spike = -0.5 * zeta**2 - 0.5 * _LOG2PI
    else:  # uniform with the same standard deviation: ±√3
        spike = np.where(np.abs(zeta) <= h, -np.log(2 * h), -np.inf)
    if prior.slab == "normal" and shape != "normal":
        ratio = prior.changed_sigma / prior.reference_sigma  # slab width in ζ units
        slab = np.where(np.abs(zeta) <= h * ratio, -np.log(2 * h * ratio), -np.inf)
    else:
        slab = prior.log_slab(zeta * prior.reference_sigma) + np.log(prior.reference_sigma)
    return spike, slab


def zeta_log_prior(zeta: np.ndarray, prior: UnitPrior, shape: str) -> np.ndarray:
    """Log density of the standardised offsets ζ = (c − reference)/reference_sigma under the
    spike and slab, summed over the 12 coefficients, [n].
    """
    spike, slab = _zeta_terms(zeta, prior, shape)
    lp, lq = np.log(prior.p_change), np.log1p(-prior.p_change)
    return np.logaddexp(lq + spike, lp + slab).sum(axis=1)


def zeta_changed(zeta: np.ndarray, prior: UnitPrior, shape: str) -> np.ndarray:
    """P(changed | ζ) per coefficient, [n, 12]."""
    spike, slab = _zeta_terms(zeta, prior, shape)
    lp, lq = np.log(prior.p_change), np.log1p(-prior.p_change)
    a, b = lq + spike, lp + slab
    return np.exp(b - np.logaddexp(a, b))


def full_log_like(lik: SpikeSlabLikelihood, theta: np.ndarray, zeta: np.ndarray) -> np.ndarray:
    """Log p(y | θ, c) with c = reference + reference_sigma·ζ carried to the output form
    exactly (no linearisation), [n].
    """
    prior = lik.prior
    c = prior.reference[None] + prior.reference_sigma[None] * zeta  # [n, 12]
    x = to_blocks(convert(c.T, prior.form, "output"))  # [3, 4, n]
    pred = np.einsum("nmk,ikn->nim", lik.design(theta), x)  # [n, 3, m]
    Linv = lik.Linv if lik.per_acc else lik.Linv[None]  # [3 | 1, m, m]
    w = np.einsum("ipm,nim->nip", Linv, lik.obs.y[None] - pred)
    return -0.5 * (w**2).sum(axis=(1, 2)) + lik.const_total


def fit_full(
    lik: SpikeSlabLikelihood,
    tilt: TiltPrior,
    problem: InferenceProblem,
    seed: np.random.SeedSequence,
) -> TiltFit:
    """Sample tilt and the 12 standardised coefficient offsets together (DESIGN §2.7's
    full-dimensional path), for non-Gaussian (uniform) spikes and slabs. The modes are those
    of the closed-form model (its Gaussian counterpart); at each, the offsets start at their
    conditional mean under the most probable change pattern.
    """
    d = tilt.d
    shape = problem.shape
    prior = lik.prior
    free = tilt.free

    def lp_u(params):
        params = np.atleast_2d(params)
        u, zeta = params[:, :d], params[:, d:]
        out = tilt.log_sampling_u(u) + zeta_log_prior(zeta, prior, shape)
        ok = np.isfinite(out)
        if ok.any():
            out[ok] += full_log_like(lik, tilt.to_theta(u[ok]), zeta[ok])
        return out

    def lp_x(x):  # the same in (θ_free, ζ), for the Laplace widths
        x = np.atleast_2d(x)
        th, zeta = _embed(tilt, x[:, :d]), x[:, d:]
        out = _log_h(tilt, th) + zeta_log_prior(zeta, prior, shape)
        ok = np.isfinite(out)
        if ok.any():
            out[ok] += full_log_like(lik, th[ok], zeta[ok])
        return out

    modes = find_tilt_modes(lik.log_like, [lik], tilt, [gauss_newton_start(lik)])
    terms = lik.pattern_terms(modes.theta)  # [k, 3, 16]
    pats = np.argmax(terms + prior.log_pattern_prior, axis=-1)  # [k, 3]
    c0 = lik.draw_coefficients(modes.theta, pats, np.zeros((4, len(pats), 3)))
    zeta0 = (c0 - prior.reference) / prior.reference_sigma  # [k, 12]
    if shape == "uniform" and prior.slab == "normal":  # inside the slab's support
        edge = 0.99 * np.sqrt(3.0) * prior.changed_sigma / prior.reference_sigma
        zeta0 = np.clip(zeta0, -edge, edge)
    x0 = np.column_stack([tilt.to_u(modes.theta), zeta0])
    cap = np.r_[tilt.u_scale(), np.maximum(np.abs(zeta0).max(axis=0), 1.0)]
    chain = _chain_from(lp_u, tilt, modes, x0, cap, problem, seed)
    chain_x = np.column_stack([tilt.to_theta(chain.samples[:, :d])[:, free], chain.samples[:, d:]])
    modes_x = np.column_stack([modes.theta[:, free], zeta0])
    fallback = np.maximum(chain_x.std(axis=0), np.r_[np.full(d, 1e-3 * tilt.spec), np.ones(12)])
    comps = _components(chain_x, modes_x, lp_x, modes.score_actual, fallback)

    def prior_sample(rng, n):
        return np.column_stack([tilt.sample(rng, n)[:, free], _sample_zeta(rng, n, prior, shape)])

    def prior_logpdf(x):
        return tilt.logpdf(_embed(tilt, x)) + zeta_log_prior(x[:, d:], prior, shape)

    x, log_q = sampling.cell_mixture_draws(
        comps,
        tilt.spec,
        d,
        problem.sampler.importance_samples,
        generator(child(seed, 1)),
        prior=(prior_sample, prior_logpdf),
    )
    theta, zeta = _embed(tilt, x), x[:, d:]
    log_like = _batched(lambda i: full_log_like(lik, theta[i], zeta[i]), np.arange(len(x)))
    best = int(np.argmax(modes.score_actual))
    return TiltFit(
        chain=dataclasses.replace(
            chain,
            samples=tilt.to_theta(chain.samples[:, :d]),
            map_point=modes.theta[best],
            tau=None if chain.tau is None else chain.tau[:d],
            ess=None if chain.ess is None else chain.ess[:d],
        ),
        modes=modes.theta,
        theta=theta,
        log_q=log_q,
        zeta=zeta,
        log_like=log_like,
        map_zeta=zeta0[best],
        chain_zeta=chain.samples[:, d:],
    )


def _sample_zeta(rng, n, prior: UnitPrior, shape: str) -> np.ndarray:
    changed = rng.random((n, 12)) < prior.p_change
    if shape == "normal":
        return prior.sample_changes(rng, changed) / prior.reference_sigma
    h = np.sqrt(3.0)
    z = rng.uniform(-h, h, (n, 12))
    if prior.slab == "normal":
        big = z * prior.changed_sigma / prior.reference_sigma
    else:
        big = prior.sample_changes(rng, np.ones((n, 12), dtype=bool)) / prior.reference_sigma
    return np.where(changed, big, z)


# --- numbers -------------------------------------------------------------------------------


@dataclass(frozen=True)
class CommonNumbers:
    """Common random numbers of one unit's posterior draws (reused by every prior variant)."""

    resample: np.ndarray  # [Nc] stratified uniforms
    pattern: np.ndarray  # [Nc, 3] uniforms
    eps: np.ndarray  # [4, Nc, 3] standard normals

    @classmethod
    def draw(cls, seed: np.random.SeedSequence, n: int) -> CommonNumbers:
        """Draw the common random numbers (pattern uniforms, ε) from ``seed``."""
        rng = generator(seed)
        return cls(
            resample=(np.arange(n) + rng.random(n)) / n,
            pattern=rng.random((n, 3)),
            eps=rng.standard_normal((4, n, 3)),
        )


@dataclass(frozen=True)
class Numbers:
    """The posterior numbers of one unit under one choice of priors."""

    log_z: float
    log_z_se: float
    importance_ess: float
    log_z_within: float  # log ∫ p(y|θ) W(θ) dθ (the within-spec component alone)
    log_z_beyond: float  # log ∫ p(y|θ) B(θ) dθ
    log_bf_se: float  # standard error of log Z_beyond − log Z_within
    log_lr_beyond: float  # max log p(y|θ) beyond spec − max within: the data's own answer
    beyond_angles: list[int]  # the angles the beyond-spec event is about
    identified: list[int]  # free angles whose posterior sd is within the spec
    p_beyond: float
    p_beyond_se: float
    p_changed: np.ndarray  # [12]
    theta: np.ndarray  # [Nc, 3] posterior draws of the tilt (resampled)
    draws: np.ndarray  # [Nc, 12] posterior draws of the true coefficients, config form


def log_weights(
    fit: TiltFit, tilt: TiltPrior, unit: UnitPrior, shape: str, log_like: np.ndarray | None = None
) -> np.ndarray:
    """Importance log-weights of the draws, p(y | θ) π(θ) / q, for the given priors
    (``log_like``: :func:`draw_log_like` if already computed).
    """
    if log_like is None:
        log_like = draw_log_like(fit, unit, shape)
    with np.errstate(invalid="ignore"):
        out = log_like + tilt.logpdf(fit.theta) - fit.log_q
    return np.where(np.isnan(out), -np.inf, out)


def _scaled_terms(fit: TiltFit) -> tuple[np.ndarray, np.ndarray]:
    """(exp(terms − m), m) with m the maximum over the patterns, [U, N, 3, 16] and [U, N, 3]."""
    if "scaled" not in fit.memo:
        assert fit.terms is not None
        m = fit.terms.max(axis=-1)
        fit.memo["scaled"] = (np.exp(fit.terms - m[..., None]), m)
    return fit.memo["scaled"]


def _pattern_sums(fit: TiltFit, unit: UnitPrior) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(π(z)·exp(terms − m) [U, N, 3, 16], their sum over z [U, N, 3], log Σ_z π(z) N_z
    [U, N, 3]) for the unit prior's pattern probabilities, memoised per prior. Rows whose sum
    underflows (every pattern the prior allows is more than ~700 below the best one it
    forbids) are summed exactly.
    """
    lpz = unit.log_pattern_prior
    key = lpz.tobytes()
    if key not in fit.memo:
        E, m = _scaled_terms(fit)
        weighted = E * np.exp(lpz)
        total = weighted.sum(axis=-1)
        bad = ~(total > 0)
        if bad.any():
            assert fit.terms is not None
            a = fit.terms[bad] + lpz[np.nonzero(bad)[2]]
            top = a.max(axis=-1)
            weighted[bad] = np.exp(a - top[:, None])
            total[bad] = weighted[bad].sum(axis=-1)
            m = m.copy()
            m[bad] = top
        fit.memo[key] = (weighted, total, np.log(total) + m)
    return fit.memo[key]


def draw_log_like(fit: TiltFit, unit: UnitPrior, shape: str) -> np.ndarray:
    """Log p(y | θ) of every draw with the coefficients integrated out (closed form, every
    unit of a shared fit), or log p(y, ζ | θ) (full path), [N].
    """
    if fit.terms is not None:
        return _pattern_sums(fit, unit)[2].sum(axis=(0, 2))
    assert fit.zeta is not None  # the full path keeps ζ
    return fit.log_like + zeta_log_prior(fit.zeta, unit, shape)


def _pattern_posterior(
    fit: TiltFit, k: int, unit: UnitPrior, w: np.ndarray, idx: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Unit k's pattern posterior P(z | θ, y): averaged over the draws with weights ``w``
    [3, 16], and at the resampled draws ``idx`` [Nc, 3, 16].
    """
    weighted, total, _ = _pattern_sums(fit, unit)
    weighted, total = weighted[k], total[k]
    scale = w[:, None] / total  # [N, 3]
    mean = np.stack([scale[:, i] @ weighted[:, i] for i in range(weighted.shape[1])])
    return mean, weighted[idx] / total[idx][..., None]


def _log_ratio_se(log_w: np.ndarray, event: np.ndarray) -> float:
    """Delta-method standard error of log(Σ w·1_event) − log(Σ w·1_not)."""
    w = np.exp(log_w - np.max(log_w))
    a, b = w * event, w * ~event
    if a.sum() == 0 or b.sum() == 0:
        return float("inf")
    x = a / a.mean() - b / b.mean()
    return float(x.std() / np.sqrt(len(w)))


def numbers(
    fit: TiltFit,
    k: int,
    liks: list[SpikeSlabLikelihood],
    tilt: TiltPrior,
    unit: UnitPrior,
    crn: CommonNumbers,
    shape: str = "normal",
    beyond_angles: list[int] | None = None,
) -> Numbers:
    """Posterior numbers of unit ``k`` of ``fit`` with the priors ``tilt`` and ``unit``.

    ``beyond_angles``: the angles P(beyond spec) is about; by default the free angles the
    data identify (posterior sd within the spec), or all free angles if none is.
    """
    log_like = draw_log_like(fit, unit, shape)
    log_w = log_weights(fit, tilt, unit, shape, log_like)
    ev = sampling.evidence(log_w)
    n = len(log_w)
    w = np.exp(log_w - np.max(log_w))
    w /= w.sum()
    idx = np.minimum(np.searchsorted(np.cumsum(w), crn.resample), n - 1)
    theta = fit.theta[idx]
    sd = within_mode_sd(theta, fit.modes, tilt.free)
    identified = [j for j in tilt.free if sd[j] <= tilt.spec]
    if beyond_angles is None:
        beyond_angles = identified  # no statement about an angle the data do not identify
    beyond = ~tilt.inside(fit.theta, beyond_angles)
    ok = np.isfinite(log_w)  # draws inside the prior's support
    if beyond_angles:
        p_beyond, se = sampling.weighted_probability(log_w, beyond)
        l_out = np.max(log_like[beyond & ok], initial=-np.inf)
        l_in = np.max(log_like[~beyond & ok], initial=-np.inf)
    else:  # the table's state is not observed: no probability for it
        p_beyond, se, l_out, l_in = float("nan"), float("nan"), 0.0, 0.0
    inside_all = tilt.inside(fit.theta)
    p = tilt.prior_beyond_spec
    z_in = logsumexp(np.where(inside_all, log_w, -np.inf)) - np.log(n) - np.log1p(-p)
    z_out = logsumexp(np.where(~inside_all, log_w, -np.inf)) - np.log(n) - np.log(p)
    if fit.terms is not None:
        mean_z, post_z = _pattern_posterior(fit, k, unit, w, idx)  # [3, 16], [Nc, 3, 16]
        p_changed = np.clip(from_blocks(mean_z @ PATTERNS.astype(float)), 0.0, 1.0)
        cum = np.cumsum(post_z, axis=-1)  # [Nc, 3, 16]
        pat = np.minimum((cum < crn.pattern[..., None]).sum(axis=-1), 15)
        if ("projected", k) not in fit.memo:  # once per fit: every variant resamples it
            fit.memo["projected", k] = liks[k].projected(fit.theta)
        draws = liks[k].draw_coefficients(fit.memo["projected", k].take(idx), pat, crn.eps)
    else:
        assert fit.zeta is not None  # the full path keeps ζ
        p_changed = np.clip(w @ zeta_changed(fit.zeta, unit, shape), 0.0, 1.0)
        draws = unit.reference[None] + unit.reference_sigma[None] * fit.zeta[idx]
    return Numbers(
        log_z=ev.log_z,
        log_z_se=ev.se,
        importance_ess=ev.ess,
        log_z_within=float(z_in),
        log_z_beyond=float(z_out),
        log_bf_se=_log_ratio_se(log_w, ~inside_all),
        log_lr_beyond=float(l_out - l_in),
        beyond_angles=list(beyond_angles),
        identified=identified,
        p_beyond=p_beyond,
        p_beyond_se=se,
        p_changed=p_changed,
        theta=theta,
        draws=draws,
    )


def within_mode_sd(theta: np.ndarray, modes: np.ndarray, free: list[int]) -> np.ndarray:
    """Posterior standard deviation of each angle within the modes (draws assigned to the
    nearest mode, variances pooled), [3]. An angle the data resolve at each of several
    discrete explanations is identified, although its overall spread is large.
    """
    labels = _nearest(theta[:, free], modes[:, free])
    var = np.zeros(3)
    for m in np.unique(labels):
        x = theta[labels == m]
        var += len(x) * x.var(axis=0)
    return np.sqrt(var / len(theta))


def pilot_p_beyond(fit: TiltFit, tilt: TiltPrior, beyond_angles: list[int]):
    """P(beyond spec) and its standard error from the adaptive importance sampler's pilot
    draws (independent of the final draws: a cross-check of their estimate).
    """
    assert fit.pilot is not None
    th, log_w = fit.pilot
    return sampling.weighted_probability(log_w, ~tilt.inside(th, beyond_angles))


def chain_p_beyond(fit: TiltFit, tilt: TiltPrior, beyond_angles: list[int]) -> tuple[float, float]:
    """P(beyond spec) from the chain, re-weighted from the sampling prior to the actual one
    (a cross-check of the importance estimate), and the efficiency of that re-weighting
    ((Σw)²/(n Σw²): multiply the chain's ESS by it).
    """
    th = fit.chain.samples
    lr = tilt.log_ratio(th)
    w = np.exp(lr - lr.max())
    p = float((w * ~tilt.inside(th, beyond_angles)).sum() / w.sum())
    return p, float(w.sum() ** 2 / (len(w) * (w**2).sum()))


__all__ = [
    "CommonNumbers",
    "Numbers",
    "TiltFit",
    "UnitData",
    "fit_closed_form",
    "fit_full",
    "gauss_newton_start",
    "likelihood_of",
    "chain_p_beyond",
    "pilot_p_beyond",
    "log_weights",
    "numbers",
]
