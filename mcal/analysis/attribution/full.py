"""The full-dimensional path of the posterior (``inference.method: full``): the tilt and the
twelve standardised coefficient offsets ζ sampled together, for spikes and slabs that are not
Gaussian (uniform ones), where the coefficients cannot be integrated out in closed form.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ...physics.coefficients import convert
from ...seeds import child, generator
from . import sampling
from .likelihood import (
    SpikeSlabLikelihood,
)
from .posterior import (
    TiltFit,
    _batched,
    _chain_from,
    _components,
    _embed,
    _log_h,
    find_tilt_modes,
    gauss_newton_start,
)
from .priors import TiltPrior, UnitPrior, to_blocks
from .problem import InferenceProblem

_LOG2PI = np.log(2.0 * np.pi)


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
    """The log density of the standardised offsets under the spike and
    slab, summed over the 12 coefficients.

    Parameters
    ----------
    zeta : ndarray[n, 12]
        ζ = (c − reference) / reference_sigma.
    prior : UnitPrior
        The unit's prior.
    shape : {'normal', 'uniform'}
        The spike's and slab's shape.

    Returns
    -------
    ndarray[n]
    """
    spike, slab = _zeta_terms(zeta, prior, shape)
    lp, lq = np.log(prior.p_change), np.log1p(-prior.p_change)
    return np.logaddexp(lq + spike, lp + slab).sum(axis=1)


def zeta_changed(zeta: np.ndarray, prior: UnitPrior, shape: str) -> np.ndarray:
    """P(changed | ζ) per coefficient.

    Parameters
    ----------
    zeta : ndarray[n, 12]
        Standardised offsets.
    prior : UnitPrior
        The unit's prior.
    shape : {'normal', 'uniform'}
        The spike's and slab's shape.

    Returns
    -------
    ndarray[n, 12]
    """
    spike, slab = _zeta_terms(zeta, prior, shape)
    lp, lq = np.log(prior.p_change), np.log1p(-prior.p_change)
    a, b = lq + spike, lp + slab
    return np.exp(b - np.logaddexp(a, b))


def full_log_like(lik: SpikeSlabLikelihood, theta: np.ndarray, zeta: np.ndarray) -> np.ndarray:
    """Log p(y | θ, c) with c = reference + reference_sigma·ζ carried to the
    output form exactly (no linearisation).

    Parameters
    ----------
    lik : SpikeSlabLikelihood
        The unit's likelihood (its data and design).
    theta : ndarray[n, 3]
        Tilts [arcsec].
    zeta : ndarray[n, 12]
        Standardised offsets.

    Returns
    -------
    ndarray[n]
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
    """Sample the tilt and the 12 standardised coefficient offsets together
    (DESIGN §2.7's full-dimensional path), for non-Gaussian (uniform) spikes and slabs. The
    modes are those of the closed-form model (its Gaussian counterpart); at each, the offsets
    start at their conditional mean under the most probable change pattern.

    Parameters
    ----------
    lik : SpikeSlabLikelihood
        The unit's likelihood.
    tilt : TiltPrior
        The tilt's prior.
    problem : InferenceProblem
        The problem (sampler settings).
    seed : numpy.random.SeedSequence
        The fit's stream.

    Returns
    -------
    TiltFit
        The draws of θ and ζ, the chain's diagnostics and the modes.

    References
    ----------
    Foreman-Mackey et al. 2013, emcee: the MCMC hammer, PASP 125, 306.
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


__all__ = ["fit_full", "full_log_like", "zeta_changed", "zeta_log_prior"]
