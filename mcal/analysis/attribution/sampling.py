"""Posterior sampling with emcee, convergence checks, and importance sampling.

Sampling
    Walkers start around the given modes (the first polished by Nelder-Mead) with a jitter
    from the local curvature, and move by differential evolution. The chain is checked every
    :data:`CHECK` steps once it has ``steps`` steps (every tenth of its length once that is
    longer, :data:`CHECK_FRACTION`), and stops when it is longer than 50
    integrated autocorrelation times and the estimate has settled (changed by less than 10 %
    since the previous check, or the chain is longer than 100 τ), up to ``max_steps``. The
    first quarter is discarded as burn-in. Acceptance fractions outside 0.2-0.5 are flagged.
    An error of the autocorrelation estimate never stops the run: it is reported as not
    converged.

Importance sampling
    Draws from a mixture of multivariate t's (4 degrees of freedom: heavier tails than the
    posterior, so the weights are bounded where it is near Gaussian), one per posterior mode
    and per in/out-of-spec cell, mixed with the prior (a defensive share, so that a mode
    everything else missed is still covered): :func:`cell_mixture_draws` returns the draws
    and their proposal density; the caller forms the weights ``p(y | θ) π(θ) / q(θ)`` and
    from them the evidence (:func:`evidence`) and any posterior probability
    (:func:`weighted_probability`). The standard error of log Z comes from the weights'
    effective sample size, se ≈ √((n/ESS − 1)/n); tests/test_inference checks both against
    quadrature.

Randomness
    Every function takes a :class:`numpy.random.SeedSequence` (or a Generator) for its own
    stream; emcee's RandomState is seeded from it.
"""

from __future__ import annotations

import itertools
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field

import emcee
import numpy as np
from scipy import optimize, stats
from scipy.special import logsumexp

from ...seeds import child, generator

#: Steps between convergence checks: with τ ≈ 10 steps a chain stops within 50 steps (5 τ)
#: of reaching 50 τ (the worked example's units: 650 steps, where checks every 100 steps
#: stopped at 700; an estimate of τ costs about a millisecond at that length).
CHECK = 50
#: A long chain is checked after stretches of this fraction of its length (when that is more
#: than :data:`CHECK`): an estimate of τ costs time in proportion to the chain's length, so
#: checks every 50 steps cost in proportion to its square — 64 of the 98 s, under cProfile,
#: of test_closed_form_and_full_dimensional_paths_agree's 15-parameter chain of 13 100 steps
#: (5.7 of 31 s now) — against a chain that stops at most a tenth longer than it needs.
CHECK_FRACTION = 0.1
#: The autocorrelation estimate has settled when it moved by less than this fraction between
#: two checks. Its own statistical error at 50 τ is 5-10 %, so a tighter criterion would only
#: chase noise; past 100 τ the chain is accepted as it is.
SETTLED = 0.10
#: The importance ESS that adaptive importance sampling needs at each stage to stand without
#: a chain (posterior.fit_closed_form; below it emcee is run): five times the floor under
#: which any fit counts as not converged (attribution.MIN_IMPORTANCE_ESS).
MIN_PILOT_ESS = 1000


