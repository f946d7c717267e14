"""Bayesian attribution (DESIGN §2.7-2.8, issue 'Attribution you can trust on marginal cases').

Sources and tolerances:
- the spike-and-slab likelihood against brute-force Gaussian algebra with scipy (1e-8:
  float64 on covariances spanning eight orders of magnitude);
- the priors against numerical integration (1e-9) and sampling (4 binomial s.e.);
- posterior probabilities and evidences against 3-D quadrature on marginal cases (4
  importance-sampling s.e. plus the quadrature's own change between two grid steps);
- the closed form against the full-dimensional path (Monte Carlo errors, stated per check);
- the decision rule on a table of cases (exact);
- verdicts on the worked example, the issue's cases, and fleets near every limit.
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml
from scipy import integrate
from scipy.special import logsumexp
from scipy.stats import multivariate_normal

import mcal
from mcal.analysis.attribution import sampling
from mcal.analysis.attribution.attribute import UnitData, attribute, coefficients_from_raw
from mcal.analysis.attribution.decision import RULES, DecisionInput, decide
from mcal.analysis.attribution.likelihood import Observation, SpikeSlabLikelihood, TiltDesign
from mcal.analysis.attribution.posterior import likelihood_of
from mcal.analysis.attribution.priors import (
    X_INDEX,
    AngleDensity,
    TiltPrior,
    UnitPrior,
    from_blocks,
    output_jacobian,
    to_blocks,
)
from mcal.analysis.attribution.results import UnitVerdict, VerdictFile
from mcal.analysis.attribution.validation import (
    calibration_summary,
    fleet,
    prior_predictive_study,
    simulate_measurement,
)
from mcal.analysis.attribution.verdict import WITHHELD
from mcal.analysis.attribution.wording import decision_rule, with_words
from mcal.cli import main
from mcal.engine.kernel import installed as kernel_installed
from mcal.errors import InputError
from mcal.parallel import pmap
from mcal.physics.coefficients import COEFFICIENTS, convert
from mcal.physics.model import noise_free_estimate
from mcal.physics.rotations import rotation_soa
from mcal.physics.schemes import build_scheme
from mcal.report.acceptance import render_acceptance
from mcal.workflow import infer
from mcal.workflow.pilot import inference_problem

from . import forward

ROOT = Path(__file__).parents[1]
CONFIG = ROOT / "configs" / "xu2019-attribution.yaml"
MEASURED = ROOT / "configs" / "xu2019-measured.csv"
VALIDATION_BODY = ROOT / "configs" / "validation-body.yaml"
VALIDATION_LEVEL = ROOT / "configs" / "validation-level.yaml"
ARCSEC = np.pi / 648000


def config(**inference):
    cfg = yaml.safe_load(CONFIG.read_text())
    cfg["inference"].update(inference)
    return cfg


@pytest.fixture(scope="module")
def problem():
    return inference_problem(mcal.load_config(CONFIG))


def one(problem, measured, raw=None, serial="x"):
    """One unit's verdict with its words (what the command line writes)."""
    return with_words(attribute(problem, [UnitData(serial, measured, raw)])[0].verdict)


# --- the priors ------------------------------------------------------------------------------


@pytest.mark.parametrize("shape", ["log-uniform", "uniform"])
def test_angle_density_is_normalised_and_its_cdf_inverts(shape):
    """f has mass ½ within the spec and ½ beyond (1e-9, quad); ppf∘cdf = identity (1e-12);
    the sampling density h is continuous at ±spec."""
    a = AngleDensity(10.0, -7200.0, 3600.0, shape)
    for dens in (a, a.continuous()):
        pieces = [(-7200, -10), (-10, 10), (10, 3600)]
        mass = [
            integrate.quad(lambda t, d=dens: np.exp(d.logpdf(np.array(t))), *p)[0] for p in pieces
        ]
        assert sum(mass) == pytest.approx(1.0, abs=1e-9)
        v = np.linspace(1e-9, 1 - 1e-9, 2001)
        np.testing.assert_allclose(dens.cdf(dens.ppf(v)), v, atol=1e-12)
    assert mass[1] != pytest.approx(0.5)  # the last one is h: not half inside
    assert sum(
        integrate.quad(lambda t: np.exp(a.logpdf(np.array(t))), -10, 10)[:1]
    ) == pytest.approx(0.5)
    h = a.continuous()
    left, right = np.exp(h.logpdf(np.array([9.9999999, 10.0000001])))
    assert left == pytest.approx(right, rel=1e-6)


def test_tilt_prior_mixture_weights_and_moments():
    """P(beyond spec) under π is prior_beyond_spec; the 7 beyond-spec patterns are equally
    likely; the analytic standard deviation matches sampling (4 standard errors)."""
    a = AngleDensity(10.0, -7200.0, 7200.0)
    p = TiltPrior((a, a, a), 0.3)
    rng = np.random.default_rng(1)
    n = 200_000
    th = p.sample(rng, n)
    beyond = ~p.inside(th)
    assert beyond.mean() == pytest.approx(0.3, abs=4 * math.sqrt(0.3 * 0.7 / n))
    out = np.abs(th[beyond]) > 10
    patterns = out @ np.array([1, 2, 4])
    counts = np.bincount(patterns, minlength=8)[1:]
    expect = beyond.sum() / 7
    assert np.all(np.abs(counts - expect) < 4 * np.sqrt(expect))
    sd = th.std(axis=0)
    np.testing.assert_allclose(p.std, sd, rtol=4 / np.sqrt(2 * n) * 10)  # heavy tails: ×10
    # The density of u integrates to 1 and logpdf(θ) matches it through the transform.
    u = p.to_u(th[:1000])
    lhs = p.logpdf(th[:1000])
    jac = sum(p.sampling[k].logpdf(th[:1000, k]) for k in range(3))
    np.testing.assert_allclose(p.log_density_u(u) - p.log_sampling_u(u) + jac, lhs, atol=1e-9)


def test_level_convention_leaves_gamma_out(problem):
    cfg = config()
    cfg["tilt"]["convention"] = "level"
    cfg["scheme"] = "twelve-90"
    p = inference_problem(mcal.load_config(cfg))
    assert p.tilt.free == [0, 1] and p.tilt.angles[2] is None


# --- the likelihood ------------------------------------------------------------------------------


def test_blocks_round_trip():
    c = np.arange(12.0)
    np.testing.assert_array_equal(from_blocks(to_blocks(c)), c)
    assert [COEFFICIENTS[i] for i in X_INDEX[1]] == ["k0_y", "E_yx", "k1_y", "E_yz"]


@pytest.mark.parametrize("convention", ["body", "level"])
@pytest.mark.parametrize("scheme", ["xu2019", "twelve-90", "twentyfour"])
def test_design_reproduces_the_physics(convention, scheme):
    """D(θ) x equals the least-squares estimate (coefficients) and the outputs (raw), 1e-12."""
    s = build_scheme(scheme)
    rng = np.random.default_rng(1)
    c = np.r_[rng.normal(0, 1e-3, 3), 1 + rng.normal(0, 1e-3, 3), rng.normal(0, 1e-3, 6)]
    theta = rng.normal(0, 500, 3)
    R = rotation_soa(*(theta * ARCSEC))
    D = TiltDesign(s, convention, "coefficients")(theta)[0]
    est = from_blocks((D @ to_blocks(c)[..., None])[..., 0])
    np.testing.assert_allclose(est, noise_free_estimate(c, s, R, convention), atol=1e-12)
    D = TiltDesign(s, convention, "raw")(theta)[0]
    raw = (D @ to_blocks(c)[..., None])[..., 0].T
    # the raw outputs against the test suite's independent forward model (tests/forward.py)
    want = forward.outputs(c, s.codes, convention, theta * ARCSEC)
    np.testing.assert_allclose(raw, want, atol=1e-12)


@pytest.mark.parametrize("form", ["output", "normalised"])
@pytest.mark.parametrize(
    ("kind", "convention", "scheme"),
    [
        ("coefficients", "body", "xu2019"),
        ("coefficients", "level", "twelve-90"),
        ("raw", "level", "twelve-180"),
    ],
)
def test_pattern_terms_equal_brute_force_gaussians(form, kind, convention, scheme):
    """Every pattern's log N(y; D x_ref, D J Σ_z Jᵀ Dᵀ + S) against scipy to 1e-8 (the normal
    matrix DᵀS⁻¹D of the Woodbury form squares the condition number of covariances that span
    eight orders of magnitude with k1 = 1000; 1e-8 of a log-likelihood is irrelevant); and
    the conditional draws of the coefficients against the analytic posterior (mean within 4
    s.e., sd within 4 % — 2e4 draws, 1/√(2n) = 0.5 %)."""
    rng = np.random.default_rng(0)
    ref = np.r_[rng.normal(0, 1e-3, 3), 1000 + rng.normal(0, 1, 3), rng.normal(0, 1e-3, 6)]
    prior = UnitPrior(
        form,
        ref,
        np.abs(rng.normal(1e-3, 1e-4, 12)),
        np.abs(rng.normal(2e-2, 1e-3, 12)),
        np.full(12, 0.1),
    )
    s = build_scheme(scheme)
    design = TiltDesign(s, convention, kind)
    theta = np.array([[30.0, -20.0, 10.0], [500.0, 100.0, -50.0]])
    c_true = ref + prior.changed_sigma * rng.standard_normal(12) * 0.1
    D = design(theta[:1])[0]
    y = (D @ to_blocks(convert(c_true, form, "output"))[..., None])[..., 0]
    S = s.estimate_covariance(1e-2) if kind == "coefficients" else s.output_covariance(1e-2)
    lik = SpikeSlabLikelihood(design, Observation(kind, y, S), prior)
    T = lik.pattern_terms(theta)
    for n in range(2):
        Dn = design(theta[n : n + 1])[0]
        for i in range(3):
            G = Dn @ prior.J[i]
            for z in (0, 5, 15):
                C = G @ np.diag(prior.pattern_variance[i, z]) @ G.T + S
                want = multivariate_normal(Dn @ prior.x_ref[i], C).logpdf(y[i])
                assert T[n, i, z] == pytest.approx(want, rel=1e-8, abs=1e-8)
    # The marginal over the 16 patterns is their prior-weighted sum.
    want = logsumexp(T + prior.log_pattern_prior, axis=-1).sum(axis=-1)
    np.testing.assert_allclose(lik.log_like(theta), want, rtol=1e-12)
    n = 20000
    draws = lik.draw_coefficients(
        np.repeat(theta[:1], n, 0), np.full((n, 3), 3), rng.standard_normal((4, n, 3))
    )
    i = 1
    G = D @ prior.J[i]
    prec = G.T @ np.linalg.solve(S, G) + np.diag(1 / prior.pattern_variance[i, 3])
    cov = np.linalg.inv(prec)
    mean = cov @ G.T @ np.linalg.solve(S, y[i] - D @ prior.x_ref[i])
    got = draws[:, X_INDEX[i]] - ref[X_INDEX[i]]
    se = np.sqrt(np.diag(cov) / n)
    assert np.all(np.abs(got.mean(0) - mean) < 4 * se)
    np.testing.assert_allclose(got.std(0), np.sqrt(np.diag(cov)), rtol=0.04)


