"""The prior of a changed coefficient: scale-free, like the beyond-spec tilt prior.

A coefficient that changed moved by δ from its reference, with the magnitude of δ spread
evenly over the decades between a lower scale ``a`` (default a tenth of the tolerance
half-width) and the coefficient's physical range ``R`` (a change as large as its whole 1 g
response), either sign. As a density this is the scale mixture of normals with the scale
log-uniform on [a, R]::

    p(δ) = ∫_a^R N(δ; 0, σ²) dσ / (σ ln(R/a)) = [Φ(|δ|/a) − Φ(|δ|/R)] / (|δ| ln(R/a))

which is ∝ 1/|δ| (log-uniform in |δ|) for a ≪ |δ| ≪ R, finite and smooth at 0, and falls
off like a normal of σ = R beyond R. Why this and not a normal with the tolerance as its σ:
under that normal a change of 10 tolerances is a 10-σ event (50 nats), so the clearest unit
failure there is would be called a misfit; here it costs ln(10) against a change of one
tolerance. Why not a
Student-t: its scale would still be the tolerance, with an arbitrary ν setting how gross
changes are charged; the log-uniform has no such knob and matches the tilt prior's.

For the closed-form likelihood (:mod:`.likelihood`) a changed coefficient is first given a
flat prior (its Gaussian integral is exact), and the slab enters through the expectation of
p(δ) under that flat-prior posterior N(μ, P) of δ::

    g(μ, P) = E_N(μ, P)[p(δ)] = ∫_a^R N(μ; 0, σ² + P) dσ / (σ ln(R/a))

exact for one changed coefficient per accelerometer; for several, the product of their
one-dimensional g (the posterior correlations between changed coefficients are neglected —
checked against the exact integral in tests/test_slab.py). In units of √P, g·√P·ln(R/a) =
H(|μ|/√P, a/√P) − H(|μ|/√P, R/√P) with H(x, ρ) = ∫_ρ^∞ N(x; 0, 1 + u²) du / u, which is
tabulated once (log H on a grid of asinh x and ln ρ, linear interpolation; outside the grid
its limits are closed forms).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from scipy import special

_LOG_SQRT_2PI = 0.5 * np.log(2.0 * np.pi)
#: Grid of log H: s = asinh(x) in [0, S_MAX] by DS, l = ln ρ in [L_MIN, L_MAX] by DL.
DS, S_MAX = 0.02, 15.0
DL, L_MIN, L_MAX = 0.05, -14.0, 14.0
#: Integration step in ln u (40 nodes per unit: the integrand's features are ≥ 1 wide).
_STEP = 0.025
_TOP = 40.0  # ln u where the tail is closed form (1 + u² = u² to 1e-34)


def log_density(delta, low, high) -> np.ndarray:
    """The log density of the changed-coefficient prior (module docstring).

    Parameters
    ----------
    delta : array_like
        Changes, in the coefficient's unit.
    low, high : array_like
        The lower scale a and the physical range R (broadcast).

    Returns
    -------
    ndarray
        log p(δ), elementwise.
    """
    d = np.abs(np.asarray(delta, dtype=float))
    low, high = np.asarray(low, dtype=float), np.asarray(high, dtype=float)
    norm = np.log(np.log(high / low))
    with np.errstate(divide="ignore", invalid="ignore"):
        # Φ(|δ|/a) − Φ(|δ|/R): through erf below a (no cancellation for small |δ|), through
        # the upper tails log Φ(−|δ|/R) above it (no cancellation for large |δ|).
        small = np.log(
            0.5 * (special.erf(d / (np.sqrt(2.0) * low)) - special.erf(d / (np.sqrt(2.0) * high)))
        )
        tr, ta = special.log_ndtr(-d / high), special.log_ndtr(-d / low)
        large = tr + np.log1p(-np.exp(ta - tr))
        out = np.where(d > low, large, small) - np.log(d)
    at0 = np.log(1.0 / low - 1.0 / high) - _LOG_SQRT_2PI
    return np.where(d < 1e-6 * low, at0, out) - norm


def sample(rng: np.random.Generator, low, high, size) -> np.ndarray:
    """Draws of the changed-coefficient prior: σ log-uniform on [low, high], then
    δ ~ N(0, σ²).

    Parameters
    ----------
    rng : numpy.random.Generator
        The generator.
    low, high : array_like
        The scales a and R.
    size : int or tuple
        The draws' shape.

    Returns
    -------
    ndarray
    """
    low, high = np.asarray(low, dtype=float), np.asarray(high, dtype=float)
    sigma = low * (high / low) ** rng.random(size)
    return sigma * rng.standard_normal(size)


def _log_h_closed_large_rho(x, rho):
    """Log H for ρ ≫ 1 (then 1 + u² = u²): log[(Φ(x/ρ) − ½)/x], x → 0: log(φ(0)/ρ)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        v = np.log(0.5 * special.erf(x / (np.sqrt(2.0) * rho)) / x)
    return np.where(x < 1e-8 * rho, -_LOG_SQRT_2PI - np.log(rho), v)