@dataclass(frozen=True)
class Chain:
    """Posterior samples and how trustworthy they are.

    Attributes
    ----------
    samples : ndarray
        [n, ndim], burn-in removed, thinned.
    log_prob : ndarray
        [n].
    map_point : ndarray[ndim]
        The maximum a posteriori point the chain started from.
    tau : ndarray | None
        Integrated autocorrelation time per parameter [steps].
    acceptance : float | None
        None: no chain (adaptive importance sampling).
    steps : int
        Steps run.
    walkers : int
        Walkers.
    converged : bool
        More than 50 autocorrelation times with a settled estimate.
    ess : ndarray | None
        Effective sample size per parameter.
    notes : tuple[str, ...]
        What the run reported.
    sampler : str
        'emcee', or 'importance' when the samples are resampled importance draws.
    """

    samples: np.ndarray = field(repr=False)  # [n, ndim], burn-in removed, thinned
    log_prob: np.ndarray = field(repr=False)  # [n]
    map_point: np.ndarray
    tau: np.ndarray | None  # integrated autocorrelation time per parameter [steps]
    acceptance: float | None  # None: no chain (adaptive importance sampling)
    steps: int
    walkers: int
    converged: bool
    ess: np.ndarray | None  # effective sample size per parameter
    notes: tuple[str, ...] = ()
    #: 'emcee', or 'importance' when the samples are resampled importance draws
    sampler: str = "emcee"

    def diagnostics(self, names) -> dict:
        """JSON-ready diagnostics, per parameter under ``names``."""
        out: dict[str, object] = {
            "steps": self.steps,
            "walkers": self.walkers,
            "acceptance_fraction": None if self.acceptance is None else round(self.acceptance, 4),
            "sampler": self.sampler,
            "converged": self.converged,
            "autocorrelation_time": (
                {n: round(float(t), 2) for n, t in zip(names, self.tau, strict=False)}
                if self.tau is not None
                else None
            ),
            "effective_sample_size": (
                {n: int(e) for n, e in zip(names, self.ess, strict=False)}
                if self.ess is not None
                else None
            ),
        }
        if self.notes:
            out["notes"] = list(self.notes)
        return out


class _Interruptible:
    """A log-probability that turns Ctrl-C into −inf and a flag: emcee prints a traceback
    and the walkers' coordinates for any exception in the log-probability, a dump nobody
    asked for; the sampler raises KeyboardInterrupt itself after the current batch.
    """

    def __init__(self, fn):
        self.fn = fn
        self.interrupted = False

    def __call__(self, x):
        if self.interrupted:
            return np.full(len(np.atleast_2d(x)), -np.inf)
        try:
            return self.fn(x)
        except KeyboardInterrupt:
            self.interrupted = True
            return np.full(len(np.atleast_2d(x)), -np.inf)


def find_map(log_prob: Callable, starts: list[np.ndarray], scale: np.ndarray) -> np.ndarray:
    """The maximum a posteriori point: Nelder-Mead from the best starting point.

    Parameters
    ----------
    log_prob : callable
        The unnormalised log posterior of points [n, d] (vectorised).
    starts : list of ndarray
        Starting points.
    scale : ndarray
        The initial simplex's size per parameter.

    Returns
    -------
    ndarray
        The MAP point.
    """
    starts = [np.asarray(s, dtype=float) for s in starts]
    values = log_prob(np.array(starts))
    best = starts[int(np.argmax(values))]
    if not np.isfinite(values.max()):
        return best

    def f(x):
        v = log_prob(x[None])[0]
        return -v if np.isfinite(v) else 1e300

    x = best
    for _ in range(2):  # one restart: Nelder-Mead can stall on narrow ridges
        simplex = np.vstack([x, x + np.diag(scale)])
        res = optimize.minimize(
            f,
            x,
            method="Nelder-Mead",
            options={
                "initial_simplex": simplex,
                "xatol": 1e-3 * scale.min(),
                "fatol": 1e-6,
                "maxiter": 2000,
            },
        )
        if np.allclose(res.x, x, atol=1e-3 * scale.min(), rtol=0):
            break
        x = res.x
    return x