def test_pattern_terms_do_not_depend_on_the_batching(problem):
    """The importance draws' terms are computed BATCH rows at a time: every row on its own, so
    one call, batches and single rows agree bit for bit."""
    from mcal.analysis.attribution.likelihood import BATCH
    from mcal.analysis.attribution.posterior import _batched

    lik = likelihood_of(problem, UnitData("x", problem.unit.reference))
    theta = np.random.default_rng(1).normal(0, 300, (3 * BATCH + 7, 3))
    whole = lik.pattern_terms(theta)
    assert np.array_equal(_batched(lik.pattern_terms, theta), whole)
    assert np.array_equal(
        np.concatenate([lik.pattern_terms(t[None]) for t in theta[:9]]), whole[:9]
    )


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_units_after_an_engine_run_reuse_the_heap_instead_of_faulting_pages_in():
    """engine.allocator's thresholds (glibc's adaptive ceiling, set at every run and fit and
    kept): after an engine run, as on a Dask worker after a sweep, the second and third units
    of a process fault in under 2000 pages each (10-224 measured). With 128 kB fixed thresholds
    — what the previous version set back after every run — each faults in 43 000-59 000 (with
    the adaptive importance sampler's 10 000 draws; 110 000 with the earlier 25 000, 0.15 s of
    system time: scripts/allocator.py, docs/performance.md), so the check can fail. The
    verdicts equal those with glibc's own rule (mcal.options(malloc_tuning=False)), number for
    number: the allocator changes none. Each setting in a fresh process (mcal.bench.heap_probe)."""

    def run(tuning, thresholds=None):
        code = (
            f"import json, mcal; mcal.options(malloc_tuning={tuning}); "
            "from mcal.bench import heap_probe; "
            f"print(json.dumps(heap_probe(3, {thresholds})))"
        )
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
        assert out.returncode == 0, out.stderr
        return json.loads(out.stdout)

    kept = run(None)
    assert all(u["faults"] < 2000 for u in kept[1:]), [u["faults"] for u in kept]
    fixed = run(None, (128 << 10, 128 << 10))
    assert all(u["faults"] > 20_000 for u in fixed[1:]), [u["faults"] for u in fixed]
    glibc = run(False)
    verdicts = [[u["verdict"] for u in r] for r in (glibc, kept, fixed)]
    assert verdicts[0] == verdicts[1] == verdicts[2]


def test_memoised_pattern_sums_equal_the_direct_marginal():
    """The numbers of every prior variant reuse exp(terms − max) (numbers._pattern_sums):
    log p(y | θ) and P(z | θ, y) against the direct log-sum-exp to 1e-12 — also where the
    only likely pattern has prior probability 0 and every allowed one is 1000 below it (the
    scaled sum underflows; those rows are summed exactly)."""
    from types import SimpleNamespace

    from mcal.analysis.attribution.likelihood import combine
    from mcal.analysis.attribution.numbers import _pattern_posterior, draw_log_like
    from mcal.analysis.attribution.posterior import TiltFit

    rng = np.random.default_rng(2)
    terms = rng.normal(0, 30, (2, 500, 3, 16))
    terms[0, :10, 1] = -1000.0
    terms[0, :10, 1, 15] = 0.0
    p = rng.uniform(0.05, 1, (3, 16))
    p[1, 15] = 0.0
    with np.errstate(divide="ignore"):
        lpz = np.log(p / p.sum(-1, keepdims=True))
    prior = SimpleNamespace(log_pattern_prior=lpz)
    fit = TiltFit(chain=None, modes=None, theta=None, log_q=None, terms=terms)
    want = combine(terms, lpz).sum(axis=0)
    got = draw_log_like(fit, prior, "normal")
    assert np.all(np.isfinite(got))
    np.testing.assert_allclose(got, want, rtol=1e-12)
    w = rng.dirichlet(np.ones(500))
    idx = rng.integers(0, 500, 50)
    mean, at = _pattern_posterior(fit, 0, prior, w, idx)
    a = terms[0] + lpz
    post = np.exp(a - logsumexp(a, axis=-1, keepdims=True))
    np.testing.assert_allclose(at, post[idx], rtol=1e-12, atol=1e-300)
    np.testing.assert_allclose(mean, np.einsum("n,niz->iz", w, post), rtol=1e-12)


def test_normalised_prior_jacobian_matches_finite_differences(problem):
    c = problem.unit.reference.copy()
    J = output_jacobian(c, "normalised")
    h = 1e-7
    for k in range(4):
        d = np.zeros(12)
        d[k] = h
        fd = convert(c + d, "normalised", "output") - convert(c - d, "normalised", "output")
        np.testing.assert_allclose(J[:, k], fd / (2 * h), atol=1e-8)


# --- posterior numbers against quadrature, on the marginal cases ------------------------------


def _axis_edges(centre, half, step, spec, limit, n_geo):
    """Cell edges over the whole prior range [−limit, limit] of one angle: cells of ``step``
    on [centre − half, centre + half] (the posterior's peak), about 4 steps wide elsewhere
    within spec, ``n_geo`` geometric cells out to ±limit; ±spec is always an edge (the prior
    jumps there)."""
    lo, hi = centre - half, centre + half
    assert -spec < lo < spec < hi < limit
    fine = np.arange(lo, hi + step / 2, step)
    within = np.linspace(-spec, lo, int(np.ceil((lo + spec) / (4 * step))) + 1)
    left = -np.geomspace(limit, spec, n_geo + 1)
    right = np.geomspace(hi, limit, n_geo + 1)
    edges = np.unique(np.concatenate([left, within, fine, right]))
    assert np.isclose(edges, spec).any() and np.isclose(edges, -spec).any()
    return edges


def _quadrature(problem, lik, centre, half, step, n_geo):
    """P(beyond) and log Z by the midpoint rule on a product grid over the whole prior range
    (±7200″ per angle). The whole range matters: besides its peak the posterior has a plateau
    e^-17 below it where one angle is near 0 and a changed coefficient explains the data, flat
    over the range (found when this check was mended — a box around the peak missed it)."""
    limit = 7200.0
    edges = [
        _axis_edges(c, h, step, problem.tilt.spec, limit, n_geo)
        for c, h in zip(centre, half, strict=True)
    ]
    mids = [(e[1:] + e[:-1]) / 2 for e in edges]
    g = np.stack(np.meshgrid(*mids, indexing="ij"), -1).reshape(-1, 3)
    log_w = sum(np.meshgrid(*[np.log(np.diff(e)) for e in edges], indexing="ij")).reshape(-1)
    ll = np.concatenate([lik.log_like(g[i : i + 50000]) for i in range(0, len(g), 50000)])
    lp = problem.tilt.logpdf(g) + ll + log_w
    inside = problem.tilt.inside(g)
    p_beyond = 1.0 / (1.0 + np.exp(logsumexp(lp[inside]) - logsumexp(lp[~inside])))
    return p_beyond, logsumexp(lp)


@pytest.mark.parametrize("shape", ["log-uniform", "uniform"])
def test_beyond_spec_probability_at_1_5_spec_matches_quadrature(shape):
    """A healthy unit on a table tilted by 15″ in every angle (1.5 × the 10″ spec): the
    importance-sampling P(beyond) and log Z agree with 3-D quadrature over the whole prior
    range (4 s.e. + the grid's own change between steps 1″ and 0.5″, conservative: measured
    for the flat prior, P(beyond) goes 0.982, 0.970, 0.963 at steps 1, 0.5, 0.25).

    The scale-free prior calls the tilt beyond spec with P > 0.999; the flat prior over
    ±7200″ charges it the Occam factor of the whole range and is far less sure — the reason
    the default is scale-free (issue: 'a clear 15″ tilt on a 10″ spec').
    """
    p = inference_problem(mcal.load_config(config(beyond_spec_prior=shape)))
    m, _ = simulate_measurement(p, p.unit.reference, [15.0] * 3, np.random.default_rng(3))
    v = one(p, m)
    lik = likelihood_of(p, UnitData("q", m))
    coarse = _quadrature(p, lik, [15.0] * 3, [6.0] * 3, 1.0, 12)
    fine = _quadrature(p, lik, [15.0] * 3, [6.0] * 3, 0.5, 25)
    grid_p, grid_z = abs(fine[0] - coarse[0]), abs(fine[1] - coarse[1])
    assert v.p_tilt_beyond_spec == pytest.approx(fine[0], abs=4 * v.p_tilt_beyond_spec_se + grid_p)
    assert v.diagnostics.log_evidence == pytest.approx(
        fine[1], abs=4 * v.diagnostics.log_evidence_se + grid_z
    )
    if shape == "log-uniform":
        assert v.p_tilt_beyond_spec > 0.999
    else:
        # Three angles' Occam factor: the posterior odds fall by orders of magnitude.
        assert v.p_tilt_beyond_spec < 0.99
    assert v.verdict == "accept"  # the unit passes either way: a warning, not a failure
    assert v.p_tilt_beyond_spec <= 0.5 or "re-level" in v.recommendation