@lru_cache(maxsize=1)
def table() -> np.ndarray:
    """Log H on the grid [s, l] (module docstring), computed once per process (~0.1 s)."""
    s = np.arange(0.0, S_MAX + DS / 2, DS)
    x = np.sinh(s)[:, None]
    ell = np.arange(L_MIN, _TOP + _STEP / 2, _STEP)  # integration nodes in ln u
    u2 = np.exp(2.0 * ell)[None]
    # integrand in ln u: N(x; 0, 1 + u²)
    f = np.exp(-0.5 * x**2 / (1.0 + u2) - 0.5 * np.log1p(u2) - _LOG_SQRT_2PI)
    tail = np.exp(_log_h_closed_large_rho(x[:, 0], np.exp(_TOP)))[:, None]
    # H(x, ρ) = ∫_{ln ρ}^{TOP} f + tail: the reverse cumulative integral (scipy.integrate is
    # imported here, once per process: at import it cost every command 0.3 s of start-up)
    from scipy.integrate import cumulative_trapezoid

    full = cumulative_trapezoid(f, ell, axis=1, initial=0.0)
    h = full[:, -1:] - full + tail
    # the grid's ln ρ values are every (DL / STEP)-th node
    cols = np.rint(np.arange(round((L_MAX - L_MIN) / DL) + 1) * (DL / _STEP)).astype(int)
    return np.ascontiguousarray(np.log(h[:, cols]))


def _interpolate(s: np.ndarray, lr: np.ndarray) -> np.ndarray:
    """Bilinear interpolation of the table at (s, ln ρ), clamped to the grid (on the fixed
    uniform grid this is a handful of array operations: 4× faster than ndimage's generic
    map_coordinates on the likelihood's batches).
    """
    t = table()
    ns, nl = t.shape
    fs = np.minimum(s * (1.0 / DS), ns - 1.000001)
    fl = np.minimum(np.maximum((lr - L_MIN) * (1.0 / DL), 0.0), nl - 1.000001)
    i = fs.astype(np.intp)
    j = fl.astype(np.intp)
    a = fs - i
    b = fl - j
    flat = t.ravel()
    k = i * nl + j
    top = flat[k] * (1.0 - b) + flat[k + 1] * b
    bottom = flat[k + nl] * (1.0 - b) + flat[k + nl + 1] * b
    return top * (1.0 - a) + bottom * a


def _log_h_at(x: np.ndarray, s: np.ndarray, lr: np.ndarray) -> np.ndarray:
    """The log of H at x, with s = asinh x and lr = ln ρ: the table, or its limits off it."""
    out = _interpolate(s, lr)
    # Below the grid in ρ: the integrand is N(x; 0, 1) for u ≪ 1, so H grows by φ(x)·ln.
    below = lr < L_MIN
    if below.any():
        extra = -0.5 * x**2 - _LOG_SQRT_2PI + np.log(np.maximum(L_MIN - lr, 1e-300))
        out = np.where(below, np.logaddexp(out, extra), out)
    # Above the grid in ρ or in x: the closed form (1 + u² = u² where the integrand lives).
    closed = (lr > L_MAX) | (s > S_MAX)
    if closed.any():
        out = np.where(closed, _log_h_closed_large_rho(x, np.exp(lr)), out)
    return out


def log_h(x, rho) -> np.ndarray:
    """The log of H(x, ρ) = ∫_ρ^∞ N(x; 0, 1 + u²) du / u (module docstring).

    Parameters
    ----------
    x : array_like
        ≥ 0.
    rho : array_like
        > 0.

    Returns
    -------
    ndarray
        Elementwise.
    """
    x, rho = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(rho, dtype=float))
    return _log_h_at(x, np.arcsinh(x), np.log(rho))


#: Gauss-Legendre nodes in ln σ for changes near or beyond the physical range.
GL = np.polynomial.legendre.leggauss(96)


