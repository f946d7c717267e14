"""Bayesian attribution: the model against brute force, the evidence against quadrature, the
samplers against each other, the verdicts on the worked example, and bad input.

Tolerances: closed forms to 1e-9 (float64 algebra on 1e-10-scale covariances); Monte Carlo
comparisons to 4-5 standard errors; the evidence to 3 of its standard errors plus 0.02 (the
quadrature's own resolution).
"""

from __future__ import annotations

import copy
import json
import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml
from scipy.special import logsumexp
from scipy.stats import multivariate_normal

import mcal
from mcal.analysis import sampling
from mcal.analysis.attribution import (
    UnitData,
    attribute,
    attribute_unit,
    attribute_units,
    design_for,
    fit,
    observation,
)
from mcal.analysis.inference import (
    X_INDEX,
    GaussianPrior,
    TiltDesign,
    conditional,
    from_blocks,
    log_marginal,
    output_jacobian,
    to_blocks,
)
from mcal.analysis.parallel import pmap
from mcal.analysis.validation import (
    calibration,
    fleet,
    noise_free,
    rank_uniformity,
    simulate_measurement,
)
from mcal.cli import main
from mcal.errors import InputError
from mcal.io.measured import read_measured
from mcal.physics.coefficients import COEFFICIENTS, convert
from mcal.physics.model import noise_free_estimate, outputs, specific_forces
from mcal.physics.rotations import rotation_soa
from mcal.physics.schemes import build_scheme
from mcal.workflow import infer

ROOT = Path(__file__).parents[1]
CONFIG = ROOT / "configs" / "xu2019-attribution.yaml"
MEASURED = ROOT / "configs" / "xu2019-measured.csv"
ARCSEC = np.pi / 648000


@pytest.fixture(scope="module")
def campaign():
    return mcal.load_config(CONFIG)


@pytest.fixture(scope="module")
def settings(campaign):
    return campaign.inference_settings()


def level_campaign(scheme="twelve-180", **inference):
    cfg = yaml.safe_load(CONFIG.read_text())
    cfg["tilt"]["convention"] = "level"
    cfg["scheme"] = scheme
    cfg["noise"]["white"] = 1e-5
    cfg["inference"].update(inference)
    return mcal.load_config(cfg)


# --- the model -----------------------------------------------------------------------------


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
    np.testing.assert_allclose(raw, outputs(c, specific_forces(s, R, convention)), atol=1e-12)


def test_body_design_is_blockdiag_one_R():
    theta = np.array([100.0, -50.0, 20.0])
    D = TiltDesign(build_scheme("xu2019"), "body", "coefficients")(theta)[0]
    R = rotation_soa(*(theta * ARCSEC))
    np.testing.assert_allclose(D[1:, 1:], R, atol=1e-15)
    np.testing.assert_array_equal(D[0], [1, 0, 0, 0])
    np.testing.assert_array_equal(D[1:, 0], 0)


def test_log_marginal_and_conditional_equal_brute_force(campaign, settings):
    """12-dim Gaussian algebra done the long way with scipy."""
    turntable, _ = settings.hypotheses()
    prior = turntable.prior
    measured = noise_free(campaign, settings.reference, [300.0, -200.0, 100.0])
    obs = observation(UnitData("x", measured), campaign)
    theta = np.array([[290.0, -210.0, 95.0], [0.0, 0.0, 0.0]])
    D = TiltDesign(campaign.scheme, "body", "coefficients")(theta)
    got = log_marginal(D, obs, prior)
    mean, cov = conditional(D, obs, prior)
    for n in range(2):
        want = sum(
            multivariate_normal(D[n] @ prior.mean[i], D[n] @ prior.cov[i] @ D[n].T + obs.S).logpdf(
                obs.y[i]
            )
            for i in range(3)
        )
        assert got[n] == pytest.approx(want, rel=1e-9, abs=1e-6)
        for i in range(3):
            C = D[n] @ prior.cov[i] @ D[n].T + obs.S
            G = prior.cov[i] @ D[n].T @ np.linalg.inv(C)
            np.testing.assert_allclose(
                mean[n, i],
                prior.mean[i] + G @ (obs.y[i] - D[n] @ prior.mean[i]),
                rtol=1e-9,
                atol=1e-15,
            )
            np.testing.assert_allclose(
                cov[n, i], prior.cov[i] - G @ D[n] @ prior.cov[i], rtol=1e-7, atol=1e-24
            )