def test_multimodal_tilt_and_change_finds_every_explanation():
    """A table tilted by γ = −28″ and E_yx changed (validation fleet, body): the posterior has
    a mode per explanation; P(beyond) must come from all of them (it was 2e-6 when the chain
    found one). Which misalignment changed the data cannot say: γ = −28″ with E_yx changed
    and γ = −61″ with E_xy changed fit equally well (γ rotates E_xy and E_yx together), the
    log-uniform prior prefers the smaller tilt by ln(61/28) — so both are named, E_yx the more
    probable, and one of them changed. A third explanation, a level table with both changed
    (a rotation of the unit, which in the body convention is the same data as γ), costs a
    second change under the scale-free change prior: P(beyond) 0.86 here, 0.75-0.92 under
    the halved and doubled prior odds — undecided at the 0.95 threshold, as it should be
    when only the priors separate the explanations."""
    p = inference_problem(mcal.load_config(VALIDATION_BODY))
    c = p.unit.reference.copy()
    c[COEFFICIENTS.index("E_yx")] += 1.6e-4
    m, _ = simulate_measurement(p, c, [-1.6, -1.0, -28.3], np.random.default_rng(11))
    v = one(p, m)
    assert 0.5 < v.p_tilt_beyond_spec < 0.95 and v.tilt["gamma_arcsec"].identified
    assert v.verdict == "inconclusive"
    assert v.p_changed["E_yx"] > v.p_changed["E_xy"] > 0.2
    assert v.p_changed["E_yx"] + v.p_changed["E_xy"] > 0.95
    assert {s.verdict for s in v.prior_sensitivity} == {"inconclusive"}


# --- the decision rule -----------------------------------------------------------------------


L19 = math.log(19.0)  # the threshold's odds 0.95 / 0.05 in the likelihood

CASES = [
    # (measured fails, P(beyond), P(any out), converged, misfit, informative, log LR beyond)
    # A passing unit is accepted only with the confidence a reject needs, and never from a
    # sampler that did not converge.
    ((False, 0.99, 0.05, True, False, True, 0.0), "accept"),
    ((False, 0.99, 0.0501, True, False, True, 0.0), "inconclusive"),
    ((False, 0.0, 0.25, True, False, True, 0.0), "inconclusive"),
    ((False, 0.5, 0.01, False, False, False, 0.0), "inconclusive"),
    ((False, 0.0, 0.0, True, True, True, 0.0), "inconclusive"),
    ((True, 0.95, 0.05, True, False, True, 10.0), "suspect-turntable"),
    ((True, 0.9499, 0.05, True, False, True, 10.0), "inconclusive"),
    ((True, 0.95, 0.0501, True, False, True, 10.0), "inconclusive"),
    ((True, 0.05, 0.95, True, False, True, -10.0), "reject-unit"),
    ((True, 0.0501, 0.95, True, False, True, -10.0), "inconclusive"),
    ((True, 0.95, 0.95, True, False, True, 10.0), "turntable-and-unit"),
    ((True, 0.01, 0.01, True, False, True, -10.0), "inconclusive"),
    ((True, 0.99, 0.01, False, False, True, 10.0), "inconclusive"),
    ((True, 0.99, 0.01, True, True, True, 10.0), "inconclusive"),
    # No tilt information: a unit out of tolerance in every explanation is still rejected
    # (qualified table-not-observable); otherwise inconclusive.
    ((True, 0.01, 0.99, True, False, False, -10.0), "reject-unit"),
    ((True, 0.5, 0.5, True, False, False, 0.0), "inconclusive"),
    # The table's answer needs the data's support: a likelihood ratio of 19:1 in its favour.
    ((True, 0.99, 0.01, True, False, True, L19), "suspect-turntable"),
    ((True, 0.99, 0.01, True, False, True, L19 - 1e-9), "inconclusive"),
    ((True, 0.01, 0.99, True, False, True, -L19), "reject-unit"),
    ((True, 0.01, 0.99, True, False, True, -L19 + 1e-9), "reject-unit"),  # qualified
    ((True, 0.01, 0.99, True, False, True, 5.0), "reject-unit"),  # qualified: data say beyond
    ((True, 0.01, 0.01, True, False, True, 0.0), "inconclusive"),
]


@pytest.mark.parametrize(("x", "verdict"), CASES)
def test_decision_rule_table(x, verdict):
    d = decide(DecisionInput(*x), 0.95)
    assert d.verdict == verdict
    assert bool(d.reasons) == (verdict == "inconclusive")
    lr, b = x[6], x[1]
    prior_only = (b >= 0.95 and lr < L19) or (b <= 0.05 and lr > -L19)
    if x[0] and x[3] and not x[4] and not x[5] and verdict == "reject-unit":
        assert d.qualifiers == ("table-not-observable",)
    elif x[0] and x[3] and not x[4] and x[5] and prior_only:
        if verdict == "inconclusive":
            assert d.reasons == ("prior-decided",)
        else:  # the unit is rejected, the table's state not claimed
            assert d.qualifiers == ("table-prior-decided",)
    else:
        assert d.qualifiers == ()


def test_decision_rule_text_is_generated_from_the_rule_table():
    text = decision_rule(0.95, 10.0)
    for rule in RULES:
        assert rule.verdict in text and rule.meaning in text
    assert "±10″" in text and "95 %" in text and "5 %" in text
    with pytest.raises(ValueError):
        decide(DecisionInput(True, 0.5, 0.5), 0.4)


# --- verdicts ----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def worked():
    return infer(mcal.load_config(CONFIG), str(MEASURED))


def test_worked_example_verdicts(worked):
    """The seed paper's unit: SN-A healthy on a level table; SN-B at 4500″ fails |E| ≤ 0.02
    and is the turntable's; SN-C with E_xy genuinely changed is the unit's."""
    u = worked.file.units
    assert u["SN-A"].verdict == "accept"
    b = u["SN-B"]
    assert b.verdict == "suspect-turntable" and set(b.failed) == {"E_xy", "E_yz"}
    assert b.p_tilt_beyond_spec > 0.999 and b.p_within_tolerance["all"] > 0.95
    for a in ("alpha", "beta", "gamma"):
        t = b.tilt[f"{a}_arcsec"]
        assert t.lo <= 4500 <= t.hi and t.hi - t.lo < 20 and t.identified
    # With the tilt removed E_xy is back at its reference, within 2 reference_sigma.
    assert b.coefficients["E_xy"].corrected.median == pytest.approx(0.0032922, abs=2e-5)
    assert b.changed == [] and "Re-level the turntable" in b.recommendation
    c = u["SN-C"]
    assert c.verdict == "reject-unit" and c.failed == ["E_xy"] and c.changed == ["E_xy"]
    assert c.p_tilt_beyond_spec < 0.05 and c.p_out_of_tolerance["any"] > 0.95
    # One misalignment changed is not a rotation (which moves two): a tilt alone does not fit,
    # so the data alone decide the cause, in the body convention too.
    assert c.cause_identifiable and not c.data_alone.undecided
    assert "E_xy" in c.data_alone.change_only and c.data_alone.log_likelihood_ratio < -10
    assert b.cause_identifiable and b.data_alone.log_likelihood_ratio > 10


def test_a_rotation_of_the_unit_is_decided_by_no_prior():
    """Body convention, level table, the unit rotated on its mounting by 25″ about z (2.5×
    spec): E_xy and E_yx move together, which is exactly a γ tilt. A tilt alone and a level
    table with E_xy, E_yx changed fit equally well by the data alone, so the unit is
    inconclusive (prior-decided) under every prior variant, the cause is not identifiable, and
    the report never calls it robust; the advice is the one that decides it. At 4000″ the
    tilt also moves k1_x and k1_y by θ²/2 (4e-4 relative), which no two changes explain: then
    the data decide, and it is the turntable."""
    p = inference_problem(mcal.load_config(VALIDATION_BODY))
    units = [
        UnitData(f"gamma-{g:g}", simulate_measurement(p, p.unit.reference, [0, 0, g], rng)[0])
        for g, rng in ((25.0, np.random.default_rng(4)), (4000.0, np.random.default_rng(5)))
    ]
    small, large = (with_words(r.verdict) for r in attribute(p, units))
    assert small.measured_fails and small.verdict == "inconclusive"
    assert small.reasons == ["prior-decided"] and small.data_alone.undecided
    assert set(small.data_alone.change_only) == {"E_xy", "E_yx"}
    assert {s.verdict for s in small.prior_sensitivity} == {"inconclusive"}
    assert not small.cause_identifiable and "rotation" in small.cause_identifiable_reason
    assert "re-level" in small.recommendation.lower() and "still fails" in small.recommendation
    html = render_acceptance(attribute(p, units[:1])[0])
    assert "not applicable — the data alone cannot tell" in html
    assert large.verdict == "suspect-turntable" and not large.data_alone.undecided
    assert large.data_alone.log_likelihood_ratio > np.log(19)


def test_issue_case_small_drift_on_a_level_table_is_not_blamed_on_the_table():
    """The issue's case: E_yz drifted from 0.01995 to 0.02001 on a level table. The old model
    said suspect-turntable with P = 1.000. With the unit's repeatability of 1e-5 a within-spec
    tilt explains half of the 6e-5 drift, so the honest answer is that the table is within
    spec and the unit is undecided; with a repeatability of 2e-6 the change is clear."""
    cfg = config()
    cfg["unit"]["E"]["yz"] = 0.01995
    p = inference_problem(mcal.load_config(cfg))
    true = p.unit.reference.copy()
    true[COEFFICIENTS.index("E_yz")] = 0.02001
    m, _ = simulate_measurement(p, true, [0, 0, 0], np.random.default_rng(3))
    v = one(p, m)
    assert v.verdict != "suspect-turntable" and v.p_tilt_beyond_spec < 0.05
    assert v.verdict == "inconclusive"
    cfg["inference"]["reference_sigma"] = {"k0": 1e-5, "k1": 1e-5, "E": 2e-6}
    p = inference_problem(mcal.load_config(cfg))
    v = one(p, m)
    # The unit is rejected; that the table is level only the prior says (a tilt α with E_zy
    # changed fits as well: the body convention's rotation symmetry), and the verdict says so.
    assert v.verdict == "reject-unit" and v.changed == ["E_yz"]
    assert v.qualifiers == ["table-prior-decided"] and "cannot tell" in v.recommendation
    assert (
        v.p_changed["E_yz"] > 0.95 and max(x for n, x in v.p_changed.items() if n != "E_yz") < 0.5
    )


