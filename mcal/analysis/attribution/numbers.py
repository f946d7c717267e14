"""Every number a verdict needs from one tilt fit (:func:`numbers`): for given priors (the
configured ones or a prior-sensitivity variant), the importance weights give the evidence,
P(beyond spec | y), P(changed) per coefficient (Rao-Blackwellised over the patterns) and
posterior draws of the true coefficients; the variants share the draws' random numbers
(common random numbers), so their differences are the priors', not Monte Carlo noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import logsumexp

from ...seeds import generator
from . import sampling
from .full import zeta_changed, zeta_log_prior
from .likelihood import (
    SpikeSlabLikelihood,
)
from .posterior import TiltFit, _nearest
from .priors import PATTERNS, TiltPrior, UnitPrior, from_blocks

_LOG2PI = np.log(2.0 * np.pi)


@dataclass(frozen=True)
class CommonNumbers:
    """Common random numbers of one unit's posterior draws (reused by every prior variant).

    Attributes
    ----------
    resample : ndarray
        [Nc] stratified uniforms.
    pattern : ndarray
        [Nc, 3] uniforms.
    eps : ndarray
        [4, Nc, 3] standard normals.
    """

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
    """The posterior numbers of one unit under one choice of priors.

    Attributes
    ----------
    log_z : float
        log p(data) under the priors.
    log_z_se : float
        Its Monte Carlo standard error.
    importance_ess : float
        The importance weights' effective sample size.
    log_z_within : float
        Log ∫ p(y|θ) W(θ) dθ (the within-spec component alone).
    log_z_beyond : float
        Log ∫ p(y|θ) B(θ) dθ.
    log_bf_se : float
        Standard error of log Z_beyond − log Z_within.
    log_lr_beyond : float
        Max log p(y|θ) beyond spec − max within: the data's own answer.
    beyond_angles : list[int]
        The angles the beyond-spec event is about.
    identified : list[int]
        Free angles whose posterior sd is within the spec.
    p_beyond : float
        P(an identified angle beyond spec | data).
    p_beyond_se : float
        Its Monte Carlo standard error.
    p_changed : ndarray
        [12].
    theta : ndarray
        [Nc, 3] posterior draws of the tilt (resampled).
    draws : ndarray
        [Nc, 12] posterior draws of the true coefficients, config form.
    """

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
    """Importance log-weights of the draws, p(y | θ) π(θ) / q, for the given
    priors.

    Parameters
    ----------
    fit : TiltFit
        The fit (its draws and proposal densities).
    tilt : TiltPrior
        The tilt's prior (the stated one, or a variant).
    unit : UnitPrior
        The unit's prior.
    shape : {'normal', 'uniform'}
        The spike's and slab's shape.
    log_like : ndarray[N], optional
        :func:`draw_log_like`, if already computed.

    Returns
    -------
    ndarray[N]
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
    """Log p(y | θ) of every draw with the coefficients integrated out
    (closed form, every unit of a shared fit), or log p(y, ζ | θ) (full path).

    Parameters
    ----------
    fit : TiltFit
        The fit.
    unit : UnitPrior
        The unit's prior (its p_change enters the pattern mixture).
    shape : {'normal', 'uniform'}
        The spike's and slab's shape.

    Returns
    -------
    ndarray[N]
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
    """The posterior numbers of one unit of a fit under given priors.

    Parameters
    ----------
    fit : TiltFit
        The fit (one unit, or several sharing the tilt).
    k : int
        The unit's index in the fit.
    liks : list of SpikeSlabLikelihood
        The fit's units' likelihoods.
    tilt : TiltPrior
        The tilt's prior.
    unit : UnitPrior
        The unit's prior.
    crn : CommonNumbers
        The common random numbers of the resampling (the same for every prior variant).
    shape : {'normal', 'uniform'}
        The spike's and slab's shape.
    beyond_angles : list of int, optional
        The angles P(beyond spec) is about; default the free angles the data identify
        (posterior sd within the spec).

    Returns
    -------
    Numbers
        The evidences (within, beyond the spec), P(beyond spec | data) with its standard
        error, P(changed | data) per coefficient, the resampled tilts [arcsec] and coefficient
        draws.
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
    """The posterior standard deviation of each angle within the modes
    (draws assigned to the nearest mode, variances pooled). An angle the data resolve at each of
    several discrete explanations is identified, although its overall spread is large.

    Parameters
    ----------
    theta : ndarray[n, 3]
        Posterior draws [arcsec].
    modes : ndarray[m, 3]
        The modes [arcsec].
    free : list of int
        The free angles.

    Returns
    -------
    ndarray[3]
        [arcsec].
    """
    labels = _nearest(theta[:, free], modes[:, free])
    var = np.zeros(3)
    for m in np.unique(labels):
        x = theta[labels == m]
        var += len(x) * x.var(axis=0)
    return np.sqrt(var / len(theta))


def pilot_p_beyond(fit: TiltFit, tilt: TiltPrior, beyond_angles: list[int]):
    """P(beyond spec) from the adaptive importance sampler's pilot draws
    (independent of the final draws: a cross-check of their estimate).

    Parameters
    ----------
    fit : TiltFit
        The fit (its pilot).
    tilt : TiltPrior
        The tilt's prior.
    beyond_angles : list of int
        The angles P(beyond spec) is about.

    Returns
    -------
    p, se : float
    """
    assert fit.pilot is not None
    th, log_w = fit.pilot
    return sampling.weighted_probability(log_w, ~tilt.inside(th, beyond_angles))


def chain_p_beyond(fit: TiltFit, tilt: TiltPrior, beyond_angles: list[int]) -> tuple[float, float]:
    """P(beyond spec) from the chain, re-weighted from the sampling prior
    to the actual one (a cross-check of the importance estimate).

    Parameters
    ----------
    fit : TiltFit
        The fit (its chain).
    tilt : TiltPrior
        The tilt's prior.
    beyond_angles : list of int
        The angles P(beyond spec) is about.

    Returns
    -------
    p : float
        The estimate.
    efficiency : float
        (Σw)²/(n Σw²) of the re-weighting: multiply the chain's ESS by it.
    """
    th = fit.chain.samples
    lr = tilt.log_ratio(th)
    w = np.exp(lr - lr.max())
    p = float((w * ~tilt.inside(th, beyond_angles)).sum() / w.sum())
    return p, float(w.sum() ** 2 / (len(w) * (w**2).sum()))


__all__ = [
    "CommonNumbers",
    "Numbers",
    "chain_p_beyond",
    "draw_log_like",
    "log_weights",
    "numbers",
    "pilot_p_beyond",
    "within_mode_sd",
]