def newton_max(
    log_prob: Callable, x: np.ndarray, scale: np.ndarray, iterations: int = 25
) -> tuple[np.ndarray, bool]:
    """A local maximum of a smooth log density by Newton's method, each step's
    gradient and Hessian from one vectorised call of central differences (step a tenth of
    ``scale``) and its line search from another: two calls a step where Nelder-Mead needs one
    per point.

    Parameters
    ----------
    log_prob : callable
        The log density of points [n, d] (vectorised).
    x : ndarray[d]
        The start.
    scale : ndarray[d]
        The parameters' scales.
    iterations : int
        The most Newton steps.

    Returns
    -------
    x : ndarray[d]
        The maximum found.
    converged : bool
        The step is below 1e-3 of ``scale`` in every coordinate at a negative definite Hessian.
    """
    x = np.asarray(x, dtype=float).copy()
    scale = np.asarray(scale, dtype=float)
    d = len(x)
    f = float(log_prob(x[None])[0])
    if not np.isfinite(f):
        return x, False
    E = np.diag(0.1 * scale)
    pairs = list(itertools.combinations(range(d), 2))
    for _ in range(iterations):
        pts = [x + s * E[i] for i in range(d) for s in (1, -1)]
        pts += [x + a * E[i] + b * E[j] for i, j in pairs for a, b in _CORNERS]
        v = log_prob(np.array(pts))
        h = np.diag(E)
        g = (v[0 : 2 * d : 2] - v[1 : 2 * d : 2]) / (2 * h)
        H = np.diag((v[0 : 2 * d : 2] - 2 * f + v[1 : 2 * d : 2]) / h**2)
        for k, (i, j) in enumerate(pairs):
            pp, pm, mp, mm = v[2 * d + 4 * k : 2 * d + 4 * k + 4]
            H[i, j] = H[j, i] = (pp - pm - mp + mm) / (4 * h[i] * h[j])
        if not np.all(np.isfinite(H)) or not np.all(np.isfinite(g)):
            return x, False
        w, V = np.linalg.eigh(H)
        definite = bool(np.all(w < 0))
        # Newton's step where the Hessian is negative definite; else ascend the gradient,
        # its length the scale's
        if definite:
            step = -(V / w) @ (V.T @ g)
        else:
            step = scale**2 * g / max(float(np.linalg.norm(scale * g)), 1e-300)
        step = np.clip(step, -3 * scale, 3 * scale)
        trials = x[None] + _SEARCH[:, None] * step[None]
        ft = log_prob(trials)
        k = int(np.argmax(ft))
        if not ft[k] > f:  # no ascent along the step: at the maximum to its precision
            return x, definite and bool(np.all(np.abs(step) <= 1e-2 * scale))
        x, f = trials[k], float(ft[k])
        if definite and np.all(np.abs(_SEARCH[k] * step) <= 1e-3 * scale):
            return x, True
    return x, False


_CORNERS = ((1, 1), (1, -1), (-1, 1), (-1, -1))
_SEARCH = np.array([1.0, 0.5, 0.25, 0.125, 1.0 / 16, 1.0 / 64])


def local_scale(log_prob: Callable, x: np.ndarray, cap: np.ndarray) -> np.ndarray:
    """Posterior standard deviations near a point from the curvature (finite
    differences), capped by the prior's where the posterior is flat.

    Parameters
    ----------
    log_prob : callable
        The log posterior of points [n, d].
    x : ndarray[d]
        The point (a mode).
    cap : ndarray[d]
        The prior's standard deviations.

    Returns
    -------
    ndarray[d]
    """
    sd = np.array(cap, dtype=float)
    f0 = log_prob(x[None])[0]
    for k in range(len(x)):
        h = cap[k] * 1e-3
        for _ in range(12):
            d = np.zeros_like(x)
            d[k] = h
            fp, fm = log_prob(np.array([x + d, x - d]))
            curv = (fp - 2 * f0 + fm) / h**2
            if np.isfinite(curv) and curv < 0:
                s = 1.0 / np.sqrt(-curv)
                if s > 3 * h or h < 1e-9 * cap[k]:
                    sd[k] = min(s, cap[k])
                    break
            h /= 4.0
    return sd


def _start(log_prob: Callable, modes: np.ndarray, scale, walkers: int, rng) -> np.ndarray:
    """The walkers' start: shared out among the modes, jittered by a tenth of ``scale``, and
    pulled towards their mode where they started outside the prior.
    """
    ndim = modes.shape[1]
    centre = modes[np.arange(walkers) % len(modes)]
    p0 = centre + 0.1 * scale * rng.standard_normal((walkers, ndim))
    bad = ~np.isfinite(log_prob(p0))
    for _ in range(50):  # pull walkers that started outside the prior towards their mode
        if not bad.any():
            break
        p0[bad] = centre[bad] + 0.5 * (p0[bad] - centre[bad])
        bad = ~np.isfinite(log_prob(p0))
    p0[bad] = centre[bad]
    return p0