def test_a_gross_change_is_a_change_not_a_misfit():
    """E_xy measured at 0.5 against a reference of 0.0033 and a tolerance of ±0.02: a change
    of 25 tolerances. Under the scale-free change prior that is the clearest reject there is
    (under a normal slab of σ = tolerance it was a 25-σ event, and the fit check called it a
    misfit): reject-unit, P(E_xy changed) ≥ 0.99, the fit check passes."""
    p = inference_problem(mcal.load_config(CONFIG))
    c = p.unit.reference.copy()
    c[COEFFICIENTS.index("E_xy")] = 0.5
    m, _ = simulate_measurement(p, c, [0, 0, 0], np.random.default_rng(5))
    v = one(p, m)
    assert not v.fit.misfit and v.fit.p_value > 1e-3
    assert v.verdict == "reject-unit" and v.p_changed["E_xy"] >= 0.99


@pytest.mark.parametrize("config", [VALIDATION_BODY, VALIDATION_LEVEL], ids=["body", "level"])
def test_gross_changes_are_changes_at_every_size(config):
    """A coefficient changed by 3, 10, 30 and 100× its tolerance half-width (bias, scale
    factor, misalignment in turn), on a level table and on one tilted by 2.5× spec in α:
    reject-unit on the level table, turntable-and-unit on the tilted one, P(changed) ≥ 0.99
    for that coefficient, and the fit check passes (a change is never a misfit)."""
    p = inference_problem(mcal.load_config(config))
    rng = np.random.default_rng(21)
    half = (p.upper - p.lower) / 2
    cases, units = [], []
    sizes = zip((3, 10, 30, 100), ("k0_y", "k1_x", "E_zx", "E_xy"), strict=True)
    for k, (size, name) in enumerate(sizes):
        for tilt in (0.0, 25.0):
            j = COEFFICIENTS.index(name)
            c = p.unit.reference + p.unit.reference_sigma * rng.standard_normal(12)
            c[j] = p.unit.reference[j] + (-1) ** k * size * half[j]
            m, _ = simulate_measurement(p, c, [tilt, 0.0, 0.0], rng)
            units.append(UnitData(f"{name}-{size}-{tilt:g}", m, None))
            cases.append((name, tilt))
    for (name, tilt), r in zip(cases, attribute(p, units), strict=True):
        v = r.verdict
        want = "turntable-and-unit" if tilt else "reject-unit"
        assert v.verdict == want, (v.serial, v.verdict, v.reasons)
        assert v.p_changed[name] >= 0.99 and not v.fit.misfit, v.serial


def test_measurement_far_from_every_explanation_is_a_misfit_not_a_verdict():
    """Raw outputs with one position's y output off by 1000 noise σ (a mis-read or exchanged
    channel): no tilt and no change of the twelve coefficients explains one position alone,
    so the fit check says so instead of a verdict, naming that position first."""
    p = inference_problem(mcal.load_config(CONFIG))
    c = p.unit.reference.copy()
    _, raw = simulate_measurement(p, c, [0, 0, 0], np.random.default_rng(5), raw=True)
    raw = raw.copy()
    raw[4, 1] += 1000 * p.noise.white
    m = coefficients_from_raw(p, raw)
    v = one(p, m, raw)
    assert v.fit.misfit and v.fit.p_value < 1e-3
    assert v.fit.worst[0].startswith("position 5 ") and v.fit.worst[0].endswith("out_y")
    assert v.verdict == "inconclusive" and v.reasons == ["misfit"]
    assert any("fits no explanation" in w for w in v.warnings)
    # A rejected model prints no probabilities: null in verdict.json, absent from the PDF.
    assert v.withheld == WITHHELD and v.p_tilt_beyond_spec is None and v.p_changed is None
    assert v.p_out_of_tolerance is None and v.verdict_robust is None and v.changed == []
    assert all(c.p_changed is None for c in v.coefficients.values())
    record = json.loads(v.to_json())
    assert record["p_tilt_beyond_spec"] is None and record["withheld"] == WITHHELD
    assert "position 5" in v.recommendation and "%" not in v.recommendation
    html = render_acceptance(attribute(p, [UnitData("x", m, raw)])[0])
    assert "withheld" in html and "robust" not in html and "P(beyond spec)" not in html
    assert "position 5" in html


def test_accept_needs_the_confidence_a_reject_needs():
    """Level convention, twelve-90: α = −25″ (2.5× spec) shifts every misalignment estimate
    by −0.76 of its tolerance half-width (closed form of the scheme, printed by the physics
    tests), so E_xz truly 0.2 half-widths above its upper limit is measured 0.56 inside it:
    every measured coefficient passes, and accept would be a hidden failure. The verdict is
    inconclusive, with the words "a tilt may hide a change: P(out) = …"."""
    p = inference_problem(mcal.load_config(VALIDATION_LEVEL))
    c = p.unit.reference.copy()
    j = COEFFICIENTS.index("E_xz")
    c[j] = p.upper[j] + 0.2 * (p.upper[j] - p.lower[j]) / 2
    m, _ = simulate_measurement(p, c, [-25.0, 0.0, 0.0], np.random.default_rng(3))
    v = one(p, m)
    assert not v.measured_fails
    assert v.p_out_of_tolerance["any"] > 0.05
    assert v.verdict == "inconclusive" and v.reasons == ["hidden-failure"]
    assert re.search(r"a tilt may hide a change: P\(out\) (= \d|[<>] )", v.recommendation)


def test_reference_sigma_scales_with_k1():
    """A healthy unit with k1 = 1000 output/g and a 10 ppm deviation is not 'changed': the
    default reference_sigma for k1 is 1e-5·|k1| (it was 1e-5 absolute, 1000 σ away)."""
    cfg = config()
    cfg["unit"]["k1"] = [1000.0] * 3
    cfg["inference"].pop("reference_sigma")
    p = inference_problem(mcal.load_config(cfg))
    np.testing.assert_allclose(p.unit.reference_sigma[3:6], 1e-2)
    true = p.unit.reference.copy()
    true[3:6] *= 1 + 1e-5
    m, _ = simulate_measurement(p, true, [2.0, -1.0, 3.0], np.random.default_rng(2))
    v = one(p, m)
    assert v.verdict == "accept" and max(v.p_changed.values()) < 0.5
    assert not v.fit.misfit


def test_level_convention_180_pairs_carry_no_tilt_information():
    """DESIGN §2.8: with 180° pairs in the level convention the coefficients carry no tilt
    information: the angles are unidentified and no probability of the table's state is
    given (P(beyond) would restate the prior). E_xy out by 0.005 — a quarter of its
    half-width — cannot be caused by a tilt either (its first-order effect cancels), so the
    unit is rejected with the qualifier table-not-observable, and the advice names the schemes
    that would observe the table; the raw outputs of the same heading-diverse scheme identify
    the tilt and decide both questions."""
    cfg = config()
    cfg["tilt"]["convention"] = "level"
    cfg["scheme"] = "twelve-180"
    cfg["noise"]["white"] = 1e-5
    p = inference_problem(mcal.load_config(cfg))
    c = p.unit.reference.copy()
    c[COEFFICIENTS.index("E_xy")] = 0.0253
    m, raw = simulate_measurement(p, c, [300.0, -200.0, 0.0], np.random.default_rng(8), raw=True)
    v = one(p, m)
    assert not v.identifiable["alpha"] and not v.identifiable["beta"]
    assert v.verdict == "reject-unit" and v.qualifiers == ["table-not-observable"]
    assert v.p_tilt_beyond_spec is None and v.beyond_spec_angles == []
    assert not v.cause_identifiable
    assert "twelve-90" in v.recommendation and "within its" not in v.recommendation
    assert "re-level" not in v.recommendation.lower()
    assert any("restates the prior" in w or "coarser than" in w for w in v.warnings)
    assert not v.tilt["gamma_arcsec"].sampled
    vr = one(p, m, raw)
    assert vr.identifiable["alpha"] and vr.identifiable["beta"] and vr.cause_identifiable
    t = vr.tilt
    assert t["alpha_arcsec"].lo <= 300 <= t["alpha_arcsec"].hi
    assert t["beta_arcsec"].lo <= -200 <= t["beta_arcsec"].hi
    assert vr.verdict == "turntable-and-unit" and vr.changed == ["E_xy"]


def test_no_statement_about_an_angle_the_data_do_not_identify():
    """Level convention, twelve-90 coefficients: α is identified, β is not (its first-order
    effect cancels). β truly at 3× spec and E_xz changed by 3 half-widths: reject-unit,
    P(beyond) about α alone, and the words say so — "within … spec in alpha", β named as not
    told by these data, with the schemes that would tell it."""
    p = inference_problem(mcal.load_config(VALIDATION_LEVEL))
    c = p.unit.reference.copy()
    j = COEFFICIENTS.index("E_xz")
    c[j] += 3 * (p.upper[j] - p.lower[j]) / 2
    m, _ = simulate_measurement(p, c, [0.0, 30.0, 0.0], np.random.default_rng(9))
    v = one(p, m)
    assert v.identifiable["alpha"] and not v.identifiable["beta"]
    assert v.beyond_spec_angles == ["alpha"] and v.verdict == "reject-unit"
    assert "levelling spec in alpha" in v.recommendation
    assert "beta cannot be told from these data" in v.recommendation
    assert "twelve-90, twentyfour" in v.recommendation


def test_shared_tilt_uses_all_units(problem):
    """Three units on one table tilted by 4500″: two healthy, one with E_zx changed."""
    rng = np.random.default_rng(12)
    units = []
    for k, change in enumerate([0.0, 0.0, 0.03]):
        c = problem.unit.reference.copy()
        c[COEFFICIENTS.index("E_zx")] += change
        units.append(UnitData(f"T{k}", simulate_measurement(problem, c, [4500.0] * 3, rng)[0]))
    v = [r.verdict for r in attribute(replace(problem, shared_tilt=True), units)]
    assert [x.verdict for x in v] == [
        "suspect-turntable",
        "suspect-turntable",
        "turntable-and-unit",
    ]
    assert all(x.shared_tilt and x.units_sharing == 3 for x in v)
    assert v[2].changed == ["E_zx"]
    t = v[0].tilt["alpha_arcsec"]
    assert t.lo <= 4500 <= t.hi