def _log_expected_direct(mu, var, low, high) -> np.ndarray:
    """Log g by quadrature over ln σ (for |μ| near or beyond R, where H(x, a/√P) − H(x, R/√P)
    cancels), elementwise on 1-d arrays.
    """
    t, w = GL
    la, lr = np.log(low), np.log(high)
    ell = 0.5 * (lr - la)[:, None] * t[None] + 0.5 * (lr + la)[:, None]
    v = np.exp(2.0 * ell) + var[:, None]
    log_f = -0.5 * mu[:, None] ** 2 / v - 0.5 * np.log(v) - _LOG_SQRT_2PI
    top = log_f.max(axis=1)
    total = (np.exp(log_f - top[:, None]) * w[None]).sum(axis=1) * 0.5
    return top + np.log(total)  # (lr − la) cancels with the 1/ln(R/a) normalisation


def log_expected_density(mu, var, low, high) -> np.ndarray:
    """The log of g(μ, P) = E_N(μ, P)[p(δ)] (module docstring): the slab's
    expected density under a flat-prior posterior of the change.

    Parameters
    ----------
    mu : array_like
        The flat-prior posterior mean of δ.
    var : array_like
        Its variance P.
    low, high : array_like
        The prior's scales a and R.

    Returns
    -------
    ndarray
        Elementwise.
    """
    mu, var, low, high = np.broadcast_arrays(
        *(np.asarray(v, dtype=float) for v in (mu, var, low, high))
    )
    sd = np.sqrt(var)
    x = np.abs(mu) / sd
    ha = log_h(x, low / sd)
    # R/√P is far above 1 (the range against what the data leave open): there the closed
    # form holds to O(P/R²); the table otherwise.
    rho_r = high / sd
    hr = _log_h_closed_large_rho(x, rho_r)
    close = rho_r <= 1e3
    if close.any():
        hr = np.where(close, log_h(x, np.minimum(rho_r, 1e3)), hr)
    # H(x, a/√P) − H(x, R/√P), the second far smaller unless |μ| is near R.
    with np.errstate(divide="ignore"):
        out = ha + np.log1p(-np.exp(np.minimum(hr - ha, 0.0)))
    out = out - np.log(sd) - np.log(np.log(high / low))
    near = np.abs(mu) > 0.1 * high
    if near.any():
        out = np.array(out, ndmin=1)
        near = np.array(near, ndmin=1)
        args = (np.array(v, ndmin=1)[near] for v in (mu, var, low, high))
        out[near] = _log_expected_direct(*args)
        out = out.reshape(mu.shape)
    return out


class ExpectedDensity:
    """:func:`log_expected_density` for
    fixed scales (one per element of the likelihood's [3, 32] changed pairs), with their
    constants computed once: the likelihood's hot path. The upper scale's H term takes its
    small-x limit −ln(√(2π) R/√P), exact to O((|μ|/R)²) where it is used (|μ| < R/100); changes
    nearer the range go through the exact function.

    Parameters
    ----------
    low, high : array_like
        The slab's scales a and R per element.
    """

    def __init__(self, low, high):
        self.low = np.asarray(low, dtype=float)
        self.high = np.asarray(high, dtype=float)
        self.log_low = np.log(self.low)
        self.log_high = np.log(self.high)
        self.norm = np.log(np.log(self.high / self.low))

    def __call__(self, mu: np.ndarray, var: np.ndarray) -> np.ndarray:
        """Log g(μ, P) elementwise, μ and P broadcasting against the scales."""
        log_sd = 0.5 * np.log(var)
        x = np.abs(mu) * np.exp(-log_sd)
        ha = _log_h_at(x, np.arcsinh(x), self.log_low - log_sd)
        hr = -_LOG_SQRT_2PI - (self.log_high - log_sd)
        with np.errstate(divide="ignore"):  # hr = ha only where |μ| ≥ R/100: replaced below
            out = ha + np.log1p(-np.exp(np.minimum(hr - ha, 0.0))) - log_sd - self.norm
        far = np.abs(mu) > 1e-2 * self.high
        if far.any():
            shape = out.shape
            low = np.broadcast_to(self.low, shape)[far]
            high = np.broadcast_to(self.high, shape)[far]
            out[far] = log_expected_density(
                np.broadcast_to(mu, shape)[far], np.broadcast_to(var, shape)[far], low, high
            )
        return out


__all__ = [
    "ExpectedDensity",
    "log_density",
    "log_expected_density",
    "log_h",
    "sample",
    "table",
]
