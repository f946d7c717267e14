"""The scale-free prior of a changed coefficient (mcal.analysis.attribution.slab) and its
closed-form marginal: every number against scipy's adaptive quadrature written here, apart
from the code.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy import integrate, stats
from scipy.stats import multivariate_normal

from mcal.analysis.attribution import slab
from mcal.analysis.attribution.likelihood import (
    Observation,
    SpikeSlabLikelihood,
    TiltDesign,
    resolve_kernel,
)
from mcal.analysis.attribution.priors import PATTERNS, UnitPrior, to_blocks
from mcal.engine.kernel import installed as kernel_installed
from mcal.errors import ConfigError
from mcal.physics.coefficients import convert
from mcal.physics.schemes import build_scheme

needs_numba = pytest.mark.skipif(not kernel_installed(), reason="numba is not installed")


def _density_by_quadrature(delta, a, r):
    """p(δ) = ∫_a^R N(δ; 0, σ²) dσ/(σ ln(R/a)), by quad over ln σ."""
    f = lambda ell: stats.norm.pdf(delta, 0.0, np.exp(ell))  # noqa: E731
    pts = [np.log(abs(delta))] if a < abs(delta) < r else None
    return integrate.quad(f, np.log(a), np.log(r), points=pts, limit=400)[0] / np.log(r / a)


def test_the_slab_density_is_the_log_uniform_scale_mixture_and_is_normalised():
    """log p(δ) against quadrature to 1e-6 from 0 to 10 R; ∫ p = 1 to 1e-6; ∝ 1/|δ| between
    the scales (|δ| p(δ) constant to 1 % over 1.5 decades well inside [a, R] = [0.1, 1e4])."""
    a, r = 0.1, 1e4
    for d in (0.0, 1e-9, 0.03, 0.1, 0.7, 5.0, 80.0, 3e3, 2e4):
        want = np.log(_density_by_quadrature(d, a, r)) if d > 0 else None
        if d == 0:
            want = np.log((1 / a - 1 / r) / np.sqrt(2 * np.pi) / np.log(r / a))
        assert float(slab.log_density(d, a, r)) == pytest.approx(want, abs=1e-6)
    total = integrate.quad(
        lambda ell: 2 * np.exp(ell + slab.log_density(np.exp(ell), a, r)), -30, 15, limit=400
    )[0]
    assert total == pytest.approx(1.0, abs=1e-6)
    d = np.geomspace(3.0, 100.0, 20)  # (1 − Φ(|δ|/R)) leaves ½ by 0.4 % at 100
    flat = d * np.exp(slab.log_density(d, a, r))
    assert flat.max() / flat.min() < 1.01


def test_slab_draws_follow_the_density():
    """Draws against the density's CDF (Kolmogorov-Smirnov on |δ| in ln units, 2e4 draws:
    p > 0.001 if right; a slab 10 % too wide in ln σ fails)."""
    a, r = 1e-3, 10.0
    x = np.abs(slab.sample(np.random.default_rng(0), a, r, 20000))
    grid = np.geomspace(1e-7, 1e3, 2000)
    pdf = 2 * np.exp(slab.log_density(grid, a, r))
    cdf = integrate.cumulative_trapezoid(pdf, grid, initial=0.0)
    cdf /= cdf[-1]
    assert stats.kstest(x, lambda v: np.interp(v, grid, cdf)).pvalue > 1e-3
    wide = np.abs(slab.sample(np.random.default_rng(0), a, r * 10 ** (0.1 * 4), 20000))
    assert stats.kstest(wide, lambda v: np.interp(v, grid, cdf)).pvalue < 1e-3


@pytest.mark.parametrize("seed", range(3))
def test_expected_density_matches_quadrature(seed):
    """log g(μ, P) = log E_N(μ,P)[p] over 200 random (μ, P, a, R) spanning the table and
    beyond it, against quad to 2e-3 (the table's interpolation error: 3e-4 measured), by the
    general function and by the likelihood's precomputed one."""
    rng = np.random.default_rng(seed)
    for _ in range(60):
        a = 10 ** rng.uniform(-3, 1)
        r = a * 10 ** rng.uniform(2, 6)
        sd = 10 ** rng.uniform(-3, 1) * a * 10 ** rng.uniform(-2, 2)
        mu = rng.choice([0.0, 1.0]) * sd * 10 ** rng.uniform(-2, 5) * rng.choice([-1, 1])
        mu = float(np.clip(mu, -5 * r, 5 * r))  # beyond, quad's integrand underflows
        lo, hi = np.log(a), np.log(r)
        # the integrand peaks at σ ≈ |μ| (or at R for a change beyond the range)
        pts = sorted({float(np.clip(np.log(max(abs(mu), 1e-300)), lo, hi - 0.05)), hi - 0.02})
        want = np.log(_g_by_quadrature(mu, sd, lo, hi, pts) / np.log(r / a))
        got = float(slab.log_expected_density(mu, sd**2, a, r))
        assert got == pytest.approx(want, abs=2e-3), (mu, sd, a, r)
        fast = slab.ExpectedDensity(np.array([a]), np.array([r]))(np.array([mu]), sd**2)
        assert float(fast[0]) == pytest.approx(want, abs=2e-3), (mu, sd, a, r)


def _g_by_quadrature(mu, sd, lo, hi, pts):
    def f(ell):
        return stats.norm.pdf(mu, 0.0, np.sqrt(np.exp(2 * ell) + sd**2))

    return integrate.quad(f, lo, hi, points=pts, limit=1000, epsabs=0, epsrel=1e-12)[0]


KERNELS = ["numpy", pytest.param("numba", marks=needs_numba)]


def _unit(
    form="normalised", kind="coefficients", convention="body", scheme="xu2019", change=(0.3, -0.05)
):
    rng = np.random.default_rng(0)
    ref = np.r_[rng.normal(0, 1e-3, 3), 1000 + rng.normal(0, 1, 3), rng.normal(0, 1e-3, 6)]
    spike = np.abs(rng.normal(1e-3, 1e-4, 12))
    tol = np.abs(rng.normal(2e-2, 1e-3, 12))
    prior = UnitPrior(form, ref, spike, tol, np.full(12, 0.1), "log-uniform", tol / 10, tol * 1e3)
    s = build_scheme(scheme)
    design = TiltDesign(s, convention, kind)
    theta = np.array([[30.0, -20.0, 10.0]])
    delta = np.zeros(12)
    delta[[0, 3]] = change  # default: accelerometer x's bias by 15 tolerances, k1 by 2.5
    D = design(theta)[0]
    y = (D @ to_blocks(convert(ref + delta, form, "output"))[..., None])[..., 0]
    S = s.estimate_covariance(3e-2) if kind == "coefficients" else s.output_covariance(3e-2)
    return prior, design, theta, D, y, S


def _exact_term(prior, D, y, S, i, z):
    """log ∫ N(y; D(x_ref + J δ), S) ∏ spike ∏ slab dδ by brute force: the unchanged
    coefficients integrated as Gaussians, the changed ones by quad / dblquad over δ."""
    G = D @ prior.J[i]
    ch = PATTERNS[z]
    Cu = G @ np.diag(np.where(ch, 0.0, prior.pattern_variance[i, z])) @ G.T + S
    idx = np.flatnonzero(ch)
    if not len(idx):
        return multivariate_normal(D @ prior.x_ref[i], Cu).logpdf(y[i])
    lo, hi = to_blocks(prior.change_low)[i], to_blocks(prior.change_range)[i]
    Gc, r = G[:, idx], y[i] - D @ prior.x_ref[i]
    P = np.linalg.inv(Gc.T @ np.linalg.solve(Cu, Gc))
    mu = P @ Gc.T @ np.linalg.solve(Cu, r)
    sd = np.sqrt(np.diag(P))
    base = multivariate_normal(D @ prior.x_ref[i] + Gc @ mu, Cu).logpdf(y[i])

    Pinv = np.linalg.inv(P)

    def f(*d):  # the likelihood is Gaussian in δ_C: N(y; …) = e^base · e^(−½ (d−μ)ᵀP⁻¹(d−μ))
        e = np.array(d) - mu
        dens = 1.0
        for v, j in zip(d, idx, strict=True):  # the slab's density, written out here
            v = max(abs(v), 1e-300)  # p is smooth at 0; its formula is 0/0 there
            norm = 2 * v * math.log(hi[j] / lo[j])
            dens *= (math.erf(v / math.sqrt(2) / lo[j]) - math.erf(v / math.sqrt(2) / hi[j])) / norm
        return math.exp(-0.5 * e @ Pinv @ e) * dens

    if len(idx) == 1:
        v = integrate.quad(f, mu[0] - 12 * sd[0], mu[0] + 12 * sd[0], limit=400)[0]
    else:
        box = [mu[k] + s * 10 * sd[k] for k in (0, 1) for s in (-1, 1)]
        v = integrate.dblquad(lambda b, a: f(a, b), *box, epsrel=1e-9)[0]
    return np.log(v) + base


@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize(
    "form, kind, convention, scheme, change",
    [
        ("normalised", "coefficients", "body", "xu2019", (0.3, -0.05)),
        ("output", "raw", "level", "twelve-90", (0.3, -0.05)),
        ("normalised", "coefficients", "level", "xu2019", (4.0, 0.1)),  # 200 tolerances: R/5
    ],
)
def test_pattern_terms_with_the_log_uniform_slab_match_brute_force(
    form, kind, convention, scheme, change, kernel
):
    """Every pattern with at most two changed coefficients, of the accelerometer whose bias
    moved by 15 (200) tolerances, against brute-force integration to 1e-3 nats (one change:
    the closed form is exact up to the table, 3e-4; two: the product of one-dimensional g, the
    neglected posterior correlation measured at 1e-4 here), in either kernel. The changes
    beyond R/100 and R/10 are the expected density's exact branches (table with both scales,
    and Gauss-Legendre quadrature)."""
    prior, design, theta, D, y, S = _unit(form, kind, convention, scheme, change)
    lik = SpikeSlabLikelihood(design, Observation(kind, y, S), prior, kernel=kernel)
    assert lik.kernel == kernel
    T = lik.pattern_terms(theta)[0]
    for z in range(16):
        if PATTERNS[z].sum() <= 2:
            assert T[0, z] == pytest.approx(_exact_term(prior, D, y, S, 0, z), abs=1e-3), z


def test_flat_prior_route_reproduces_the_normal_slab_exactly(monkeypatch):
    """With g replaced by the normal slab's own expectation, E_N(μ,P)[N(δ; 0, v)] =
    N(μ; 0, P + v), the flat-prior route gives the normal slab's terms for every pattern
    with one change (exact identity, to 1e-8)."""
    prior, design, theta, D, y, S = _unit()
    v = prior.working_sigma**2

    def normal_g(self, mu, var):  # [n, 3, 32] pairs, variances of each pair's coefficient
        return stats.norm.logpdf(mu, 0.0, np.sqrt(var + to_blocks(v)[:, np.nonzero(PATTERNS)[1]]))

    monkeypatch.setattr(slab.ExpectedDensity, "__call__", normal_g)
    obs = Observation("coefficients", y, S)
    flat = SpikeSlabLikelihood(design, obs, prior)
    as_normal = dataclasses.replace(prior, slab="normal", changed_sigma=prior.working_sigma)
    normal = SpikeSlabLikelihood(design, obs, as_normal)
    a, b = flat.pattern_terms(theta)[0], normal.pattern_terms(theta)[0]
    at_most_one = PATTERNS.sum(axis=1) <= 1
    np.testing.assert_allclose(a[:, at_most_one], b[:, at_most_one], rtol=1e-8)


@needs_numba
@pytest.mark.parametrize("slab_shape", ["log-uniform", "normal"])
@pytest.mark.parametrize(
    "form, kind, convention, scheme",
    [("normalised", "coefficients", "body", "xu2019"), ("output", "raw", "level", "twentyfour")],
)
def test_the_compiled_pattern_sums_are_numpys(form, kind, convention, scheme, slab_shape):
    """The numba kernel against numpy's on 2000 tilts from the unit's own to 2° away, both
    slabs: every term to 1e-12 of its size plus the whitened residual q it is computed from
    (same operations; the C library's log, exp, erf against numpy's, the pivots' reciprocals
    multiplied: a few 1e-16 apart, grown by the cancellation in
    q − bᵀ(A + Σ⁻¹)⁻¹b where a far tilt leaves a large residual); the log-likelihood near
    the unit's tilt to 1e-12."""
    prior, design, theta, D, y, S = _unit(form, kind, convention, scheme)
    if slab_shape == "normal":
        prior = dataclasses.replace(prior, slab="normal", changed_sigma=prior.working_sigma)
    obs = Observation(kind, y, S)
    fast = SpikeSlabLikelihood(design, obs, prior, kernel="numba")
    slow = SpikeSlabLikelihood(design, obs, prior, kernel="numpy")
    rng = np.random.default_rng(1)
    th = theta + rng.normal(0, 1, (2000, 3)) * np.logspace(0, np.log10(7200), 2000)[:, None]
    a, b = slow.pattern_terms(th), fast.pattern_terms(th)
    scale = np.abs(a) + slow.project(th).q[..., None] + 1.0
    assert np.all(np.isfinite(b))
    assert np.max(np.abs(a - b) / scale) < 1e-12
    near = th[:200]  # within 10″ or so of the unit's tilt
    np.testing.assert_allclose(slow.log_like(near), fast.log_like(near), rtol=1e-12)


def test_the_kernel_choice(monkeypatch):
    """numpy is always there; numba where installed (auto takes it); mcal.options(kernel)
    where the config says auto; a bad name (config or option) is a one-line error naming
    where it came from."""
    from mcal import runtime

    assert resolve_kernel("numpy") == "numpy"
    with runtime.options(kernel="numpy"):
        assert resolve_kernel("auto") == "numpy"
    with pytest.raises(ConfigError, match="compute.kernel = 'gpu'"):
        resolve_kernel("gpu")
    want = "numba" if kernel_installed() else "numpy"
    assert resolve_kernel("auto") == want