def test_closed_form_and_full_dimensional_paths_agree():
    """With normal spikes and the default log-uniform slab, sampling the 12 coefficient offsets
    with the tilt under the slab's exact density must give the closed form's posterior (which
    averages the slab over each changed coefficient's flat-prior posterior): tilt medians
    within 5 posterior s.e. (sd/√ESS of the draws, ESS ≥ 1000 each), P(beyond) and
    P(changed) within 0.05 (importance s.e. ≤ 0.01 on the 15-dimensional path, whose se
    understates its error), the same verdict."""
    p = inference_problem(mcal.load_config(VALIDATION_BODY))
    c = p.unit.reference.copy()
    c[COEFFICIENTS.index("E_xz")] += 1.4e-4
    m, _ = simulate_measurement(p, c, [14.0, 0.0, -3.0], np.random.default_rng(4))
    closed = one(p, m)
    full = one(replace(p, method="full").with_sampler(max_steps=40000), m)
    assert closed.verdict == full.verdict == "turntable-and-unit"
    for a in ("alpha", "beta", "gamma"):
        x, y = closed.tilt[f"{a}_arcsec"], full.tilt[f"{a}_arcsec"]
        se = np.hypot(x.sd, y.sd) / np.sqrt(1000)
        assert abs(x.median - y.median) < 5 * se + 1e-9, a
    assert full.p_tilt_beyond_spec == pytest.approx(closed.p_tilt_beyond_spec, abs=0.05)
    for n in COEFFICIENTS:
        assert full.p_changed[n] == pytest.approx(closed.p_changed[n], abs=0.05), n


def test_uniform_coefficient_priors_use_the_full_path():
    p = inference_problem(mcal.load_config(config(spread_shape="uniform")))
    assert p.method == "full" and p.shape == "uniform"
    with pytest.raises(mcal.ConfigError, match="needs Gaussian coefficient priors"):
        inference_problem(mcal.load_config(config(spread_shape="uniform", method="closed-form")))


def test_sampler_never_crashes_on_an_autocorrelation_error(monkeypatch, problem):
    def broken(*a, **k):
        raise RuntimeError("boom")

    monkeypatch.setattr(sampling.emcee.autocorr, "integrated_time", broken)
    m, _ = simulate_measurement(
        problem, problem.unit.reference, [4500.0] * 3, np.random.default_rng(1)
    )
    v = one(problem.with_sampler(steps=300, max_steps=400, workers=1, sampler="emcee"), m)
    assert v.verdict == "inconclusive" and "not-converged" in v.reasons
    assert not v.diagnostics.converged
    assert any("autocorrelation estimate failed" in n for n in v.diagnostics.notes)


def test_a_long_chain_is_checked_after_stretches_of_a_tenth_of_its_length(monkeypatch):
    """Each autocorrelation estimate costs in proportion to the chain's length, so a check
    every 50 steps costs in proportion to its square. A chain that never converges (τ held at
    the chain's own length) from 200 to 5000 steps: checked every 50 steps up to 500, then
    after stretches of a tenth of the chain — 32 estimates where a fixed 50-step cadence took
    97 — and it still ends at exactly max_steps, unconverged."""
    stretches = []
    run = sampling.emcee.EnsembleSampler.run_mcmc

    def recorded(self, state, nsteps, **kwargs):
        stretches.append(nsteps)
        return run(self, state, nsteps, **kwargs)

    def never_settles(chain, **kwargs):
        return np.full(chain.shape[-1], float(len(chain)))

    monkeypatch.setattr(sampling.emcee.EnsembleSampler, "run_mcmc", recorded)
    monkeypatch.setattr(sampling.emcee.autocorr, "integrated_time", never_settles)
    chain = sampling.sample(
        lambda x: -0.5 * (x**2).sum(axis=1),
        np.zeros(2),
        np.ones(2),
        walkers=8,
        steps=200,
        max_steps=5000,
        seed=np.random.SeedSequence(1),
    )
    assert not chain.converged and chain.steps == 5000 == sum(stretches)
    done = np.cumsum([0, *stretches])[:-1]  # the chain's length before each stretch
    assert stretches[0] == 200 and stretches[1:7] == [50] * 6  # to 500: every 50 steps
    tenth = (sampling.CHECK_FRACTION * done[7:-1]).astype(int)
    assert stretches[7:-1] == tenth.tolist()
    assert 0 < stretches[-1] <= sampling.CHECK_FRACTION * done[-1] + 1  # capped at max_steps
    assert len(stretches) == 32


def test_adaptive_importance_sampling_stands_alone_or_hands_over_to_the_chain(monkeypatch, problem):
    """The default sampler: the worked example's tilted unit needs no chain (sampler
    'importance', steps 0, both stages' ESS ≥ 1000 in the note, the pilot's P(beyond) as
    the cross-check); with the pilot's ESS floor out of reach the same unit is fitted by
    emcee instead, and the two samplers' probabilities agree within four importance standard
    errors √(p(1 − p)/ESS). The pilot's P(beyond) agrees with the final one within 0.02 — the
    slack of the check that accepts the fit (4σ + PILOT_SLACK, σ ≈ 0 at P ≈ 1 here). A check
    that cannot be passed (a negative slack) hands the unit to emcee the same way."""
    from mcal.analysis.attribution import posterior
    from mcal.analysis.attribution.posterior import PILOT_SLACK

    m, _ = simulate_measurement(
        problem, problem.unit.reference, [4500.0] * 3, np.random.default_rng(1)
    )
    fast = problem.with_sampler(workers=1)
    a = one(fast, m)
    d = a.diagnostics
    assert d.sampler == "importance" and d.steps == 0 and d.converged
    assert any("adaptive importance sampling" in n for n in d.notes)
    assert d.p_tilt_beyond_spec_chain == pytest.approx(a.p_tilt_beyond_spec, abs=PILOT_SLACK)
    with monkeypatch.context() as mp:
        mp.setattr(posterior, "PILOT_SLACK", -1.0)
        assert one(fast, m).diagnostics.sampler == "emcee"
    monkeypatch.setattr(posterior.sampling, "MIN_PILOT_ESS", 1e12)
    b = one(fast, m)
    assert b.diagnostics.sampler == "emcee" and b.diagnostics.steps >= 300
    assert (a.verdict, a.reasons) == (b.verdict, b.reasons)
    ess = min(d.importance_ess, b.diagnostics.importance_ess)
    pairs = [(a.p_tilt_beyond_spec, b.p_tilt_beyond_spec)]
    pairs += [(a.p_changed[n], b.p_changed[n]) for n in COEFFICIENTS]
    for p, q in pairs:
        assert abs(p - q) <= 4 * math.sqrt(max(p * (1 - p), 1e-6) / ess), (p, q)


def test_inference_sampler_is_configurable_and_checked():
    """inference.sampler: 'importance' (default) or 'emcee'; anything else one line."""
    assert inference_problem(mcal.load_config(config())).sampler.sampler == "importance"
    p = inference_problem(mcal.load_config(config(sampler="emcee")))
    assert p.sampler.sampler == "emcee"
    with pytest.raises(mcal.ConfigError, match="inference.sampler"):
        mcal.load_config(config(sampler="gibbs"))


def test_prior_sensitivity_is_exact_in_odds_and_flags_a_flip():
    """Every verdict is recomputed under p_change and prior_beyond_spec halved and doubled
    (odds), from the same draws. Halving/doubling the prior odds of 'beyond spec' halves/doubles
    its posterior odds exactly (the likelihood is unchanged; 1e-9). A unit whose tilt sits
    just beyond the spec (level convention, twelve-90 raw outputs, which identify α and β:
    α = 10.5″ on a 10″ spec shifts every misalignment by 0.32 of its half-width and pushes
    E_yz, 6.5e-5 of 8e-5, over its limit; no two changes explain six shifted misalignments,
    so the data decide the cause) has P(beyond) between 0.905 and 0.974, so one of the odds
    changes moves it across 0.95: the verdict flips, and the record and the warnings say so."""
    cfg = yaml.safe_load(VALIDATION_LEVEL.read_text())
    cfg["unit"]["E"]["yz"] = 6.5e-5
    p = inference_problem(mcal.load_config(cfg))
    rng = np.random.default_rng(1)
    m, raw = simulate_measurement(p, p.unit.reference, [10.5, 0, 0], rng, raw=True)
    v = one(p, m, raw)
    labels = [s.label for s in v.prior_sensitivity]
    assert labels == [
        "p_change halved",
        "p_change doubled",
        "prior_beyond_spec halved",
        "prior_beyond_spec doubled",
    ]
    assert v.beyond_spec_angles == ["alpha", "beta"] and v.measured_fails
    assert not v.data_alone.undecided

    def odds(x):
        return x / (1 - x)

    half, double = v.prior_sensitivity[2], v.prior_sensitivity[3]
    assert odds(half.p_tilt_beyond_spec) == pytest.approx(
        0.5 * odds(v.p_tilt_beyond_spec), rel=1e-9
    )
    assert odds(double.p_tilt_beyond_spec) == pytest.approx(
        2 * odds(v.p_tilt_beyond_spec), rel=1e-9
    )
    assert 0.905 < v.p_tilt_beyond_spec < 0.974  # the precondition of the flip
    for s in v.prior_sensitivity:
        assert s.verdict_changed == (s.verdict != v.verdict)
    assert not v.verdict_robust
    assert any("depends on the priors" in w for w in v.warnings)


# --- reproducibility and structure --------------------------------------------------------------


def test_results_do_not_depend_on_workers_or_on_the_other_units(problem):
    """Unit k's stream is stream(seed, ATTRIBUTION, k): 1 and 2 workers give the same
    verdicts bit for bit, and unit 0's numbers are the same alone or with others."""
    rng = np.random.default_rng(5)
    units = [
        UnitData(f"W-{k}", simulate_measurement(problem, problem.unit.reference, t, rng)[0])
        for k, t in enumerate([[4500.0] * 3, [2.0, -3.0, 1.0]])
    ]
    fast = problem.with_sampler(steps=300, max_steps=300, importance_samples=8000)
    serial = attribute(fast.with_sampler(workers=1), units)
    forked = attribute(fast.with_sampler(workers=2), units)
    for a, b in zip(serial, forked, strict=True):
        assert a.verdict.to_json() == b.verdict.to_json()
        pd.testing.assert_frame_equal(a.posterior, b.posterior)
    alone = attribute(fast.with_sampler(workers=1), units[:1])[0]
    assert alone.verdict.to_json() == serial[0].verdict.to_json()