def test_normalised_prior_jacobian_matches_finite_differences(settings):
    c = settings.reference.copy()
    J = output_jacobian(c, "normalised")
    h = 1e-7
    for k in range(12):
        d = np.zeros(12)
        d[k] = h
        fd = convert(c + d, "normalised", "output") - convert(c - d, "normalised", "output")
        np.testing.assert_allclose(J[:, k], fd / (2 * h), atol=1e-8)
    p = GaussianPrior.from_form(c, settings.reference_sigma, "normalised")
    np.testing.assert_allclose(from_blocks(p.mean), convert(c, "normalised", "output"))


# --- evidence and samplers -----------------------------------------------------------------


def _grid_log_evidence(lp, centre, half, n=41):
    """Midpoint rule on the box centre ± half with n cells per axis."""
    widths = 2 * np.asarray(half, dtype=float) / n
    axes = [c - h + w * (np.arange(n) + 0.5) for c, h, w in zip(centre, half, widths, strict=True)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    return float(logsumexp(lp(grid)) + np.log(np.prod(widths)))


@pytest.mark.parametrize("tilt", [4500.0, 3.0])
def test_importance_sampling_evidence_matches_quadrature(campaign, settings, tilt):
    """Both explanations' log Z by importance sampling against a 41³ grid (midpoint rule on
    ±7 posterior σ for the turntable, the ±spec box for the unit explanation)."""
    rng = np.random.default_rng(3)
    measured, _ = simulate_measurement(campaign, settings.reference, [tilt] * 3, rng)
    unit = UnitData("q", measured)
    obs, design = observation(unit, campaign), design_for(unit, campaign)
    for hyp in settings.hypotheses():
        f = fit(hyp, design, obs, settings, seed=5)
        lp = hyp.log_posterior(design, obs)
        if hyp.name == "turntable":
            centre = f.chain.samples.mean(axis=0)
            half = 7 * f.chain.samples.std(axis=0)
        else:
            centre, half = np.zeros(3), np.full(3, settings.spec_arcsec)
        quad = _grid_log_evidence(lp, centre, half)
        assert f.evidence.log_z == pytest.approx(quad, abs=3 * f.evidence.se + 0.02), hyp.name


def test_closed_form_and_full_dimensional_paths_give_the_same_tilt_posterior(campaign, settings):
    """With Gaussian priors, sampling tilt and the 12 coefficients jointly must give the
    marginal tilt posterior of the closed form: means within 5 Monte Carlo standard errors
    (σ/√ESS of each chain); standard deviations within 15 % (about 7 standard errors of a
    standard deviation from ESS ≥ 1000 draws, 1/√(2 ESS) ≤ 2.2 %); evidences within 4 se +
    0.05 (the 15-dimensional importance sampler's se, from its weights, understates its
    error); corrected-coefficient medians within 3e-6 (about 7 standard errors of a median,
    1.25 σ/√ESS with σ ≤ reference_sigma = 1e-5)."""
    rng = np.random.default_rng(4)
    measured, _ = simulate_measurement(campaign, settings.reference, [4500.0] * 3, rng)
    unit = UnitData("f", measured)
    obs, design = observation(unit, campaign), design_for(unit, campaign)
    turntable, _ = settings.hypotheses()
    closed = fit(turntable, design, obs, settings, seed=1)
    full = fit(turntable, design, obs, replace(settings, method="full", max_steps=40000), seed=2)
    assert closed.chain.converged and full.chain.converged
    a, b = closed.chain.samples, full.chain.samples
    se = np.hypot(a.std(0) / np.sqrt(closed.chain.ess), b.std(0) / np.sqrt(full.chain.ess))
    assert np.all(np.abs(a.mean(0) - b.mean(0)) < 5 * se)
    np.testing.assert_allclose(b.std(0), a.std(0), rtol=0.15)
    assert full.evidence.log_z == pytest.approx(
        closed.evidence.log_z, abs=4 * np.hypot(full.evidence.se, closed.evidence.se) + 0.05
    )
    # The corrected coefficients agree as well (same posterior of c).
    np.testing.assert_allclose(
        np.median(full.coefficients, 0), np.median(closed.coefficients, 0), atol=3e-6
    )


def test_uniform_coefficient_priors_use_the_full_path(campaign):
    cfg = yaml.safe_load(CONFIG.read_text())
    cfg["inference"]["spread_shape"] = "uniform"
    s = mcal.load_config(cfg).inference_settings()
    assert s.method == "full"
    cfg["inference"]["method"] = "closed-form"
    with pytest.raises(mcal.ConfigError, match="needs Gaussian coefficient priors"):
        mcal.load_config(cfg).inference_settings()


def test_sampler_never_crashes_on_an_autocorrelation_error(monkeypatch, campaign, settings):
    def broken(*a, **k):
        raise RuntimeError("boom")

    monkeypatch.setattr(sampling.emcee.autocorr, "integrated_time", broken)
    measured = read_measured(MEASURED, "normalised")[1][1]
    v = attribute_unit(
        UnitData("SN-B", measured), campaign, replace(settings, steps=500, max_steps=1000), seed=1
    )
    assert v.record["verdict"] == "inconclusive"
    assert v.record["diagnostics"]["converged"] is False
    assert any("autocorrelation estimate failed" in w for w in v.record["warnings"])
    assert "did not converge" in v.record["recommendation"]


# --- the worked example and the verdicts -----------------------------------------------------


@pytest.fixture(scope="module")
def worked(campaign):
    return infer(campaign, str(MEASURED))


def test_worked_example_verdicts(worked):
    """The seed paper's unit: SN-A healthy on a level table; SN-B at 4500″ fails |E| ≤ 0.02
    and is attributed to the turntable; SN-C with E_xy genuinely changed to the unit."""
    u = worked.summary["units"]
    assert u["SN-A"]["verdict"] == "accept"
    assert u["SN-B"]["verdict"] == "suspect-turntable"
    assert set(u["SN-B"]["failed"]) == {"E_xy", "E_yz"}
    assert u["SN-B"]["p_turntable"] >= 0.95
    assert u["SN-C"]["verdict"] == "reject-unit"
    assert u["SN-C"]["failed"] == ["E_xy"]
    assert u["SN-C"]["p_unit"] >= 0.95
    # The tilt is found: 4500″ inside the credible interval of each angle.
    for a in ("alpha", "beta", "gamma"):
        t = u["SN-B"]["tilt"][f"{a}_arcsec"]
        assert t["lo"] <= 4500 <= t["hi"] and t["hi"] - t["lo"] < 20
        assert u["SN-B"]["identifiable"][a]
    assert u["SN-B"]["p_tilt_beyond_spec"] > 0.99
    # With the tilt removed the unit is within tolerance: E_xy back at its reference, within
    # 2 reference_sigma (1e-5, the healthy unit's prior spread around the reference).
    assert u["SN-B"]["corrected"]["E_xy"]["median"] == pytest.approx(0.0032922, abs=2e-5)
    assert u["SN-B"]["p_within_tolerance"]["all"] > 0.95
    assert "Re-level the turntable" in u["SN-B"]["recommendation"]


def test_results_do_not_depend_on_the_number_of_workers(campaign, settings):
    """Each fit has its own seed (mcal.analysis.parallel): two forked workers give exactly
    the numbers of the serial run — every field of verdict.json and the posterior table."""
    rng = np.random.default_rng(5)
    units = [
        UnitData(f"W-{k}", simulate_measurement(campaign, settings.reference, t, rng)[0])
        for k, t in enumerate([[4500.0] * 3, [2.0, -3.0, 1.0]])
    ]
    fast = replace(settings, steps=500, max_steps=500, importance_samples=2000)
    serial = attribute_units(units, campaign, replace(fast, workers=1), [3, 4])
    forked = attribute_units(units, campaign, replace(fast, workers=2), [3, 4])
    for a, b in zip(serial, forked, strict=True):
        assert json.dumps(a.record, sort_keys=True) == json.dumps(b.record, sort_keys=True)
        pd.testing.assert_frame_equal(a.posterior, b.posterior)


def test_pmap_keeps_order_reports_progress_and_raises_worker_errors():
    seen = []
    assert pmap(math.sqrt, [1.0, 4.0, 9.0], 2, lambda d, n: seen.append((d, n))) == [1, 2, 3]
    assert seen == [(1, 3), (2, 3), (3, 3)]
    with pytest.raises(ValueError, match="math domain error"):
        pmap(math.sqrt, [1.0, -1.0], 2)


def test_verdict_json_has_the_contract_fields(worked):
    for r in worked.summary["units"].values():
        for key in (
            "verdict",
            "p_turntable",
            "p_unit",
            "p_within_tolerance",
            "p_tilt_beyond_spec",
            "tilt",
            "corrected",
            "diagnostics",
            "identifiable",
        ):
            assert key in r
        assert set(r["tilt"]) == {"alpha_arcsec", "beta_arcsec", "gamma_arcsec"}
        assert set(r["tilt"]["alpha_arcsec"]) == {"median", "lo", "hi"}
        assert "all" in r["p_within_tolerance"] and "E_xy" in r["p_within_tolerance"]
        assert set(r["corrected"]) == set(COEFFICIENTS)
        d = r["diagnostics"]["turntable"]
        for key in (
            "autocorrelation_time",
            "acceptance_fraction",
            "effective_sample_size",
            "steps",
            "walkers",
            "converged",
        ):
            assert key in d
        assert r["p_turntable"] + r["p_unit"] == pytest.approx(1.0)
        json.dumps(r, allow_nan=False)


def test_level_convention_180_pairs_coefficients_carry_no_tilt_information():
    """DESIGN §2.7: with 180° pairs in the level convention the coefficients hardly depend on
    the tilt, so the posterior of α and β is the prior and the report says so; the raw
    per-position outputs of a heading-diverse scheme identify it."""
    c = level_campaign(steps=1000)
    s = c.inference_settings()
    rng = np.random.default_rng(8)
    measured, raw = simulate_measurement(c, s.reference, [300.0, -200.0, 0.0], rng, raw=True)
    v = attribute([UnitData("L1", measured)], c, s)[0]
    assert not v.record["identifiable"]["alpha"] and not v.record["identifiable"]["beta"]
    assert any(
        "coarser than the ±10″ levelling spec" in w or "hardly at all" in w
        for w in v.record["warnings"]
    )
    t = v.record["tilt"]["alpha_arcsec"]
    assert t["lo"] < 0 < 300 < t["hi"]  # a 300″ tilt cannot be told from a level table
    v_raw = attribute([UnitData("L1", measured, raw)], c, s)[0]
    assert v_raw.record["data"] == "raw per-position outputs"
    assert v_raw.record["identifiable"]["alpha"] and v_raw.record["identifiable"]["beta"]
    t = v_raw.record["tilt"]
    assert t["alpha_arcsec"]["lo"] <= 300 <= t["alpha_arcsec"]["hi"]
    assert t["beta_arcsec"]["lo"] <= -200 <= t["beta_arcsec"]["hi"]
    # γ is not sampled in the level convention, and the record says why.
    assert not v_raw.record["identifiable"]["gamma"]
    assert "azimuth" in t["gamma_arcsec"]["note"]


def test_shared_tilt_uses_all_units(campaign, settings):
    """Three units on one table tilted by 4500″: two healthy, one with E_zx changed. The shared
    tilt makes the two healthy ones turntable cases and singles out the changed one."""
    rng = np.random.default_rng(12)
    units = []
    for k, change in enumerate([0.0, 0.0, 0.03]):
        c = settings.reference.copy()
        c[COEFFICIENTS.index("E_zx")] += change
        m, _ = simulate_measurement(campaign, c, [4500.0] * 3, rng)
        units.append(UnitData(f"T{k}", m))
    shared = replace(settings, shared_tilt=True)
    v = attribute(units, campaign, shared)
    assert [x.record["verdict"] for x in v] == [
        "suspect-turntable",
        "suspect-turntable",
        "reject-unit",
    ]
    assert all(x.record["shared_tilt"] for x in v)
    t = v[0].record["tilt"]["alpha_arcsec"]
    assert t["lo"] <= 4500 <= t["hi"]


# --- validation (fast versions; full size behind the slow marker) -----------------------------


def test_posterior_calibration_small(campaign, settings):
    """Simulation-based calibration (Talts et al. 2018) on 10 units (30 angles): the 90 %
    intervals of the identifiable angles hold the truth at a rate within the binomial band
    (3σ), ranks not far from uniform (χ² p > 1e-3). The full size runs behind `slow`."""
    cal = calibration(campaign, replace(settings, steps=1000), n_units=10, seed=21)
    assert cal["converged"].all()
    ident = cal["identifiable"]
    rate = cal["inside"][ident].mean()
    n = ident.sum()
    assert abs(rate - 0.9) <= 3 * np.sqrt(0.9 * 0.1 / n)
    assert rank_uniformity(cal["ranks"][ident], cal["draws"], bins=5) > 1e-3


def test_attribution_fleet_small(campaign, settings):
    r = fleet(campaign, replace(settings, steps=1000), per_cause=2, seed=31)
    assert r["clear_correct"] == r["clear"]
    assert r["confident_wrong"] == 0


@pytest.mark.slow
def test_posterior_calibration_full(campaign, settings):
    """Full size: 240 units (720 angles), written to reports/validation/sbc.json."""
    cal = calibration(campaign, settings, n_units=240, seed=1001)
    ident = cal["identifiable"]
    rates = cal["inside"].mean(axis=0)
    n = ident.sum(axis=0)
    band = 3 * np.sqrt(0.9 * 0.1 / n)
    p_rank = [rank_uniformity(cal["ranks"][ident[:, k], k], cal["draws"]) for k in range(3)]
    out = {
        "units": 240,
        "converged": int(cal["converged"].sum()),
        "coverage_90": rates.tolist(),
        "band_3sigma": band.tolist(),
        "identifiable": n.tolist(),
        "rank_chi2_p": p_rank,
        "rank_histograms": [
            np.histogram(cal["ranks"][:, k], bins=10, range=(-0.5, 99.5))[0].tolist()
            for k in range(3)
        ],
    }
    _save("sbc.json", out)
    assert cal["converged"].all()
    assert np.all(np.abs(rates - 0.9) <= band)
    assert min(p_rank) > 1e-3


@pytest.mark.slow
def test_attribution_fleet_full(campaign, settings):
    """Full size: 100 units per cause, written to reports/validation/fleet.json."""
    r = fleet(campaign, settings, per_cause=100, seed=2001)
    out = {k: r[k] for k in ("confusion", "clear", "clear_correct", "confident_wrong", "n")}
    _save("fleet.json", out)
    assert r["clear_correct"] >= 0.95 * r["clear"]
    assert r["confident_wrong"] <= 0.01 * r["n"]


def _save(name, data):
    folder = ROOT / "reports" / "validation"
    folder.mkdir(parents=True, exist_ok=True)
    (folder / name).write_text(json.dumps(data, indent=2) + "\n")
    print(json.dumps(data, indent=2))


# --- bad input -----------------------------------------------------------------------------


def _write(tmp_path, text, name="m.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


HEADER = "unit," + ",".join(COEFFICIENTS)


def _row(serial, values):
    return serial + "," + ",".join(repr(float(v)) for v in values)


@pytest.fixture
def good_values(settings):
    return settings.reference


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
def test_bad_measured_file_names_file_line_and_column(
    tmp_path, campaign, good_values, case, text, expected
):
    p = _write(tmp_path, text(good_values))
    with pytest.raises(InputError) as e:
        infer(campaign, str(p))
    msg = str(e.value)
    assert "\n" not in msg and str(p) in msg and expected in msg, msg


def test_measured_file_in_the_other_form_is_detected(tmp_path):
    """A normalised config given output-form numbers of a k1 = 1000 unit (k0 in pulses,
    E in pulses per g) is rejected, naming the row and the worst column."""
    cfg = yaml.safe_load(CONFIG.read_text())
    cfg["unit"]["k1"] = [1000.0] * 3
    c = mcal.load_config(cfg)
    s = c.inference_settings()
    out_form = convert(s.reference, "normalised", "output")
    p = _write(tmp_path, HEADER + "\n" + _row("A", out_form))
    with pytest.raises(InputError, match=r"line 2, column .*looks like the output form"):
        infer(c, str(p))


def test_cli_infer_bad_input_exits_1_and_writes_nothing(tmp_path, good_values):
    out = tmp_path / "out"
    p = _write(tmp_path, HEADER + "\n" + _row("A", good_values) + "\n" + _row("A", good_values))
    r = subprocess.run(
        [sys.executable, "-m", "mcal", "infer", str(CONFIG), "--measured", str(p), "-o", str(out)],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 1
    assert len(r.stderr.strip().splitlines()) == 1 and "repeated" in r.stderr
    assert not out.exists()


def test_cli_infer_writes_verdicts_posteriors_and_pdfs(tmp_path):
    """End to end on two of the worked example's units (the PDF layout is tested with the
    reports)."""
    rows = MEASURED.read_text().splitlines()
    p = _write(tmp_path, "\n".join([r for r in rows if not r.startswith("SN-A")]) + "\n")
    cfg = yaml.safe_load(CONFIG.read_text())
    cfg["inference"]["steps"] = 1000
    cp = tmp_path / "c.yaml"
    cp.write_text(yaml.safe_dump(cfg, allow_unicode=True))
    out = tmp_path / "out"
    assert main(["infer", str(cp), "--measured", str(p), "-o", str(out)]) == 0
    names = sorted(x.name for x in out.iterdir())
    assert names == [
        "acceptance_SN-B.pdf",
        "acceptance_SN-C.pdf",
        "posterior_SN-B.parquet",
        "posterior_SN-C.parquet",
        "verdict.json",
    ]
    v = json.loads((out / "verdict.json").read_text())
    assert v["units"]["SN-B"]["verdict"] == "suspect-turntable"
    import pandas as pd

    post = pd.read_parquet(out / "posterior_SN-B.parquet")
    assert set(post["explanation"]) == {"turntable", "unit"}
    assert list(post.columns) == ["explanation", "alpha_arcsec", "beta_arcsec", "gamma_arcsec"]
    import pypdf

    text = "\n".join(pg.extract_text() for pg in pypdf.PdfReader(out / "acceptance_SN-C.pdf").pages)
    assert "REJECT UNIT" in text and "FAIL ✗" in text and "SN-C" in text


def test_raw_file_errors(tmp_path, campaign, good_values):
    m = _write(tmp_path, HEADER + "\n" + _row("A", good_values))
    raw = _write(tmp_path, "unit,position,out_x,out_y,out_z\nA,1,1,2,3\n", "raw.csv")
    with pytest.raises(InputError, match="no outputs for position"):
        infer(campaign, str(m), str(raw))
    raw = _write(tmp_path, "unit,position,out_x,out_y,out_z\nA,13,1,2,3\n", "raw.csv")
    with pytest.raises(InputError, match="line 2, column position: '13'; allowed 1 to 12"):
        infer(campaign, str(m), str(raw))
    raw = _write(tmp_path, "unit,position,out_x,out_y,out_z\nB,1,1,2,3\n", "raw.csv")
    with pytest.raises(InputError, match="'B' is not in the measured file"):
        infer(campaign, str(m), str(raw))


def test_inference_config_errors():
    base = yaml.safe_load(CONFIG.read_text())
    cases = [
        ({"threshold": 0.4}, "inference.threshold"),
        (
            {"tilt_prior": {"dist": "truncnormal", "sigma": 1, "low": -1, "high": 1}},
            "uniform or normal",
        ),
        ({"walkers": 31}, "even"),
        ({"reference_sigma": {"E": -1}}, "inference.reference_sigma.E"),
        ({"steps": 5000, "max_steps": 1000}, "max_steps"),
        ({"bogus": 1}, "inference.bogus"),
        ({"workers": 0}, "inference.workers = 0: allowed: 'auto' or a whole number >= 1"),
        ({"workers": "many"}, "inference.workers = 'many'"),
    ]
    for change, expected in cases:
        cfg = copy.deepcopy(base)
        cfg["inference"].update(change)
        with pytest.raises(mcal.ConfigError, match=expected.replace(".", r"\.")):
            mcal.load_config(cfg).inference_settings()