def _run_until_converged(sampler, guarded, p0, steps: int, max_steps: int) -> tuple:
    """Run the sampler in stretches of at least :data:`CHECK` steps (and of
    :data:`CHECK_FRACTION` of the chain) until the chain is longer
    than 50 autocorrelation times with a settled estimate (or 100 times), or ``max_steps``:
    (steps done, τ or None, converged, notes).
    """
    state = p0
    notes: list[str] = []
    tau_prev = None
    converged = False
    tau = None
    done = 0
    while done < max_steps:
        n = min(max(steps - done, CHECK, int(CHECK_FRACTION * done)), max_steps - done)
        state = sampler.run_mcmc(state, n, progress=False, skip_initial_state_check=True)
        if guarded.interrupted:
            raise KeyboardInterrupt
        done += n
        try:
            chain = sampler.get_chain(discard=done // 4)
            tau = emcee.autocorr.integrated_time(chain, tol=0, quiet=True)
        except Exception as e:  # noqa: BLE001 - the estimate may fail; never crash
            notes.append(f"autocorrelation estimate failed: {e}")
            tau = None
            continue
        if not np.all(np.isfinite(tau)):
            tau = None
            continue
        kept = done - done // 4
        settled = tau_prev is not None and np.all(np.abs(tau - tau_prev) < SETTLED * tau)
        tau_prev = tau
        if done >= steps and kept > 50 * tau.max() and (settled or kept > 100 * tau.max()):
            converged = True
            break
    return done, tau, converged, notes


def sample(
    log_prob: Callable,
    x0: np.ndarray,
    scale: np.ndarray,
    walkers: int,
    steps: int,
    max_steps: int,
    seed: np.random.SeedSequence,
) -> Chain:
    """Run emcee (vectorised log-probability) from around ``x0`` until converged.

    Parameters
    ----------
    log_prob : callable ndarray[n, ndim] -> ndarray[n]
    x0 : ndarray[ndim] or ndarray[k, ndim]
        Starting point (the MAP), or several modes: the walkers are shared out among them, so
        that differential-evolution moves can jump between modes.
    scale : ndarray[ndim]
        Posterior scale per parameter, for the initial jitter.
    walkers, steps, max_steps : int
        Ensemble size; minimum and maximum chain length.
    seed : numpy.random.SeedSequence
        Two children: the walkers' jitter, emcee's own generator.
    """
    modes = np.atleast_2d(x0)
    ndim = modes.shape[1]
    rng = generator(child(seed, 0))
    emcee_seed = child(seed, 1)
    p0 = _start(log_prob, modes, scale, walkers, rng)
    x0 = modes[0]
    # Differential-evolution moves: on these near-Gaussian posteriors the autocorrelation
    # time is about 11 steps (stretch move: about 36), with acceptance near 0.3.
    guarded = _Interruptible(log_prob)
    sampler = emcee.EnsembleSampler(
        walkers, ndim, guarded, vectorize=True, moves=emcee.moves.DEMove()
    )
    sampler.random_state = np.random.RandomState(np.random.MT19937(emcee_seed)).get_state()
    done, tau, converged, notes = _run_until_converged(sampler, guarded, p0, steps, max_steps)
    acc = float(np.mean(sampler.acceptance_fraction))
    if not 0.2 <= acc <= 0.5:
        notes.append(f"acceptance fraction {acc:.2f} is outside 0.2-0.5")
    if not converged:
        notes.append(
            f"not converged after {done} steps (needs > 50 autocorrelation times and a settled "
            "estimate)"
        )
    burn = done // 4
    thin = max(1, int(tau.max() / 2)) if tau is not None else 1
    flat = sampler.get_chain(discard=burn, thin=thin, flat=True)
    flat_lp = sampler.get_log_prob(discard=burn, thin=thin, flat=True)
    ess = (walkers * (done - burn) / tau) if tau is not None else None
    return Chain(
        samples=flat,
        log_prob=flat_lp,
        map_point=np.asarray(x0),
        tau=tau,
        acceptance=acc,
        steps=done,
        walkers=walkers,
        converged=converged,
        ess=ess,
        notes=tuple(notes),
    )


@dataclass(frozen=True)
class Evidence:
    """log Z with its standard error and the importance sampler's effective sample size.

    Attributes
    ----------
    log_z : float
        log Z = log mean(w).
    se : float
        Its standard error.
    ess : float
        The effective sample size (Σw)²/Σw².
    n : int
        The draws.
    """

    log_z: float
    se: float
    ess: float
    n: int


def regularised(cov: np.ndarray, rel: float = 1e-8) -> np.ndarray:
    """A symmetric positive definite version of a covariance: eigenvalues
    raised to at least ``rel`` of the largest (a chain stuck in one direction, or a Laplace width
    at a kink; scipy treats eigenvalues below ~2e-10 of the largest as zero).

    Parameters
    ----------
    cov : ndarray[d, d]
        The covariance.
    rel : float
        The smallest eigenvalue kept, relative to the largest.

    Returns
    -------
    ndarray[d, d]
    """
    cov = 0.5 * (cov + cov.T)
    w, V = np.linalg.eigh(cov)
    floor = rel * max(float(w.max()), 1e-300)
    return (V * np.maximum(w, floor)) @ V.T


#: A cell copy of a mode is drawn from only where its estimated share of the mode's mass —
#: the target density just across the spec over its density at the mode, times the copy's
#: narrower scale (:func:`cell_mixture_draws`) — is at least this. Dropping one never biases
#: the estimate (the defensive prior draws cover every cell); it only stops spending draws
#: where the posterior has next to no mass. The target itself decides, not a Gaussian tail:
#: another change pattern can hold the posterior up far from the mode.
CELL_MASS_FLOOR = 1e-6


def cell_mixture_draws(
    components: list[tuple[float, np.ndarray, np.ndarray]],
    spec: float,
    d: int,
    n: int,
    rng: np.random.Generator,
    prior: tuple[Callable, Callable],
    defensive: float = 0.2,
    df: float = 4.0,
    log_target: Callable | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Importance draws for a posterior whose first ``d`` coordinates
    meet a box ±spec where the prior jumps (the levelling spec), and ``log q`` of the mixture
    proposal.

    Each posterior mode becomes a multivariate t (ν = ``df``), plus one copy per in/out-of-spec
    cell of the box coordinates: coordinates whose mean is on the wrong side of the spec for
    that cell are moved to the boundary and their scale shrunk to that of a Gaussian tail cut
    there (σ²/distance). A posterior mass that the prior piles up just inside the spec, which a
    t centred on a mode beyond it misses, is then covered in every cell. Given ``log_target``, a
    copy whose estimated mass relative to its mode is below :data:`CELL_MASS_FLOOR` is left out.
    Half of a mode's weight goes to its own t, half to its cell copies; ``defensive`` of all
    draws come from the prior, so that the estimate stays unbiased if everything else misses.

    Parameters
    ----------
    components : list of (float, ndarray, ndarray)
        (weight, mean, covariance) of each posterior mode.
    spec : float
        The box's half-width (the levelling spec [arcsec]).
    d : int
        The box coordinates (the free tilt angles).
    n : int
        Draws.
    rng : numpy.random.Generator
        The draws' generator.
    prior : (callable, callable)
        ``(sample(rng, n), logpdf)`` of the prior.
    defensive : float
        The prior's share of the draws.
    df : float
        The t components' degrees of freedom.
    log_target : callable, optional
        The unnormalised log posterior at points [n, dim].

    Returns
    -------
    x : ndarray[n, dim]
        The draws.
    log_q : ndarray[n]
        The proposal's log density at them.

    References
    ----------
    Owen and Zhou, Safe and effective importance sampling, JASA 95 (2000) 135-143 (defensive
    mixtures).
    """
    comps = []  # (weight, loc, shape)
    cells = list(itertools.product((False, True), repeat=d))
    for share, mu, cov in components:
        mu = np.asarray(mu, dtype=float)
        sd = np.sqrt(np.diag(cov))
        own = tuple(bool(abs(mu[j]) > spec) for j in range(d))
        others, probes = [], []  # (loc, scale factors) of each copy; the points across
        for cell in cells:
            if cell == own:
                continue
            loc, f, across = mu.copy(), np.ones(len(mu)), mu.copy()
            for j, out in enumerate(cell):
                if out == own[j]:
                    continue
                side = np.sign(mu[j]) or 1.0
                loc[j] = side * spec
                across[j] = side * spec * (1 + 1e-9 if out else 1 - 1e-9)
                gap = abs(abs(mu[j]) - spec)
                f[j] = min(1.0, sd[j] / gap) if gap > 0 else 1.0
            others.append((loc, f))
            probes.append(across)
        if log_target is not None and others:
            lt = log_target(np.vstack([mu[None], np.array(probes)]))
            mass = lt[1:] - lt[0] + np.array([np.log(f).sum() for _, f in others])
            keep = ~(mass < np.log(CELL_MASS_FLOOR))  # NaN (no density at the mode): keep
            others = [c for c, k in zip(others, keep, strict=True) if k]
        comps.append((0.5 * share if others else share, mu, cov))
        for loc, f in others:
            comps.append((0.5 * share / len(others), loc, cov * np.outer(f, f)))
    weights = np.array([c[0] for c in comps])
    weights = weights / weights.sum()
    dim = len(comps[0][1])
    counts = rng.multinomial(n - int(round(defensive * n)), weights)
    dists = [stats.multivariate_t(loc=loc, shape=regularised(cov), df=df) for _, loc, cov in comps]
    parts = [
        np.atleast_2d(q.rvs(size=k, random_state=rng)).reshape(k, dim)
        for q, k in zip(dists, counts, strict=True)
        if k
    ]
    n_prior = n - int(sum(counts))
    if n_prior:
        parts.append(prior[0](rng, n_prior))
    x = np.vstack(parts)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        terms = [
            np.log((1 - defensive) * w) + np.atleast_1d(q.logpdf(x))
            for w, q in zip(weights, dists, strict=True)
        ]
        if defensive > 0:
            terms.append(np.log(defensive) + prior[1](x))
        log_q = logsumexp(np.vstack(terms), axis=0)
    return x, log_q


def evidence(log_w: np.ndarray) -> Evidence:
    """The evidence from importance log-weights.

    Parameters
    ----------
    log_w : ndarray[n]
        log(target / proposal) of the draws (−inf outside the target's support).

    Returns
    -------
    Evidence
        log Z = log mean(w), its standard error √((n/ESS − 1)/n), the ESS (Σw)²/Σw² and n.
    """
    n = len(log_w)
    finite = np.isfinite(log_w)
    if not finite.any():
        return Evidence(-np.inf, np.inf, 0.0, n)
    log_w = np.where(finite, log_w, -np.inf)
    log_z = float(logsumexp(log_w) - np.log(n))
    w = np.exp(log_w - log_w.max())
    ess = float(w.sum() ** 2 / (w**2).sum())
    se = float(np.sqrt(max(n / ess - 1.0, 0.0) / n))
    return Evidence(log_z, se, ess, n)


def weighted_probability(log_w: np.ndarray, event: np.ndarray) -> tuple[float, float]:
    """The self-normalised importance estimate of a probability.

    Parameters
    ----------
    log_w : ndarray[n]
        The draws' log-weights.
    event : ndarray[n] of bool
        Whether each draw is in the event.

    Returns
    -------
    p, se : float
        P(event) = Σ w 1(event) / Σ w and its standard error √Σ w̄²(1(event) − p)² (NaN without
        a finite weight).
    """
    finite = np.isfinite(log_w)
    if not finite.any():
        return float("nan"), float("nan")
    w = np.exp(np.where(finite, log_w, -np.inf) - log_w[finite].max())
    w = w / w.sum()
    p = float((w * event).sum())
    se = float(np.sqrt((w**2 * (event - p) ** 2).sum()))
    return p, se