@pytest.mark.skipif(not kernel_installed(), reason="numba is not installed")
def test_the_compiled_kernel_gives_numpys_verdicts(problem):
    """The same units attributed with compute.kernel numba and numpy: the same verdicts,
    reasons and qualifiers, the probabilities within four importance-sampling standard errors
    (√(p(1 − p)/ESS), the diagnostic's ESS). Not to the bit: the kernels' terms agree to
    about 1e-15 (tests/test_slab.py), but Nelder-Mead's stopping point and the chain's
    trajectory move with the last digits (measured 3.5e-6 to 2e-3 of the probability here),
    so the two kernels give two Monte Carlo estimates of the same posterior."""
    rng = np.random.default_rng(8)
    units = [
        UnitData(f"K-{k}", simulate_measurement(problem, problem.unit.reference, t, rng)[0])
        for k, t in enumerate([[4500.0] * 3, [2.0, -3.0, 1.0]])
    ]
    fast = problem.with_sampler(steps=300, max_steps=300, importance_samples=8000, workers=1)
    a = attribute(fast.with_sampler(kernel="numpy"), units)
    b = attribute(fast.with_sampler(kernel="numba"), units)
    for x, y in zip(a, b, strict=True):
        u, v = x.verdict, y.verdict
        assert (u.verdict, u.reasons, u.qualifiers) == (v.verdict, v.reasons, v.qualifiers)
        ess = min(u.diagnostics.importance_ess, v.diagnostics.importance_ess)
        pairs = [(u.p_tilt_beyond_spec, v.p_tilt_beyond_spec)]
        pairs += [(u.p_changed[n], v.p_changed[n]) for n in COEFFICIENTS]
        for p, q in pairs:
            assert abs(p - q) <= 4 * math.sqrt(max(p * (1 - p), 1e-6) / ess), (p, q)


def test_pmap_keeps_order_reports_progress_and_raises_worker_errors():
    seen = []
    assert pmap(math.sqrt, [1.0, 4.0, 9.0], 2, lambda d, n: seen.append((d, n))) == [1, 2, 3]
    assert seen == [(1, 3), (2, 3), (3, 3)]
    with pytest.raises(ValueError, match="math domain error"):
        pmap(math.sqrt, [1.0, -1.0], 2)


def test_verdict_json_round_trips_and_validates_against_its_schema(worked):
    """verdict.json is the serialisation of the typed VerdictFile: to_json/from_json give the
    same object, and the JSON validates against the model's JSON Schema."""
    text = worked.file.to_json()
    back = VerdictFile.from_json(text)
    assert back == worked.file
    u = UnitVerdict.from_json(worked.file.units["SN-B"].to_json())
    assert u == worked.file.units["SN-B"]
    schema = VerdictFile.model_json_schema()
    data = json.loads(text)
    assert set(schema["required"]) <= set(data)
    unit = data["units"]["SN-C"]
    for key in (
        "p_tilt_beyond_spec",
        "p_changed",
        "p_out_of_tolerance",
        "fit",
        "cause_identifiable",
        "prior_sensitivity",
        "verdict",
        "recommendation",
    ):
        assert key in unit
    assert "p_turntable" not in unit  # the old explanation probabilities are gone
    json.dumps(data, allow_nan=False)


def test_api_on_data_frames_gives_the_file_numbers(worked, problem):
    """mcal.attribute on a DataFrame: the same verdicts as the CSV through infer()."""
    df = pd.read_csv(MEASURED, comment="#")
    verdicts = mcal.attribute(problem, df)
    for v in verdicts:
        assert v.to_json() == worked.file.units[v.serial].to_json()
    # Arrays: a mapping serial -> coefficients, or a plain [n, 12] array (serials unit-1 …).
    sn_a = df[list(COEFFICIENTS)].to_numpy()[0]
    (v,) = mcal.attribute(problem, {"SN-A": sn_a})
    assert v.to_json() == worked.file.units["SN-A"].to_json()
    (v,) = mcal.attribute(problem, sn_a)
    assert v.serial == "unit-1" and v.verdict == "accept"
    with pytest.raises(InputError, match="11 values|\\(11,\\) values"):
        mcal.attribute(problem, {"bad": sn_a[:11]})


# --- raw outputs ---------------------------------------------------------------------------------


def _raw_csv(path, serial, raw):
    rows = ["unit,position,out_x,out_y,out_z"]
    rows += [
        f"{serial},{p + 1}," + ",".join(repr(float(x)) for x in raw[p]) for p in range(len(raw))
    ]
    path.write_text("\n".join(rows) + "\n")
    return path


def test_raw_outputs_alone_are_enough_and_must_agree_with_measured(tmp_path, problem):
    m, raw = simulate_measurement(
        problem, problem.unit.reference, [3.0, 1.0, 2.0], np.random.default_rng(9), raw=True
    )
    raw_file = _raw_csv(tmp_path / "raw.csv", "R1", raw)
    res = infer(problem, raw=str(raw_file))
    v = res.verdicts[0]
    assert v.serial == "R1" and v.data == "raw per-position outputs"
    np.testing.assert_allclose(
        [v.measured[n] for n in COEFFICIENTS], coefficients_from_raw(problem, raw), rtol=1e-12
    )
    # Both files: the measured coefficients must be the fit of the raw outputs.
    good = tmp_path / "m.csv"
    good.write_text(
        "unit," + ",".join(COEFFICIENTS) + "\nR1," + ",".join(repr(float(x)) for x in m) + "\n"
    )
    assert infer(problem, str(good), str(raw_file)).verdicts[0].serial == "R1"
    bad = m.copy()
    bad[COEFFICIENTS.index("E_xy")] += 1e-3
    bad_file = tmp_path / "bad.csv"
    bad_file.write_text(
        "unit," + ",".join(COEFFICIENTS) + "\nR1," + ",".join(repr(float(x)) for x in bad) + "\n"
    )
    with pytest.raises(InputError, match=r"unit 'R1': E_xy .*bad\.csv.*raw\.csv"):
        infer(problem, str(bad_file), str(raw_file))


def test_raw_file_errors(tmp_path, problem):
    header = "unit," + ",".join(COEFFICIENTS)
    m = tmp_path / "m.csv"
    m.write_text(header + "\nA," + ",".join(repr(float(v)) for v in problem.unit.reference))
    raw = tmp_path / "raw.csv"
    raw.write_text("unit,position,out_x,out_y,out_z\nA,1,1,2,3\n")
    with pytest.raises(InputError, match="no outputs for position"):
        infer(problem, str(m), str(raw))
    raw.write_text("unit,position,out_x,out_y,out_z\nA,13,1,2,3\n")
    with pytest.raises(InputError, match="line 2, column position: '13'; allowed 1 to 12"):
        infer(problem, str(m), str(raw))
    raw.write_text("unit,position,out_x,out_y,out_z\nB,1,1,2,3\n")
    with pytest.raises(InputError, match=r"'B' is not in .*m\.csv"):
        infer(problem, str(m), str(raw))


# --- bad input ---------------------------------------------------------------------------------


HEADER = "unit," + ",".join(COEFFICIENTS)


def _row(serial, values):
    return serial + "," + ",".join(repr(float(v)) for v in values)


BAD = [
    (
        "missing column",
        lambda v: HEADER.replace(",E_zy", "") + "\n" + _row("A", v)[: -len(repr(float(v[-1]))) - 1],
        "line 1: missing column(s) E_zy",
    ),
    ("extra column", lambda v: HEADER + ",E_xx\n" + _row("A", v) + ",0", "unknown column(s) E_xx"),
    (
        "non-numeric",
        lambda v: HEADER + "\n" + _row("A", v).replace(repr(float(v[3])), "abc", 1),
        "line 2, column k1_x: 'abc' is not a number",
    ),
    (
        "nan",
        lambda v: HEADER + "\n" + _row("A", v).replace(repr(float(v[6])), "nan", 1),
        "line 2, column E_xy: nan is not a finite number",
    ),
    (
        "duplicate",
        lambda v: HEADER + "\n" + _row("A", v) + "\n" + _row("A", v),
        "line 3, column unit: serial 'A' is repeated (first on line 2)",
    ),
    ("empty", lambda v: "", "the file is empty"),
    ("header only", lambda v: HEADER + "\n", "no data rows"),
    (
        "other form column",
        lambda v: HEADER + ",form\n" + _row("A", v) + ",output",
        "line 2, column form: 'output' but the config's unit.form is 'normalised'",
    ),
]


@pytest.mark.parametrize(("case", "text", "expected"), BAD, ids=[b[0] for b in BAD])
def test_bad_measured_file_names_file_line_and_column(tmp_path, problem, case, text, expected):
    p = tmp_path / "m.csv"
    p.write_text(text(problem.unit.reference))
    with pytest.raises(InputError) as e:
        infer(problem, str(p))
    msg = str(e.value)
    assert "\n" not in msg and str(p) in msg and expected in msg, msg


def test_measured_file_in_the_other_form_is_detected(tmp_path):
    cfg = config()
    cfg["unit"]["k1"] = [1000.0] * 3
    p = inference_problem(mcal.load_config(cfg))
    out_form = convert(p.unit.reference, "normalised", "output")
    f = tmp_path / "m.csv"
    f.write_text(HEADER + "\n" + _row("A", out_form))
    with pytest.raises(InputError, match=r"line 2, column .*looks like the output form"):
        infer(p, str(f))


@pytest.mark.parametrize(
    ("change", "expected"),
    [
        ({"p_change": 0.0}, "inference.p_change = 0.0: must be > 0"),
        ({"p_change": 1.0}, "inference.p_change = 1.0: must be < 1"),
        ({"p_change": "often"}, "inference.p_change = 'often'"),
        ({"prior_beyond_spec": 1.5}, "inference.prior_beyond_spec = 1.5: must be < 1"),
        ({"threshold": 0.4}, "inference.threshold = 0.4: must be > 0.5"),
        ({"threshold": 1.0}, "inference.threshold = 1.0: must be < 1"),
        ({"turntable_spec": 0}, "inference.turntable_spec = 0: must be > 0"),
        ({"changed_sigma": {"E": 1e-6}}, "inference.changed_sigma: E_xy = 1e-06 is not above"),
        (
            {"change_low": {"E": 1.0}, "change_range": {"E": 0.5}},
            "inference.change_low: E_xy = 1 is not below its change_range 0.5",
        ),
        ({"change_low": {"k0": -1e-3}}, "inference.change_low"),
        ({"change_range": {"k1": 0}}, "inference.change_range"),
        ({"change_prior": "cauchy"}, "inference.change_prior"),
        (
            {"tilt_prior": {"dist": "uniform", "low": -5, "high": 5}},
            "inference.tilt_prior: [-5, 5] arcsec is not wider than the levelling spec",
        ),
        ({"tilt_prior": {"dist": "normal", "sigma": 100}}, "must be a uniform distribution"),
        (
            {"prior_odds_turntable": 1.0},
            "inference.prior_odds_turntable: replaced by two prior probabilities",
        ),
        ({"beyond_spec_prior": "normal"}, "inference.beyond_spec_prior = 'normal': allowed"),
        ({"walkers": 31}, "even"),
        ({"steps": 5000, "max_steps": 1000}, "max_steps"),
        ({"bogus": 1}, "inference.bogus: unknown key"),
        ({"workers": 0}, "inference.workers = 0: allowed: 'auto' or a whole number >= 1"),
    ],
)
def test_inference_config_errors(change, expected):
    with pytest.raises(mcal.ConfigError) as e:
        mcal.load_config(config(**change))
    msg = str(e.value)
    assert "\n" not in msg and expected in msg, msg


def test_cli_infer_bad_config_exits_1_and_writes_nothing(tmp_path):
    cp = tmp_path / "c.yaml"
    cp.write_text(yaml.safe_dump(config(p_change=2.0), allow_unicode=True))
    out = tmp_path / "out"
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "mcal",
            "infer",
            str(cp),
            "--measured",
            str(MEASURED),
            "-o",
            str(out),
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 1 and len(r.stderr.strip().splitlines()) == 1
    assert "p_change" in r.stderr and "Traceback" not in r.stderr
    assert not out.exists()


def test_cli_infer_writes_verdicts_posteriors_and_pdfs(tmp_path):
    rows = MEASURED.read_text().splitlines()
    p = tmp_path / "m.csv"
    p.write_text("\n".join(r for r in rows if not r.startswith("SN-A")) + "\n")
    out = tmp_path / "out"
    assert main(["infer", str(CONFIG), "--measured", str(p), "-o", str(out)]) == 0
    names = sorted(x.name for x in out.iterdir())
    assert names == [
        "acceptance_SN-B.pdf",
        "acceptance_SN-C.pdf",
        "manifest.json",
        "posterior_SN-B.parquet",
        "posterior_SN-C.parquet",
        "verdict.json",
    ]
    v = VerdictFile.from_json((out / "verdict.json").read_text())
    assert v.units["SN-B"].verdict == "suspect-turntable"
    post = pd.read_parquet(out / "posterior_SN-B.parquet")
    assert list(post.columns) == ["alpha_arcsec", "beta_arcsec", "gamma_arcsec"]
    import pypdf

    text = "\n".join(pg.extract_text() for pg in pypdf.PdfReader(out / "acceptance_SN-C.pdf").pages)
    flat = " ".join(text.split())
    for part in (
        "REJECT UNIT",
        "FAIL ✗",
        "SN-C",
        "Is the table beyond its levelling spec",
        "Did the unit change?",
        "Fit check",
        "Prior sensitivity",
        "Decision rule",
        "p_change halved",
        "tested by",
    ):
        assert part in flat, part
    assert " ".join(decision_rule(0.95, 10.0).split())[:120] in flat


def test_ctrl_c_during_infer_exits_130_and_writes_nothing(tmp_path):
    """SIGINT to the whole process group (what a terminal sends): one line, exit 130, no
    traceback from the worker processes, no output folder."""
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "mcal",
            "infer",
            str(VALIDATION_BODY),
            "--measured",
            str(_many_units(tmp_path)),
            "-o",
            str(out),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        # a child of a non-interactive shell may inherit SIGINT ignored; a terminal's is default
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    deadline = time.time() + 120
    while not _children(proc.pid) and time.time() < deadline:  # wait for the fits' workers
        time.sleep(0.2)
    assert _children(proc.pid), "the fits never started"
    time.sleep(1.0)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and "interrupted" in lines[0], err
    assert not out.exists()


def _children(pid: int) -> list[int]:
    """Process ids whose parent is ``pid`` (Linux /proc)."""
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(d.name))
    return out


def _many_units(tmp_path) -> Path:
    p = inference_problem(mcal.load_config(VALIDATION_BODY))
    rng = np.random.default_rng(3)
    lines = [HEADER]
    for k in range(4):
        m, _ = simulate_measurement(p, p.unit.reference, [2.0, 1.0, -1.0], rng)
        lines.append(_row(f"U{k}", m))
    f = tmp_path / "many.csv"
    f.write_text("\n".join(lines) + "\n")
    return f


# --- validation (fast versions; full size behind the slow marker) -----------------------------


# The prior-predictive calibration is only meaningful at full size (200 units per convention,
# `slow`, figures in docs/validation.md): a 16-unit version's 3-s.e. band accepted a mean P(beyond)
# anywhere in 0.13-0.87 and so could not fail for the right reason; it was removed.


def test_attribution_fleet_small():
    """One unit per family of marginal cases (validation-body): no confident wrong verdict."""
    p = inference_problem(mcal.load_config(VALIDATION_BODY))
    r = fleet(p, per_family=1, seed=31)
    assert r["confident_wrong"] == 0, [x for x in r["records"] if x["wrong"]]
    fam = r["families"]
    assert fam["tilt 3x spec"]["verdicts"]["suspect-turntable"] == 1
    assert fam["change 3x margin"]["verdicts"]["reject-unit"] == 1


def test_the_misfit_and_short_chain_families_are_what_they_say():
    """The validation's two newest families, one unit each on raw outputs (validation-level):
    one output 1000 σ off is a misfit with its probabilities withheld; a unit fitted by chains
    of 200 steps runs emcee, never converges in the first try and is not confidently wrong."""
    from mcal.analysis.attribution.validation import (
        FAMILIES,
        RAW_ONLY,
        _fleet_unit,
        confidently_wrong,
    )

    assert set(RAW_ONLY) <= set(FAMILIES)
    p = inference_problem(mcal.load_config(VALIDATION_LEVEL)).with_sampler(workers=1)
    rng = np.random.default_rng(4)
    t, prob = _fleet_unit(p, "gross raw error (misfit data)", rng)
    assert t.raw_error is not None and t.raw_error[2] == 1000.0 and not t.unit_out
    _, raw = simulate_measurement(prob, t.true, t.tilt, rng, raw=True)
    raw = raw.copy()
    raw[t.raw_error[0], t.raw_error[1]] += 1000.0 * prob.noise.white
    v = one(prob, coefficients_from_raw(prob, raw), raw)
    assert v.verdict == "inconclusive" and "misfit" in v.reasons and v.withheld == WITHHELD
    t, prob = _fleet_unit(p, "short chains, tilt and change", rng)
    assert prob.sampler.sampler == "emcee" and prob.sampler.max_steps == 200
    m, raw = simulate_measurement(prob, t.true, t.tilt, rng, raw=True)
    v = one(prob, m, raw)
    assert v.diagnostics.sampler == "emcee"
    assert any("rerun with 4×" in n for n in v.diagnostics.notes)
    assert not confidently_wrong(v.verdict, t.table_beyond, t.unit_out, v.qualifiers)


@pytest.mark.slow
@pytest.mark.parametrize("convention", ["body", "level"])
def test_prior_predictive_calibration_full(convention):
    """Full size: 200 units per convention, written to reports/validation/."""
    path = VALIDATION_BODY if convention == "body" else VALIDATION_LEVEL
    p = inference_problem(mcal.load_config(path))
    s = calibration_summary(prior_predictive_study(p, 200, seed=1001, raw=convention == "level"))
    _save(f"calibration-{convention}.json", s)
    assert s["converged"] >= 0.99 * s["units"]
    assert abs(s["mean_p_beyond"] - p.tilt.prior_beyond_spec) <= 3 * s["mean_p_beyond_se"]
    assert abs(s["mean_p_changed"] - 0.1) <= 3 * s["mean_p_changed_se"]
    for table in ("reliability_beyond", "reliability_changed"):
        for row in s[table]:
            if row["n"] >= 10:
                assert abs(row["observed"] - row["mean_p"]) <= row["band_3sigma"] + 1 / row["n"]
    for j, cov in enumerate(s["coverage"]):
        n = s["identified"][j]
        assert abs(cov - p.credible) <= 3 * np.sqrt(p.credible * (1 - p.credible) / n)
    assert all(x is None or x > 1e-3 for x in s["rank_chi2_p"])


@pytest.mark.slow
@pytest.mark.parametrize("convention", ["body", "level"])
def test_attribution_fleet_full(convention):
    """Full size: 40 units per family of marginal cases, written to reports/validation/."""
    path = VALIDATION_BODY if convention == "body" else VALIDATION_LEVEL
    p = inference_problem(mcal.load_config(path))
    r = fleet(p, per_family=40, seed=2001, raw=convention == "level")
    keys = ("families", "n", "confident_wrong", "wrong_records")
    _save(f"fleet-{convention}.json", {k: r[k] for k in keys})
    assert r["confident_wrong"] <= 0.01 * r["n"]
    for family, f in r["families"].items():
        if family == "change 1x margin":
            # The true coefficient sits exactly on its limit: a calibrated P(out) reaches the
            # threshold t for about (1 − t) of such units (binomial, 3σ): no rule can do better
            # at t = 0.95 (docs/validation.md).
            n, q = f["n"], 1 - p.threshold
            assert f["confident_wrong"] <= n * q + 3 * np.sqrt(n * q * (1 - q)), family
        else:
            assert f["confident_wrong"] <= 0.01 * f["n"], family


def _save(name, data):
    folder = ROOT / "reports" / "validation"
    folder.mkdir(parents=True, exist_ok=True)
    (folder / name).write_text(json.dumps(data, indent=2) + "\n")
    print(json.dumps(data, indent=2))


def test_newton_polish_finds_a_gaussian_mode_and_admits_a_flat_one():
    """sampling.newton_max, the polish of the candidate modes: from 5 standard deviations off
    the mode of a correlated normal (ρ = 0.8, widths 1, 3, 0.2) it reaches the mode to 1e-4
    of each width (central differences are exact on a quadratic, so Newton's first step is
    the whole way up to rounding) and reports convergence; on a flat log density it reports
    none, and the caller falls back to Nelder-Mead."""
    from mcal.analysis.attribution.sampling import newton_max

    sd = np.array([1.0, 3.0, 0.2])
    corr = np.array([[1.0, 0.8, 0.0], [0.8, 1.0, 0.3], [0.0, 0.3, 1.0]])
    cov = corr * np.outer(sd, sd)
    mean = np.array([2.0, -1.0, 0.5])
    target = multivariate_normal(mean, cov)
    x, converged = newton_max(lambda x: np.atleast_1d(target.logpdf(x)), mean + 5 * sd, sd)
    assert converged
    np.testing.assert_allclose((x - mean) / sd, 0.0, atol=1e-4)
    x, converged = newton_max(lambda x: np.zeros(len(x)), mean, sd)
    assert not converged


@pytest.mark.parametrize("centre", [3.0, 9.2, 11.0, 16.0])
def test_cell_copies_where_the_mass_is_and_unbiased_where_they_are_dropped(centre):
    """The importance proposal's cell copies (sampling.cell_mixture_draws) against a closed
    form: likelihood N(x; centre, 1) under a prior with a jump at the ±10 spec (density
    0.9/20 inside, 0.1/180 beyond, out to ±100). P(|x| > 10) = Σ cells of prior × normal
    mass, exactly. The estimate from 20 000 draws agrees within 4 of its standard errors
    for a mode deep inside (7 σ from the spec: its copy across is dropped), just inside and
    just beyond (copies kept), and deep beyond (6 σ: the prior's jump, ×8 into the spec, is
    weighed in). Deep inside the proposal spends its draws on the mode (ESS/N ≥ 0.6; with a
    copy it spends a quarter of them at the spec, where the posterior has e^-25 of its mass)."""
    from scipy.stats import norm

    from mcal.analysis.attribution.sampling import (
        cell_mixture_draws,
        evidence,
        weighted_probability,
    )

    spec, top, p_out = 10.0, 100.0, 0.1
    inside, outside = (1 - p_out) / (2 * spec), p_out / (2 * (top - spec))

    def log_prior(x):
        a = np.abs(x[:, 0])
        return np.where(a <= spec, np.log(inside), np.where(a <= top, np.log(outside), -np.inf))

    def draw_prior(rng, n):
        out = rng.random(n) < p_out
        x = rng.uniform(-spec, spec, n)
        far = rng.uniform(spec, top, n) * rng.choice([-1.0, 1.0], n)
        return np.where(out, far, x)[:, None]

    mass_in = inside * (norm.cdf(spec - centre) - norm.cdf(-spec - centre))
    mass_out = outside * (
        norm.cdf(top - centre) - norm.cdf(spec - centre) + norm.cdf(-spec - centre)
        - norm.cdf(-top - centre)
    )  # fmt: skip
    exact = mass_out / (mass_in + mass_out)
    x, log_q = cell_mixture_draws(
        [(1.0, np.array([centre]), np.array([[1.0]]))],
        spec, 1, 20000, np.random.default_rng(7), prior=(draw_prior, log_prior),
        log_target=lambda x: norm.logpdf(x[:, 0], centre) + log_prior(x),
    )  # fmt: skip
    log_w = norm.logpdf(x[:, 0], centre) + log_prior(x) - log_q
    p, se = weighted_probability(log_w, np.abs(x[:, 0]) > spec)
    assert abs(p - exact) <= 4 * se + 1e-12, (p, exact, se)
    if centre == 3.0:
        assert evidence(log_w).ess / len(log_w) >= 0.6


@pytest.mark.parametrize("unit", ["arcsec", "deg", "rad"])
def test_the_tilt_prior_and_spec_defaults_are_angles_whatever_tilt_unit(unit):
    """The defaults of inference.tilt_prior (±7200″) and turntable_spec (10″) are angles: with
    tilt.unit deg they were read as ±7200° and 10° (the prior's beyond-spec part then spread
    over 20 turns of the table). Values the config gives are in tilt.unit: a spec of 0.005°
    is 18″, a prior of ±1° is ±3600″ (conversions written out here, not the code's table)."""
    per_arcsec = {"arcsec": 1.0, "deg": 1 / 3600, "rad": math.pi / 648000}[unit]
    cfg = config()
    cfg["tilt"]["unit"] = unit
    del cfg["inference"]["tilt_prior"], cfg["inference"]["turntable_spec"]
    p = inference_problem(mcal.load_config(cfg))
    assert p.spec_arcsec == pytest.approx(10.0, rel=1e-12)
    for a in p.tilt.angles:
        if a is not None:
            assert (a.low, a.high) == pytest.approx((-7200.0, 7200.0), rel=1e-12)
    prior = {"dist": "uniform", "low": -3600 * per_arcsec, "high": 3600 * per_arcsec}
    cfg = config(turntable_spec=18 * per_arcsec, tilt_prior=prior)
    cfg["tilt"]["unit"] = unit
    p = inference_problem(mcal.load_config(cfg))
    assert p.spec_arcsec == pytest.approx(18.0, rel=1e-12)
    for a in p.tilt.angles:
        if a is not None:
            assert (a.low, a.high) == pytest.approx((-3600.0, 3600.0), rel=1e-12)


def _wobbly_outputs(p, wobble_arcsec, rng):
    """Per-position outputs [P, 3] of the reference unit on a level table whose outer axis
    wobbles by N(0, wobble²) about level E and N at each position, with the configured white
    noise — written here from the definitions (docs/model.md: f_p = C_pᵀ Wᵀ e_U with
    W = Rx(w_E) Ry(w_N), scipy's active rotations; u = k0 + K f), not with mcal's turntable
    code."""
    from scipy.spatial.transform import Rotation

    c = convert(p.unit.reference, p.form, "output")
    k0, K = c[0:3], np.array([[c[3], c[6], c[7]], [c[8], c[4], c[9]], [c[10], c[11], c[5]]])
    out = []
    for C in p.scheme.C:
        wE, wN = rng.normal(0.0, wobble_arcsec * ARCSEC, 2)
        W = Rotation.from_euler("x", wE).as_matrix() @ Rotation.from_euler("y", wN).as_matrix()
        f = C.T @ W.T @ np.array([0.0, 0.0, 1.0])
        out.append(k0 + K @ f + rng.normal(0.0, p.noise.white, 3))
    return np.array(out)


@pytest.mark.parametrize("kind", ["coefficients", "raw"])
def test_a_unit_on_a_wobbly_table_is_not_called_changed_for_the_wobble(kind):
    """turntable.wobble is marginalised in attribution's likelihood (a covariance of each
    accelerometer's data, from the same draws mcal calibrate budgets): 4 unchanged units on
    a level table whose outer axis wobbles by 40″ (each misalignment moves by ~1e-4 rad, more
    than the 8e-5 tolerance) get P(changed) < 0.5 for every coefficient and no reject. The
    check can fail: at least 2 of the 4 units' measured misalignments are outside their
    tolerance, a change of 1-2 tolerances to a likelihood without the wobble (judging them so
    takes emcee minutes a unit there: the data misfit every explanation it has)."""
    from mcal.physics.coefficients import COEFFICIENTS as NAMES

    cfg = yaml.safe_load(VALIDATION_BODY.read_text())
    assert "E_xy" in NAMES
    plain = inference_problem(mcal.load_config(cfg))
    cfg["turntable"] = {"wobble": {"dist": "normal", "sigma": 40}}
    wobbly = inference_problem(mcal.load_config(cfg))
    assert len(wobbly.table) == 1 and not plain.table
    rng = np.random.default_rng(23)
    units = []
    for k in range(4):
        raw = _wobbly_outputs(plain, 40.0, rng)
        m = coefficients_from_raw(plain, raw)
        units.append(UnitData(f"w{k}", m, raw if kind == "raw" else None))
    modelled = [r.verdict for r in attribute(wobbly.with_sampler(workers=2), units)]
    for v in modelled:
        assert max(v.p_changed.values()) < 0.5, (v.serial, v.p_changed)
        assert v.verdict not in ("reject-unit", "turntable-and-unit"), v.verdict
    fails = sum(not plain.measured_passes(u.measured).all() for u in units)
    assert fails >= 2, fails


@pytest.mark.parametrize(
    "verdict", ["accept", "suspect-turntable", "reject-unit", "turntable-and-unit", "inconclusive"]
)
def test_a_bounded_probability_is_never_printed_as_equal_to_a_bound(verdict):
    """A probability printed as a bound reads 'P(beyond) < 0.1 %', never 'P(beyond) = < 0.1 %'
    (the demo's ST-03 recommendation read that way). Every verdict's words, with the tilt and
    change probabilities at 0, 1e-6, 1 - 1e-6 and 1, from the committed demo verdicts.
    """
    from mcal.analysis.attribution.wording import recommendation

    fixture = Path(__file__).with_name("fixtures") / "demo" / "verdict.json"
    units = json.loads(fixture.read_text(encoding="utf-8"))["units"]
    base = UnitVerdict.model_validate(next(iter(units.values())))
    seen_bound = False
    for p in (0.0, 1e-6, 1 - 1e-6, 1.0):
        v = base.model_copy(
            update={
                "verdict": verdict,
                "withheld": None,
                "failed": ["E_xy"],
                "changed": ["E_xy"],
                "p_tilt_beyond_spec": p,
                "p_changed": {"E_xy": p},
                "p_out_of_tolerance": {"any": p},
                "p_within_tolerance": {"all": 1 - p},
                "reasons": ["hidden-failure"] if verdict == "inconclusive" else [],
            }
        )
        text = recommendation(v)
        assert "= <" not in text and "= >" not in text, text
        seen_bound |= "< 0.1 %" in text or "> 99.9 %" in text
    assert seen_bound  # the bounds were printed, so the check above saw them
