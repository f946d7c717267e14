"""mcal calibrate: the fit, its uncertainty budget, the checks, the joint tilt, the decision,
the outputs and the certificate.

Oracles: the generating coefficients and tilt of simulated units (the physics module draws
the outputs; the estimator under test is mcal.analysis.calibration), the closed forms of the
least-squares covariance (σ²(AᵀA)⁻¹), and the `uncertainties` package for the propagation to
the normalised form. Coverage tolerances are binomial bands (stated per test).
"""

from __future__ import annotations

import io
import json
import math
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from mcal.analysis.calibration import identifiability, normal_equivalent
from mcal.cli import main
from mcal.config import load_config, resolve
from mcal.config.calibration import calibration_setup
from mcal.errors import ConfigError
from mcal.physics.coefficients import COEFFICIENTS, convert
from mcal.physics.schemes import build_scheme
from mcal.workflow import calibrate

from . import forward
from .conftest import base_config, normal_tilt

ARCSEC = math.pi / 648000.0
ROOT = Path(__file__).resolve().parents[1]


def demo_like(**over) -> dict:
    """A level-convention config in the normalised form (pulse outputs, k1 = 1000)."""
    cfg = base_config(
        unit={
            "serial": "SN",
            "form": "normalised",
            "k0": [2e-4, -1.5e-4, 1e-4],
            "k1": [1000.0, 1000.0, 1000.0],
            "E": {"xy": 2e-5, "xz": -1e-5, "yx": 1.5e-5, "yz": 5e-6, "zx": -2e-5, "zy": 1e-5},
        },
        scheme="twelve-90",
        tilt=normal_tilt("level", 5),
        noise={"white": 0.01},
        tolerances={"k0": {"abs": 5e-5}, "k1": {"rel": 5e-5}, "E": {"abs": 4e-5}},
        decision={"uncertainty_samples": 2000},
        calibration={"levelling_samples": 4000},
    )
    cfg.update(over)
    return cfg


def simulate_units(
    cfg: dict,
    n: int,
    seed: int,
    tilt_sigma: float = 5.0,
    white: float = 0.01,
    quantization: float = 0.0,
    truth_out=None,
):
    """Station outputs of n units (per-position layout) with tilt N(0, tilt_sigma²) per angle
    (γ = 0), white noise and optional rounding to ``quantization``; returns (frame, tilts).
    """
    c = load_config(cfg)
    scheme, conv = resolve.scheme(c), c.spec.tilt.convention
    nom = (
        convert(resolve.nominal(c), c.spec.unit.form, "output") if truth_out is None else truth_out
    )
    rng = np.random.default_rng(seed)
    rows, tilts = [], []
    for u in range(n):
        a, b = rng.normal(0.0, tilt_sigma, 2)
        # the independent forward model (tests/forward.py), not the estimator's own
        y = forward.outputs(nom, scheme.codes, conv, (a * ARCSEC, b * ARCSEC, 0.0))
        y = y + rng.normal(0.0, white, y.shape)
        if quantization:
            y = np.round(y / quantization) * quantization
        tilts.append((a, b))
        for p in range(scheme.n_positions):
            rows.append(
                {
                    "unit": f"U{u:03d}",
                    "position": p + 1,
                    "out_x": y[p, 0],
                    "out_y": y[p, 1],
                    "out_z": y[p, 2],
                }
            )
    return pd.DataFrame(rows), np.array(tilts)


def coverage_band(p: float, n: int, z: float = 3.5) -> tuple[float, float]:
    half = z * math.sqrt(p * (1 - p) / n)
    return p - half, p + half


# --- the fit and its closed forms --------------------------------------------------------------


def test_noise_free_level_table_returns_the_generating_coefficients():
    cfg = demo_like(
        tilt={"convention": "level", "alpha": 0, "beta": 0, "gamma": 0},
        noise={"white": 1e-3},
        calibration={"noise": "model", "tilt": "budget"},
    )
    frame, _ = simulate_units(cfg, 2, 0, tilt_sigma=0.0, white=0.0)
    r = calibrate(cfg, frame, attribution=False)
    c = load_config(cfg)
    for u in r.units:
        got = np.array([u.coefficients[n].value for n in COEFFICIENTS])
        np.testing.assert_allclose(got, resolve.nominal(c), rtol=1e-12, atol=1e-15)
        assert max(abs(x) for row in u.residuals.values for x in row) < 1e-9


def test_model_noise_term_is_the_closed_form_least_squares_covariance():
    # Output form, level table: u(k0_i) = σ √((AᵀA)⁻¹)₀₀ and u(k1_i) = σ √((AᵀA)⁻¹)₁₁, exactly.
    cfg = base_config(
        tilt={"convention": "body", "alpha": 0, "beta": 0, "gamma": 0},
        noise={"white": 1e-5},
        calibration={"noise": "model"},
    )
    frame, _ = simulate_units(cfg, 1, 1, tilt_sigma=0.0, white=1e-5)
    u = calibrate(cfg, frame, attribution=False).units[0]
    S = build_scheme("xu2019").AtA_inv
    assert u.coefficients["k0_y"].u == pytest.approx(1e-5 * math.sqrt(S[0, 0]), rel=1e-12)
    assert u.coefficients["k1_z"].u == pytest.approx(1e-5 * math.sqrt(S[3, 3]), rel=1e-12)
    assert u.coefficients["E_xy"].u == pytest.approx(1e-5 * math.sqrt(S[2, 2]), rel=1e-12)
    assert u.coefficients["k0_y"].dof_eff is None  # Type B from a model: ν = ∞
    assert u.coefficients["k0_y"].k == pytest.approx(2.0, abs=1e-9)  # p = 95.45 %, normal


def test_residual_term_and_its_degrees_of_freedom():
    cfg = base_config(
        tilt={"convention": "body", "alpha": 0, "beta": 0, "gamma": 0}, noise={"white": 1e-5}
    )
    frame, _ = simulate_units(cfg, 1, 2, tilt_sigma=0.0, white=1e-5)
    r = calibrate(cfg, frame, attribution=False)
    u = r.units[0]
    y = frame[["out_x", "out_y", "out_z"]].to_numpy()
    sch = build_scheme("xu2019")
    res = y - sch.A @ (sch.H @ y)
    s = np.sqrt((res**2).sum(axis=0) / 8)
    assert u.residuals.s["y"] == pytest.approx(s[1], rel=1e-10)
    assert u.coefficients["k0_y"].u == pytest.approx(s[1] * math.sqrt(sch.AtA_inv[0, 0]), rel=1e-9)
    assert u.coefficients["k0_y"].dof_eff == pytest.approx(8.0)
    # k = t_8 quantile for p = 2Φ(2) − 1
    from scipy import stats

    assert u.coefficients["k0_y"].k == pytest.approx(stats.t.ppf(stats.norm.cdf(2.0), 8))


def test_normalised_form_propagation_agrees_with_uncertainties_package():
    """Peer check: the first-order propagation to K0 = k0/k1 and e = E/k1 against
    `uncertainties` (correlated_values with the output-form covariance), to 1e-9 relative.
    """
    unc = pytest.importorskip("uncertainties")
    cfg = demo_like(
        calibration={"noise": "model", "tilt": "budget"},
        tilt={"convention": "level", "alpha": 0, "beta": 0, "gamma": 0},
    )
    frame, _ = simulate_units(cfg, 1, 3, tilt_sigma=0.0)
    u = calibrate(cfg, frame, attribution=False).units[0]
    line = next(b for b in u.budget if b.short == "noise: model")
    c = load_config(cfg)
    setup = calibration_setup(c)
    V4 = setup.scheme.estimate_covariance(setup.noise_white)
    est_out = convert(
        np.array([u.coefficients[n].least_squares for n in COEFFICIENTS]), "normalised", "output"
    )
    from mcal.analysis.calibration import ACC, COLUMN

    cov = np.where(ACC[:, None] == ACC[None, :], V4[COLUMN[:, None], COLUMN[None, :]], 0.0)
    x = unc.correlated_values(est_out, cov)
    for j, n in enumerate(COEFFICIENTS):
        if 3 <= j < 6:
            peer = x[j]
        else:
            peer = x[j] / x[3 + ACC[j]]
        assert line.u[n] == pytest.approx(peer.std_dev, rel=1e-9), n


# --- coverage over simulated units -----------------------------------------------------------


#: The coverage cases: (convention, scheme, tilt mode, noise term).
CASES = [
    ("level", "twelve-90", "joint", "residuals"),
    ("level", "twentyfour", "joint", "model"),
    ("level", "twelve-90", "budget", "model"),
    ("body", "xu2019", "budget", "residuals"),
    ("body", "six", "budget", "model"),
]


def coverage_run(case, n: int, seed: int, levelling: int):
    """n simulated units of a coverage case (white 0.01, quantisation 1e-3, tilt N(0, 5″) per
    angle as in the config's tilt section), calibrated: (result, inside[n, 12] — |estimate −
    truth| ≤ U —, the true tilts [n, 2]). ``coverage_run.last`` keeps the errors and the
    standard uncertainties [n, 12] of the last run.
    """
    conv, scheme, mode, noise = case
    cfg = demo_like(
        scheme=scheme,
        tilt=normal_tilt(conv, 5),
        calibration={"tilt": mode, "noise": noise, "levelling_samples": levelling},
        noise={"white": 0.01, "quantization": 1e-3},
    )
    frame, tilts = simulate_units(cfg, n, seed, tilt_sigma=5.0, white=0.01, quantization=1e-3)
    r = calibrate(cfg, frame, attribution=False)
    truth = resolve.nominal(load_config(cfg))
    value = np.array([[u.coefficients[c].value for c in COEFFICIENTS] for u in r.units])
    U = np.array([[u.coefficients[c].U for c in COEFFICIENTS] for u in r.units])
    u = np.array([[u.coefficients[c].u for c in COEFFICIENTS] for u in r.units])
    coverage_run.last = (value - truth, u)
    return r, np.abs(value - truth) <= U, tilts


def variance_ratio(err: np.ndarray, u: np.ndarray) -> tuple[float, float]:
    """Σ_c err²/mean(u_c²) over the 12 coefficients, per unit, averaged over the units and
    divided by 12, with its standard error from the units' spread (units are independent;
    the coefficients of one unit need not be). 1 when u² is the mean squared error: E[u²] is
    σ² for a Type A variance however few its degrees of freedom, and a Type B second moment
    is E[err²] by construction. A u 10 % small makes it 1/0.81 = 1.23.
    """
    w = (err**2 / (u**2).mean(axis=0)).sum(axis=1) / err.shape[1]
    return float(w.mean()), float(w.std(ddof=1) / math.sqrt(len(w)))


@pytest.mark.parametrize("case", CASES, ids=["-".join(c) for c in CASES])
def test_expanded_uncertainty_covers_the_generating_coefficients(case):
    """Over 800 units (white noise, quantisation 1e-3, tilt N(0, 5″) per angle from the same
    distributions as the config's tilt section), |estimate − truth| ≤ U for a fraction in the
    binomial 3.5σ band around p = 95.45 %, per coefficient and pooled; and the mean squared
    error is u² (:func:`variance_ratio`), sharply enough to catch a u 10 % wrong. (Budgeting
    the tilt with the residual noise term on a scheme that identifies the tilt is conservative
    — the residuals hold the tilt too — and is said so in the checks; not a coverage case.)
    """
    n = 800
    r, inside, _ = coverage_run(case, n, 10, 4000)
    assert {u.tilt.mode for u in r.units} == {case[2]}
    p = r.file.coverage_probability
    lo, hi = coverage_band(p, n)
    per = inside.mean(axis=0)
    assert np.all((per >= lo) & (per <= hi)), dict(zip(COEFFICIENTS, per, strict=True))
    lo, hi = coverage_band(p, n * 12, z=3.5 * math.sqrt(12))  # correlated: no better than one
    assert lo <= inside.mean() <= hi
    # The band above passes a u 10 % too small (coverage 92.8 % is inside it); the mean squared
    # error against u² does not: within 4 of its standard errors of 1 — and the same data with
    # u 10 % smaller or larger fail that check (7.8-16.7 s.e. away at n = 800, seed 10).
    err, u = coverage_run.last
    ratio, se = variance_ratio(err, u)
    assert abs(ratio - 1) <= 4 * se, (ratio, se)
    for wrong in (0.9, 1.1):
        r_wrong, se_wrong = variance_ratio(err, wrong * u)
        assert abs(r_wrong - 1) > 4 * se_wrong, (wrong, r_wrong, se_wrong)


def test_joint_tilt_estimate_covers_the_true_tilt():
    """300 units at tilts N(0, 20″): |α̂ − α| ≤ k·u(α) in the 3.5σ binomial band of 95.45 %."""
    cfg = demo_like()
    n = 300
    frame, tilts = simulate_units(cfg, n, 11, tilt_sigma=20.0)
    r = calibrate(cfg, frame, attribution=False)
    from scipy import stats

    k = stats.t.ppf(stats.norm.cdf(2.0), 3 * 12 - 14)
    est = np.array([[u.tilt.alpha, u.tilt.beta] for u in r.units])
    unc = np.array([[u.tilt.u_alpha, u.tilt.u_beta] for u in r.units])
    inside = np.abs(est - tilts) <= k * unc
    lo, hi = coverage_band(0.9545, n)
    assert np.all((inside.mean(axis=0) >= lo) & (inside.mean(axis=0) <= hi)), inside.mean(0)
    # and the coefficients are corrected: the tilt's ±α/2 misalignment shift is gone
    truth = resolve.nominal(load_config(cfg))
    err = np.array([[u.coefficients[c].value for c in COEFFICIENTS] for u in r.units]) - truth
    assert np.abs(err.mean(axis=0)).max() < 3 * err.std(axis=0).max() / math.sqrt(n) + 1e-12


def test_identifiability_by_convention_and_scheme():
    K = np.diag([1000.0] * 3)
    body = identifiability(build_scheme("twentyfour"), "body", K)
    assert not body.identified and "K̂ = K Rᵀ" in body.reason
    for name in ("twelve-90", "twelve-180", "twentyfour"):
        assert identifiability(build_scheme(name), "level", K).identified
    # A scheme whose tilt effect lies in the span of A: every position at one up axis pair per
    # axis with the same heading twice gives … the xu2019 level case is still identified
    # (its pairs differ in up axis), so the unidentified case is the body convention only.
    with pytest.raises(ConfigError, match="calibration.tilt = joint"):
        cfg = base_config(calibration={"tilt": "joint"})
        frame, _ = simulate_units(cfg, 1, 0, tilt_sigma=0.0, white=1e-5)
        calibrate(cfg, frame, attribution=False)


def test_levelling_term_is_the_campaigns_tilt_effect():
    """Body convention, tilt N(0, 100″): k1's levelling term has a nonzero mean (the second-
    order −θ²/2 k1 shift), and its RMS equals the noise-free engine's RMS error to 3 % (MC
    with 20 000 draws: relative s.e. of an RMS ≈ 1/√(2N) = 0.5 %).
    """
    cfg = base_config(
        tilt=normal_tilt("body", 100),
        noise={"white": 1e-9},
        calibration={"levelling_samples": 20000},
    )
    frame, _ = simulate_units(cfg, 1, 0, tilt_sigma=0.0, white=1e-9)
    u = calibrate(cfg, frame, attribution=False).units[0]
    line = next(b for b in u.budget if b.short == "tilt: levelling")
    assert line.mean["k1_x"] < 0
    from mcal.engine.simulate import simulate

    c = load_config(cfg)
    res = simulate(resolve.engine_model(c), 20000, seed=3)
    rms = np.sqrt(res.errors.std**2 + res.errors.mean**2)
    for n in ("k1_x", "E_xy", "E_yx"):
        i = COEFFICIENTS.index(n)
        assert line.u[n] == pytest.approx(rms[i], rel=0.03), n


# --- checks ----------------------------------------------------------------------------------


def _unit(frame: pd.DataFrame, serial: str) -> pd.DataFrame:
    return frame[frame.unit == serial].reset_index(drop=True)


def test_exchanged_positions_are_named():
    cfg = demo_like()
    frame, _ = simulate_units(cfg, 1, 4)
    rows = frame.copy()
    a, b = 2, 8  # positions 3 (DSW, x down) and 9 (ENU, z up)
    cols = ["out_x", "out_y", "out_z"]
    rows.loc[a, cols], rows.loc[b, cols] = frame.loc[b, cols].values, frame.loc[a, cols].values
    u = calibrate(cfg, rows, attribution=False).units[0]
    msgs = [c.message for c in u.checks]
    assert any("positions 3 (DSW) and 9 (ENU) look exchanged" in m for m in msgs), msgs
    # exchanged positions make the data not valid: no certificate number, no decision
    assert u.status == "invalid" and u.certificate_id is None and u.decision is None
    assert "orientation" in {c.kind for c in u.invalid_checks}


def test_wrong_orientation_is_named_by_its_up_axis():
    cfg = demo_like()
    frame, _ = simulate_units(cfg, 1, 5)
    rows = frame.copy()
    # position 7 (SDE: y down) measured as UNW (x up): put position 1's outputs there, plus noise
    rows.loc[6, ["out_x", "out_y", "out_z"]] = frame.loc[
        0, ["out_x", "out_y", "out_z"]
    ].to_numpy() + [0.004, -0.007, 0.002]
    u = calibrate(cfg, rows, attribution=False).units[0]
    msgs = " | ".join(c.message for c in u.checks)
    assert "position 7 (SDE, y down) looks like UNW (x up), not SDE" in msgs
    assert "studentised residual" in msgs
    assert u.status == "invalid" and u.decision is None  # a mis-set position: not valid


def _noisy(cfg: dict, factor: float, seed: int) -> pd.DataFrame:
    """One unit whose outputs carry white noise ``factor`` × the config's noise model."""
    frame, _ = simulate_units(cfg, 1, seed, white=0.01 * factor)
    return frame


def test_validity_at_the_p_invalid_limit_follows_its_definition():
    """checks.p_invalid: a unit whose residual level is beyond the noise model at a p-value
    below it is not valid, at a p-value above it valid (with its warning) — checked on both
    sides of the unit's own χ² p-value (1.5 % either way), so the limit is where it is
    defined, not somewhere near it."""
    cfg = demo_like(calibration={"noise": "model", "levelling_samples": 4000})
    frame = _noisy(cfg, 3.0, 41)  # about 9× the model's variance: p far below 1e-3
    first = calibrate(cfg, frame, attribution=False).units[0]
    ps = [c.p_value for c in first.checks if c.kind == "noise-level"]
    assert ps and all(p is not None for p in ps), first.checks
    p = min(ps)
    assert 0 < p < 1e-3
    above = calibrate({**cfg, "checks": {"p_invalid": p * 1.015}}, frame, attribution=False)
    below = calibrate({**cfg, "checks": {"p_invalid": p / 1.015}}, frame, attribution=False)
    u_above, u_below = above.units[0], below.units[0]
    assert u_above.status == "invalid" and u_above.certificate_id is None
    assert u_above.decision is None and above.file.counts["invalid"] == 1
    assert {c.kind for c in u_above.invalid_checks} == {"noise-level"}
    assert u_below.status == "valid" and u_below.certificate_id and u_below.decision
    assert any(c.kind == "noise-level" and not c.invalidates for c in u_below.checks)
    assert below.file.counts["invalid"] == 0


def test_implausible_values_make_the_data_not_valid():
    """A unit whose scale factors are 10× nominal (outputs in the wrong unit; the fit itself
    is perfect and no residual check fires) is implausible, not valid; at 1.9× nominal it is
    still plausible by the rule (factor 2) and simply fails its tolerances."""
    cfg = demo_like()
    c = load_config(cfg)
    frames = []
    for serial, factor, seed in (("TEN", 10.0, 42), ("NEAR", 1.9, 43)):
        truth = convert(resolve.nominal(c), c.spec.unit.form, "output").copy()
        truth[3:6] *= factor
        f, _ = simulate_units(cfg, 1, seed, truth_out=truth)
        frames.append(f.assign(unit=serial))
    r = calibrate(cfg, pd.concat(frames, ignore_index=True), attribution=False)
    ten, near = r.units
    assert ten.status == "invalid" and ten.decision is None
    assert {c.kind for c in ten.invalid_checks} == {"implausible"}
    assert "10× its nominal" in ten.invalid_checks[0].message
    assert near.status == "valid" and near.decision is not None  # fails its tolerances, valid
    assert r.file.counts == {
        "conforms": 0, "does not conform": 1, "conditional": 0, "invalid": 1
    }  # fmt: skip


def test_an_invalid_unit_gets_a_not_valid_report_and_no_certificate(tmp_path, capsys):
    """mcal calibrate on a file with one unit whose positions are exchanged: that unit gets
    invalid_<unit>.pdf naming the failed check and what to do, no certificate, no statement
    and no printed results; the others their certificates; calibration.json validates and
    counts the invalid unit apart."""
    import jsonschema

    from mcal import schemas

    cfg = demo_like()
    frame, _ = simulate_units(cfg, 2, 43)
    cols = ["out_x", "out_y", "out_z"]
    bad = frame.index[frame.unit == "U001"]
    a, b = bad[2], bad[8]
    frame.loc[a, cols], frame.loc[b, cols] = frame.loc[b, cols].values, frame.loc[a, cols].values
    raw = tmp_path / "raw.csv"
    frame.to_csv(raw, index=False)
    conf = tmp_path / "c.yaml"
    conf.write_text(yaml.safe_dump(cfg))
    out = tmp_path / "out"
    assert main(["calibrate", str(conf), "--raw", str(raw), "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "1 measurement(s) not valid (no certificate)" in text
    assert "U001: measurement not valid (" in text and "failed: position 3 (DSW" in text
    line = [x for x in text.splitlines() if x.startswith("  U001")][0]
    assert "reject" not in line and "accept" not in line
    assert (out / "certificate_U000.pdf").exists() and not (out / "certificate_U001.pdf").exists()
    import pypdf

    page = " ".join(p.extract_text() for p in pypdf.PdfReader(out / "invalid_U001.pdf").pages)
    page = " ".join(page.split())
    assert "The measurement of U001 is not valid" in page and "No certificate is issued" in page
    assert "position 3 (DSW" in page and "check the order of the positions" in page
    assert "CAL-" not in page  # no certificate number
    data = json.loads((out / "calibration.json").read_text())
    jsonschema.validate(data, schemas.load("calibration.schema.json"))
    u1 = data["units"]["U001"]
    assert u1["status"] == "invalid" and u1["certificate_id"] is None and u1["decision"] is None
    assert data["counts"]["invalid"] == 1
    summary = pd.read_csv(out / "summary.csv")
    row = summary[summary.unit == "U001"].iloc[0]
    assert row["statement"] == "measurement not valid" and pd.isna(row["k1_x"])


def test_clean_units_raise_few_outlier_alarms():
    """300 clean units × 36 residuals at the 4σ-equivalent limit: expected 0.7 false alarms
    (6.3e-5 each); more than 5 would have probability < 1e-3 under Poisson(0.7).
    """
    cfg = demo_like()
    frame, _ = simulate_units(cfg, 300, 6)
    r = calibrate(cfg, frame, attribution=False)
    flagged = [u.serial for u in r.units if any(c.kind == "outlier" for c in u.checks)]
    assert len(flagged) <= 5, flagged


def test_normal_equivalent_of_t():
    from scipy import stats

    z = normal_equivalent(np.array([stats.t.isf(stats.norm.sf(4.0), 6.0)]), 6.0)
    assert z[0] == pytest.approx(4.0, rel=1e-9)


def test_residual_level_far_above_the_noise_model_is_reported():
    cfg = demo_like()
    frame, _ = simulate_units(cfg, 1, 7, white=0.1)  # 10× the configured 0.01
    u = calibrate(cfg, frame, attribution=False).units[0]
    levels = [c for c in u.checks if c.kind == "noise-level"]
    assert {c.axis for c in levels} == {"x", "y", "z"}
    assert "the noise model's 0.01" in levels[0].message


# --- layouts ---------------------------------------------------------------------------------


def test_time_series_layout_and_per_position_noise():
    """A 400-sample white-noise series per position: mean = the averaged output, the Allan
    standard error ≈ σ/√n (to 3 standard errors of an Allan estimate with ~7 intervals), and
    the per-position noise term uses it.
    """
    cfg = demo_like(calibration={"noise": "per-position"})
    c = load_config(cfg)
    sch = resolve.scheme(c)
    nom = convert(resolve.nominal(c), c.spec.unit.form, "output")
    y = forward.outputs(nom, sch.codes, "level")
    rng = np.random.default_rng(8)
    rows = []
    sigma, n = 0.2, 400
    for p in range(sch.n_positions):
        x = y[p] + rng.normal(0, sigma, (n, 3))
        for k in range(n):
            rows.append(
                {
                    "unit": "TS-1",
                    "position": p + 1,
                    "t": 100 * p + 0.01 * k,
                    "out_x": x[k, 0],
                    "out_y": x[k, 1],
                    "out_z": x[k, 2],
                }
            )
    r = calibrate(cfg, pd.DataFrame(rows), attribution=False)
    st = r.stations["TS-1"]
    assert st.layout == "time-series"
    ratio = st.se / (sigma / math.sqrt(n))
    # each of the 36 Allan estimates has 11 intervals (relative s.e. ≈ 1/√22 = 0.21): their
    # mean is within 4 of its standard errors (0.21/6 = 0.036) of 1
    assert abs(ratio.mean() - 1) < 0.15
    u = r.units[0]
    line = next(b for b in u.budget if b.short == "noise: per position")
    assert line.combined
    # Welch-Satterthwaite over 12 positions of 400 // 32 − 1 = 11 Allan degrees of freedom:
    # at most 12 × 11 = 132 (equal parts), far below the 12 × 399 that n − 1 would give
    assert u.coefficients["k0_x"].dof_eff <= 132 + 1e-9


def test_per_position_layout_with_std_columns_and_codes():
    cfg = demo_like(calibration={"noise": "per-position"})
    frame, _ = simulate_units(cfg, 1, 9)
    codes = resolve.scheme(load_config(cfg)).codes
    frame["position"] = [codes[p - 1] for p in frame["position"]]
    frame = frame.sample(frac=1.0, random_state=1)  # any row order, positions by code
    frame["n"] = 100
    for a in "xyz":
        frame[f"std_{a}"] = 0.1
    u = calibrate(cfg, frame, attribution=False).units[0]
    line = next(b for b in u.budget if b.short == "noise: per position")
    S = resolve.scheme(load_config(cfg)).AtA_inv
    # se = 0.1/√100 at every position: H diag(se²) Hᵀ = 0.01²(AᵀA)⁻¹ exactly; divided by the
    # fitted k1 (1000 to the noise's 1e-5 relative) for the normalised K0
    assert line.u["k0_x"] == pytest.approx(0.01 * math.sqrt(S[0, 0]) / 1000.0, rel=1e-4)
    # 12 equal parts of n − 1 = 99 degrees of freedom each: ν_eff = 12 × 99 (the joint tilt's
    # term for K0 is 1e-10 of the noise's)
    assert u.coefficients["k0_x"].dof_eff == pytest.approx(12 * 99, rel=1e-3)


def test_a_large_station_file_with_position_codes_reads_as_fast_as_with_numbers(tmp_path):
    """400 units × 12 rows, positions given by code and, the same rows, by number: the same
    outputs in the scheme's order, and the codes cost no more than a second. Each row's code
    used to be checked against the 24 right-handed codes found anew (216 determinants a row):
    12.4 s for these 4800 rows on this machine, against 0.11-0.12 s now (0.10-0.11 s with
    numbers)."""
    from mcal.io.station import read_station

    codes = resolve.scheme(load_config(ROOT / "configs" / "demo.yaml")).codes
    demo = pd.read_csv(ROOT / "configs" / "demo-station.csv")
    one = demo[demo["unit"] == "ST-01"]
    numbered = pd.concat([one.assign(unit=f"U{k:03d}") for k in range(400)])
    coded = numbered.assign(position=[codes[p - 1] for p in numbered["position"]])
    numbered.to_csv(tmp_path / "numbers.csv", index=False)
    coded.to_csv(tmp_path / "codes.csv", index=False)
    by_number = read_station(tmp_path / "numbers.csv", codes)
    t0 = time.perf_counter()
    by_code = read_station(tmp_path / "codes.csv", codes)
    elapsed = time.perf_counter() - t0
    assert list(by_code) == list(by_number) and len(by_code) == 400
    for serial, data in by_code.items():
        np.testing.assert_array_equal(data.outputs, by_number[serial].outputs)
    assert elapsed < 1.0, f"{elapsed:.2f} s"


# --- decision near the limits -----------------------------------------------------------------


def test_guard_band_uses_the_units_own_expanded_uncertainty():
    """E_xy set inside its tolerance by half its U: a simple rule accepts, a guarded one
    (w = U) rejects; p_c is then between 0.5 and the coverage probability.
    """
    cfg = demo_like(
        tilt={"convention": "level", "alpha": 0, "beta": 0, "gamma": 0},
        calibration={"noise": "model", "tilt": "budget"},
    )
    c = load_config(cfg)
    probe, _ = simulate_units(cfg, 1, 12, tilt_sigma=0.0, white=0.0)
    U = calibrate(cfg, probe, attribution=False).units[0].coefficients["E_xy"].U
    truth = resolve.nominal(c).copy()
    truth[COEFFICIENTS.index("E_xy")] = 4e-5 - 0.5 * U
    frame, _ = simulate_units(
        cfg, 1, 12, tilt_sigma=0.0, white=0.0, truth_out=convert(truth, "normalised", "output")
    )
    simple = calibrate(cfg, frame, attribution=False).units[0]
    assert simple.coefficients["E_xy"].statement == "accept"
    pc = simple.coefficients["E_xy"].p_c
    assert 0.5 < pc < 0.9545
    guarded = calibrate(
        dict(cfg, decision={"rule": "guarded", "guard": {"r": 1.0}, "uncertainty_samples": 2000}),
        frame,
        attribution=False,
    ).units[0]
    assert guarded.coefficients["E_xy"].statement == "reject"
    assert guarded.coefficients["E_xy"].w == pytest.approx(U, rel=1e-12)
    assert not guarded.decision.conforms and guarded.decision.failed == ["E_xy"]


def test_failing_unit_is_attributed_in_the_same_run():
    with open("configs/xu2019-attribution.yaml") as fh:
        cfg = yaml.safe_load(fh)
    cfg["calibration"] = {"noise": "model"}
    c = load_config(cfg)
    truth = resolve.nominal(c).copy()
    truth[COEFFICIENTS.index("E_xy")] = 0.03  # beyond |E| ≤ 0.02: the unit changed
    frame, _ = simulate_units(
        cfg, 1, 13, tilt_sigma=0.0, white=1e-6, truth_out=convert(truth, "normalised", "output")
    )
    r = calibrate(cfg, frame)
    u = r.units[0]
    assert u.decision.failed == ["E_xy"]
    assert u.verdict is not None and u.verdict.verdict == "reject-unit"


# --- outputs, CLI, certificate ----------------------------------------------------------------


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("cal")
    cfg = demo_like(
        lab={
            "name": "Inertial Lab",
            "turntable": "TT-3 (three-axis)",
            "authorised_by": "A. Metrologist, head of lab",
        },
        output={"calibration_dir": str(tmp / "out")},
    )
    (tmp / "c.yaml").write_text(yaml.safe_dump(cfg))
    frame, _ = simulate_units(cfg, 3, 14)
    frame.to_csv(tmp / "raw.csv", index=False, float_format="%.12g")
    rc = main(
        [
            "calibrate",
            str(tmp / "c.yaml"),
            "--raw",
            str(tmp / "raw.csv"),
            "--lab",
            "customer=ACME Navigation",
            "--no-attribution",
        ]
    )
    assert rc == 0
    return tmp


def test_calibrate_writes_its_outputs_with_the_manifest(calibrated):
    out = calibrated / "out"
    names = {p.name for p in out.iterdir()}
    assert {
        "calibration.json",
        "coefficients.csv",
        "summary.csv",
        "summary.pdf",
        "manifest.json",
        "certificate_U000.pdf",
    } <= names
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["run"]["command"] == "calibrate"
    assert set(manifest["files"]) == names - {"manifest.json"}


def test_calibration_json_validates_against_the_shipped_schema(calibrated):
    jsonschema = pytest.importorskip("jsonschema")
    from mcal import schemas

    data = json.loads((calibrated / "out" / "calibration.json").read_text())
    jsonschema.validate(data, schemas.load("calibration.schema.json"))
    u = data["units"]["U000"]
    assert "covariance" not in u and "values" not in u["residuals"]  # in calibration.parquet
    assert data["schema_version"] == 7
    assert data["lab"]["customer"] == "ACME Navigation"


def test_calibration_parquet_holds_each_units_covariance_and_residuals(calibrated):
    """Issue 24 item 11: the per-unit arrays are in calibration.parquet, one row per unit in
    calibration.json's order, and agree with its summaries: cov_ii = u_i² of each coefficient
    (1e-12) and each accelerometer's s² = Σ residual² / ν (1e-9)."""
    import pyarrow.parquet as pq

    data = json.loads((calibrated / "out" / "calibration.json").read_text())
    table = pq.read_table(calibrated / "out" / "calibration.parquet").to_pandas()
    assert list(table.unit) == list(data["units"])
    for row in table.itertuples():
        u = data["units"][row.unit]
        cov = np.stack(row.covariance)
        assert cov.shape == (12, 12)
        np.testing.assert_allclose(cov, cov.T, rtol=0, atol=1e-15 * np.abs(cov).max())
        u2 = [u["coefficients"][n]["u"] ** 2 for n in COEFFICIENTS]
        np.testing.assert_allclose(np.diag(cov), u2, rtol=1e-12)
        res = np.stack(row.residuals)
        assert (
            res.shape == (len(row.positions), 3)
            and list(row.positions) == u["residuals"]["positions"]
        )
        s2 = np.sum(res**2, axis=0) / u["residuals"]["dof"]
        np.testing.assert_allclose(np.sqrt(s2), [u["residuals"]["s"][a] for a in "xyz"], rtol=1e-9)


def test_coefficients_csv_chains_into_infer(calibrated):
    from mcal.io.measured import read_measured

    rows = read_measured(calibrated / "out" / "coefficients.csv", "normalised")
    data = json.loads((calibrated / "out" / "calibration.json").read_text())
    assert [r[0] for r in rows] == ["U000", "U001", "U002"]
    for serial, values, _ in rows:
        ls = [data["units"][serial]["coefficients"][n]["least_squares"] for n in COEFFICIENTS]
        np.testing.assert_allclose(values, ls, rtol=1e-15)


def test_certificate_is_pdfa3_with_round_tripping_attachments(calibrated):
    pypdf = pytest.importorskip("pypdf")
    raw_rows = (calibrated / "raw.csv").read_text().splitlines()
    reader = pypdf.PdfReader(calibrated / "out" / "certificate_U000.pdf")
    att = reader.attachments
    assert set(att) == {"calibration.json", "config.yaml", "raw.csv", "certificate_U000.xml"}
    assert att["certificate_U000.xml"] == [
        (calibrated / "out" / "certificate_U000.xml").read_bytes()
    ]
    unit = json.loads(att["calibration.json"][0])
    full = json.loads((calibrated / "out" / "calibration.json").read_text())
    # the certificate carries the unit's whole record: the file's entry and its arrays
    entry = unit["units"]["U000"]
    arrays = {"covariance": entry.pop("covariance")}
    for key in ("values", "studentised"):
        arrays[key] = entry["residuals"].pop(key)
    assert entry == full["units"]["U000"]
    assert len(arrays["covariance"]) == 12 and len(arrays["values"]) == len(
        entry["residuals"]["positions"]
    )
    assert yaml.safe_load(att["config.yaml"][0])["name"] == "test"
    got = att["raw.csv"][0].decode().splitlines()
    assert got[0] == raw_rows[0] and got[1:] == [r for r in raw_rows[1:] if r.startswith("U000,")]
    root = reader.trailer["/Root"]
    rel = sorted(str(f.get_object()["/AFRelationship"]) for f in root["/AF"])
    assert rel == ["/Data", "/Data", "/Source", "/Source"]
    xmp = root["/Metadata"].get_object().get_data().decode()
    assert 'pdfaid:part="3"' in xmp and 'pdfaid:conformance="B"' in xmp
    cid = full["units"]["U000"]["certificate_id"]
    pages = [p.extract_text() for p in reader.pages]
    assert all(cid in t for t in pages)  # the unique id on every page
    text = "\n".join(pages)
    assert f"End of certificate {cid}" in pages[-1]
    # the end mark never stands alone: the authorisation and its lines are on its page
    assert "8 Authorisation" in pages[-1] and "Signature" in pages[-1] and "Date" in pages[-1]
    # the code's identity for the lab's software validation record (§7.11.2)
    from mcal._version import code_sha256

    sha = code_sha256()
    assert len(sha) == 64 and full["software"]["sha256"] == sha
    assert sha in text.replace("\n", "") and "§7.11.2" in text
    assert "Customer's contact details" in " ".join(text.split())  # the label may wrap
    assert "Inertial Lab" in text and "ACME Navigation" in text and "TT-3" in text
    assert "not stated" in text  # e.g. the address: listed, never dropped
    assert full["raw_sha256"] in text.replace("\n", "")


def test_summary_csv_has_one_row_per_unit(calibrated):
    s = pd.read_csv(calibrated / "out" / "summary.csv")
    assert list(s.unit) == ["U000", "U001", "U002"]
    assert {"conforms", "statement", "U_k0_x", "tilt_alpha_arcsec"} <= set(s.columns)


def test_same_input_same_numbers(calibrated):
    cfg = yaml.safe_load((calibrated / "c.yaml").read_text())
    a = calibrate(cfg, calibrated / "raw.csv", attribution=False).summary
    b = calibrate(cfg, calibrated / "raw.csv", attribution=False).summary
    for d in (a, b):
        d.pop("run_info")
    assert a == b


BAD = [
    ("missing", lambda f: f[f.position != 5], "has no outputs for position(s) 5"),
    ("twice", lambda f: pd.concat([f, f.iloc[[3]]]), "is listed twice"),
    (
        "nonnumeric",
        lambda f: f.assign(out_y=f.out_y.astype(object).where(f.index != 4, "abc")),
        "line 6, column out_y: 'abc' is not a number",
    ),
    (
        "unknown-code",
        lambda f: f.assign(position=f.position.astype(object).where(f.index != 0, "XYZ")),
        "column position: 'XYZ' is not a position code",
    ),
    (
        "code-not-in-scheme",
        lambda f: f.assign(position=f.position.astype(object).where(f.index != 0, "UNE")),
        "not a position code",
    ),
    ("fewer", lambda f: f[f.position <= 6], "has no outputs for position(s) 7"),
    ("std-without-n", lambda f: f.assign(std_x=0.1, std_y=0.1, std_z=0.1), "need the column n"),
    ("partial-std", lambda f: f.assign(n=10, std_x=0.1), "std columns must be all"),
]


@pytest.mark.parametrize("name,mutate,message", BAD, ids=[b[0] for b in BAD])
def test_bad_raw_input_is_one_line_and_writes_nothing(tmp_path, capsys, name, mutate, message):
    cfg = demo_like(output={"calibration_dir": str(tmp_path / "out")})
    (tmp_path / "c.yaml").write_text(yaml.safe_dump(cfg))
    frame, _ = simulate_units(cfg, 1, 15)
    mutate(frame).to_csv(tmp_path / "raw.csv", index=False)
    rc = main(["calibrate", str(tmp_path / "c.yaml"), "--raw", str(tmp_path / "raw.csv")])
    err = capsys.readouterr().err
    assert rc == 1
    assert err.count("\n") == 1 and err.startswith("mcal: error: ") and "Traceback" not in err
    assert message in err and "raw.csv" in err
    assert not (tmp_path / "out").exists()


def test_time_series_with_one_sample_per_position_is_refused(tmp_path, capsys):
    cfg = demo_like(output={"calibration_dir": str(tmp_path / "out")})
    (tmp_path / "c.yaml").write_text(yaml.safe_dump(cfg))
    frame, _ = simulate_units(cfg, 1, 16)
    frame.insert(2, "t", np.arange(len(frame), dtype=float))
    frame.to_csv(tmp_path / "raw.csv", index=False)
    rc = main(["calibrate", str(tmp_path / "c.yaml"), "--raw", str(tmp_path / "raw.csv")])
    err = capsys.readouterr().err
    assert rc == 1 and "has one sample; a time series needs at least 2" in err
    assert "line 2" in err and not (tmp_path / "out").exists()


def test_unknown_lab_item_is_refused(tmp_path, capsys):
    cfg = demo_like(output={"calibration_dir": str(tmp_path / "out")})
    (tmp_path / "c.yaml").write_text(yaml.safe_dump(cfg))
    frame, _ = simulate_units(cfg, 1, 17)
    frame.to_csv(tmp_path / "raw.csv", index=False)
    rc = main(
        [
            "calibrate",
            str(tmp_path / "c.yaml"),
            "--raw",
            str(tmp_path / "raw.csv"),
            "--lab",
            "colour=blue",
        ]
    )
    err = capsys.readouterr().err
    assert rc == 1 and "--lab colour=blue: unknown item 'colour'" in err
    assert not (tmp_path / "out").exists()


def test_dataframe_source_reads_as_the_file_would(tmp_path):
    cfg = demo_like()
    frame, _ = simulate_units(cfg, 2, 18)
    buf = io.StringIO()
    frame.to_csv(buf, index=False, float_format="%.17g")
    (tmp_path / "raw.csv").write_text(buf.getvalue())
    a = calibrate(cfg, frame, attribution=False)
    b = calibrate(cfg, tmp_path / "raw.csv", attribution=False)
    for n in COEFFICIENTS:
        assert a.units[1].coefficients[n].value == b.units[1].coefficients[n].value


@pytest.mark.slow
def test_coverage_full_size(capsys):
    """docs/validation.md: 3000 units per case (white 0.01, quantisation 1e-3, tilt N(0, 5″)),
    the fraction of |estimate − truth| ≤ U per coefficient (min, max over the 12) and pooled,
    and of the tilt |α̂ − α| ≤ k u(α) where estimated, within the 3.5σ binomial band of
    95.45 % (σ = 0.0038).
    """
    from scipy import stats

    n = 3000
    lines = []
    for case in CASES:
        conv, scheme, mode, noise = case
        r, inside, tilts = coverage_run(case, n, 100, 20000)
        per = inside.mean(axis=0)
        lo, hi = coverage_band(r.file.coverage_probability, n)
        assert np.all((per >= lo) & (per <= hi)), (scheme, mode, per)
        tilt_cov = "—"
        if mode == "joint":
            k = stats.t.ppf(stats.norm.cdf(2.0), 3 * r.units[0].positions - 14)
            est = np.array([[u.tilt.alpha, u.tilt.beta] for u in r.units])
            unc = np.array([[u.tilt.u_alpha, u.tilt.u_beta] for u in r.units])
            cov_t = (np.abs(est - tilts) <= k * unc).mean(axis=0)
            assert np.all((cov_t >= lo) & (cov_t <= hi)), cov_t
            tilt_cov = f"{cov_t[0]:.4f}, {cov_t[1]:.4f}"
        lines.append(
            f"| {conv} | {scheme} | {mode} | {noise} | {per.min():.4f} | "
            f"{per.max():.4f} | {inside.mean():.4f} | {tilt_cov} |"
        )
    with capsys.disabled():
        print("\n" + "\n".join(lines))


# --- probabilities and statements near the limits -------------------------------------------------


def test_conformance_probability_near_a_limit():
    """p_c = P(T_L ≤ true value ≤ T_U | this measured value y, u_c, ν_eff): the specific
    conformance probability of JCGM 106 §7 for a t measurement — conditional on the
    measurement, with no prior on the coefficient. At a limit exactly it is ½ less the far
    tail; one u inside and outside it is the t's own tail probability; checked against the
    definition (scipy's t distribution) to 1e-12, and on a normal where ν is infinite.
    """
    from scipy import stats

    from mcal.analysis.calibration.certify import conformance_t

    lo, hi, u = -1.0, 1.0, 0.1
    y = np.array([1.0, 0.9, 1.1, 0.0, -1.0])
    for nu in (8.0, np.inf):
        dist = stats.t(8.0) if np.isfinite(nu) else stats.norm()
        pc = conformance_t(y, u, nu, lo, hi)
        exact = dist.cdf((hi - y) / u) - dist.cdf((lo - y) / u)
        np.testing.assert_allclose(pc, exact, rtol=1e-12, atol=1e-15)
        assert pc[0] == pytest.approx(0.5, abs=1e-6) and pc[4] == pytest.approx(0.5, abs=1e-6)
        assert pc[2] < pc[0] < pc[1] < pc[3]  # falls monotonically across the limit
    # the t's heavier tails: one u outside the limit keeps more probability than a normal's
    assert conformance_t(1.1, u, 8.0, lo, hi) > conformance_t(1.1, u, np.inf, lo, hi)


def test_non_binary_statements_at_the_guard_band_edges():
    """ILAC-G8 §4.2.3 with w = U = 0.2 on a tolerance ±1: pass inside ±0.8, conditional pass
    up to the limit (inclusive), conditional fail up to limit + w (inclusive), fail beyond —
    each checked just either side of its edge; the unit's statement is its worst.
    """
    from mcal.analysis.calibration.certify import decision_record, unit_decision
    from mcal.conformity import DecisionRule

    rule = DecisionRule(rule="non-binary", k=2.0, r=1.0)
    lower, upper, U = np.full(12, -1.0), np.full(12, 1.0), np.full(12, 0.2)
    y = np.zeros(12)
    y[:7] = [0.79, 0.81, 1.0, 1.01, 1.2, 1.21, -1.21]
    w, st = unit_decision(rule, y, U, lower, upper, [None] * 12, 2.0)
    np.testing.assert_allclose(w, 0.2)
    assert list(st[:7]) == [
        "pass",
        "conditional pass",
        "conditional pass",
        "conditional fail",
        "conditional fail",
        "fail",
        "fail",
    ]
    d = decision_record(rule, st, "SN")
    assert d.statement == "fail" and not d.conforms
    assert d.failed == ["k1_z", "E_xy"]
    assert d.conditional == ["k0_y", "k0_z", "k1_x", "k1_y"]
    # only conditional statements: neither confirmed nor rejected
    st2 = np.where(np.isin(st, ["fail"]), "pass", st)
    d2 = decision_record(rule, st2, "SN")
    assert not d2.conforms and not d2.failed and "neither confirmed nor rejected" in d2.text


def test_a_hostile_lab_name_is_text_in_every_running_header(calibrated):
    """A lab name that would close the style sheet's string and fetch a local file
    (`"} @page { @top-right { content: url(file:///etc/passwd) } } /*`): it is never inside
    the <style> block, it renders as text in the cover and in every page's running header,
    and the certificate still builds (the fetcher would refuse the URL anyway)."""
    pypdf = pytest.importorskip("pypdf")
    import io as _io

    from mcal.io.calibration import read_calibration
    from mcal.report.certificate import certificate_pdf_task, render_certificate

    hostile = '"} @page { @top-right { content: url(file:///etc/passwd) } } /* Lab <b>'
    file = read_calibration(calibrated / "out")  # calibration.json with the parquet's arrays
    file = file.model_copy(update={"lab": {**file.lab, "name": hostile}})
    unit = file.units["U000"]
    html = render_certificate(unit, file)
    style = html[html.index("<style>") : html.index("</style>")]
    assert "passwd" not in style and "{{" not in style
    assert "&#34;} @page" in html or "&quot;} @page" in html  # escaped element content
    pdf = certificate_pdf_task((unit, file, "name: test\n", ("unit,position",)))
    pages = [p.extract_text() for p in pypdf.PdfReader(_io.BytesIO(pdf)).pages]
    assert all("url(file:///etc/passwd)" in " ".join(t.split()) for t in pages)


def test_the_turntable_and_gravity_sources_enter_the_certificates_uncertainty():
    """`mcal calibrate` honours the turntable and gravity sections the engine simulates (it
    ignored them: u(k1_x) stayed 0.0044 and u(E_xy) 4.4e-6 under 20″ of non-orthogonality).
    With u(g) = 2e-4 m/s², 30″ setting errors, 20″ inner-middle non-orthogonality and 10″
    wobble on the demo's station file: the budget has one Type B line per source; each
    coefficient's u² is the sum of the combined lines' u²; each line's u equals the RMS
    coefficient error of the engine's Monte Carlo with that source alone (its own stream,
    20 000 calibrations; the two estimates' relative standard error is about 1/√20 000 =
    0.7 %, so 3 % is four of them — a u 10 % wrong fails; entries below 1e-4 of the source's
    largest are second-order, where the certificate's first-order propagation at the unit's
    own coefficients and the engine's exact one at the nominal ones may differ); and the
    closed forms hold:
    u(k1)/k1 = u(g)/g, and a fixed 20″ non-orthogonality moves one misalignment by 20″ =
    9.70e-5 rad."""
    from dataclasses import replace

    from mcal.engine.simulate import simulate

    cfg = yaml.safe_load(open("configs/demo.yaml"))
    cfg["gravity"] = {"value": 9.80665, "u": 2e-4}
    cfg["turntable"] = {
        "position_error": {"dist": "normal", "sigma": 30},
        "orthogonality": {"inner_middle": 20},
        "wobble": {"dist": "normal", "sigma": 10},
    }
    r = calibrate(cfg, "configs/demo-station.csv", attribution=False)
    unit = r.units[0]
    lines = {b.short: b for b in unit.budget}
    sources = {
        "table: set": "position_error",
        "table: ortho": "orthogonality",
        "table: wobble": "wobble",
        "gravity": "gravity",
    }
    assert set(sources) <= set(lines) and all(lines[s].type == "B" for s in sources)
    for name in COEFFICIENTS:
        u2 = sum(b.u[name] ** 2 for b in unit.budget if b.combined)
        assert unit.coefficients[name].u ** 2 == pytest.approx(u2, rel=1e-9), name
    model = resolve.engine_model(load_config(cfg))
    for short, source in sources.items():
        res = simulate(replace(model, crn=frozenset({source})), 20000, 5, 0)
        rms = np.hypot(res.errors.mean, res.errors.std)
        for j, name in enumerate(COEFFICIENTS):
            u = lines[short].u[name]
            assert u == pytest.approx(rms[j], rel=0.03, abs=1e-4 * rms.max()), (
                short, name, u, rms[j],
            )  # fmt: skip
    g = lines["gravity"].u
    for axis in "xyz":
        k1 = unit.coefficients[f"k1_{axis}"].value
        assert g[f"k1_{axis}"] == pytest.approx(abs(k1) * 2e-4 / 9.80665, rel=0.03)
    ortho = max(lines["table: ortho"].u.values())
    assert ortho == pytest.approx(20 * math.pi / 648000, rel=1e-6)


def test_the_rules_words_name_the_coverage_factor_the_certificate_uses():
    """The rule reads "w = r·U, U = k·u, k = t_ν(p) = 2.12", the k the coefficients' U were
    formed with (it read "U = 2·u", the configured k, while U used t on 22 degrees of freedom)."""
    import re

    cfg = demo_like(decision={"rule": "guarded", "guard": {"r": 1.0}, "coverage_factor": 2})
    frame, _ = simulate_units(cfg, 3, 44)
    r = calibrate(cfg, frame, attribution=False)
    words = r.file.decision_rule
    assert "w = 1·U with U = k·u, k = t_ν(95.45 %)" in words and "2·u" not in words
    ks = [c.k for u in r.units for c in u.coefficients.values()]
    one = re.search(r"t_ν\(95\.45 %\) = ([0-9]+\.[0-9]+) \(ν_eff", words)
    span = re.search(r"ν_eff, ([0-9]+\.[0-9]+) to ([0-9]+\.[0-9]+)", words)
    assert one or span, words
    lo, hi = (float(one.group(1)),) * 2 if one else (float(span.group(1)), float(span.group(2)))
    assert (lo, hi) == (round(min(ks), 2), round(max(ks), 2))
    assert 2.0 < lo <= hi < 2.5  # t on tens of degrees of freedom at 95.45 %, not the normal's 2


def test_capability_is_stated_below_min_tur_under_simple_acceptance():
    """TUR = tolerance half-width / U per coefficient; under simple acceptance a coefficient
    whose TUR is below decision.min_tur gets the capability statement (JCGM 106 §8, ILAC-G8
    §4.2.1) — checked just above and just below the misalignments' own TUR — and a guarded
    rule, which bounds the risk itself, none."""
    cfg = demo_like()
    frame, _ = simulate_units(cfg, 1, 45)
    u = calibrate(cfg, frame, attribution=False).units[0]
    e = u.coefficients["E_xy"]
    assert e.tur == pytest.approx(4e-5 / e.U, rel=1e-12)  # |E| ≤ 4e-5: half-width 4e-5
    k = u.coefficients["k1_x"]
    assert k.tur == pytest.approx(0.5 * (k.upper - k.lower) / k.U, rel=1e-12)
    t = e.tur

    def capability(**decision):
        r = calibrate({**cfg, "decision": decision}, frame, attribution=False).units[0]
        return [c.message for c in r.checks if c.kind == "capability"]

    above = capability(min_tur=t * 1.001)
    assert len(above) == 1 and "E_xy (TUR" in above[0] and "JCGM 106 §8" in above[0]
    below = capability(min_tur=t * 0.999)
    assert not below or "E_xy" not in below[0]  # E_xy is at or above the limit there
    assert capability(rule="guarded", min_tur=t * 1.001) == []


def test_a_min_tur_that_is_not_positive_is_a_one_line_error(tmp_path, capsys):
    cfg = demo_like(decision={"min_tur": 0})
    p = tmp_path / "c.yaml"
    p.write_text(yaml.safe_dump(cfg))
    assert main(["validate", str(p)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "decision.min_tur" in err[0], err


def test_the_certificate_tabulates_the_residuals_only_where_a_residual_check_warns():
    """calibration.residual_table: 'auto' (the default) prints the per-position residual table
    on a certificate only where a residual check warns: a clean unit's certificate states its
    largest studentised residual instead, checked against the record's own values (the largest
    |t| over positions and axes, found here by hand). 0.08 added to one output (8σ of the
    0.01 white noise) raises the residual level's warning, and that unit's certificate has the
    table. With 'always' every certificate has it, through the command's own tasks and PDF."""
    pypdf = pytest.importorskip("pypdf")
    from mcal.analysis.calibration.checks import RESIDUAL_KINDS
    from mcal.report.certificate import certificate_pdf_task, render_certificate, report_tasks
    from mcal.report.dcc import dcc_xml

    cfg = demo_like()
    frame, _ = simulate_units(cfg, 2, 21)
    frame.loc[(frame.unit == "U001") & (frame.position == 5), "out_y"] += 0.08
    r = calibrate(cfg, frame, attribution=False)
    clean, noisy = r.units
    warned = [c.kind for c in noisy.checks if c.severity == "warning" and c.kind in RESIDUAL_KINDS]
    assert noisy.valid and warned == ["noise-level"]
    # a warning that is not a residual check's (simple acceptance at a low TUR): no table
    assert [c.kind for c in clean.checks if c.severity == "warning"] == ["capability"]
    table = "<th>position</th><th>code</th>"
    html = render_certificate(clean, r.file)
    t, p, a = max(
        ((v, p, a) for p, row in enumerate(clean.residuals.studentised)
         for a, v in zip("xyz", row, strict=True) if v is not None),
        key=lambda x: abs(x[0]),
    )  # fmt: skip
    code = r.file.scheme["codes"][p]
    assert table not in html
    assert f"The largest studentised residual is {t:+.2f} (position {p + 1}, {code}, {a})" in html
    assert table in render_certificate(noisy, r.file)
    assert table in render_certificate(clean, r.file, "always")

    always = calibrate(
        demo_like(calibration={"residual_table": "always"}), frame, attribution=False
    )
    dccs = {u.serial: dcc_xml(u, always.file) for u in always.units}
    tasks = [j for j in report_tasks(always, "name: t\n", 1e-6, dccs) if j[0] == "certificate"]
    assert [task[-1] for _, _, task in tasks] == ["always", "always"]
    pdf = certificate_pdf_task(tasks[0][2])
    text = " ".join(
        " ".join(pg.extract_text() for pg in pypdf.PdfReader(io.BytesIO(pdf)).pages).split()
    )
    assert "studentised x" in text and "largest studentised residual" not in text


def test_the_certificate_names_the_output_unit_g_the_nominal_and_the_limits():
    """unit.output_unit names the output (k1 in pulse/s per g); g is defined (the standard
    9.80665 m/s², or the local value with its u and source); each coefficient carries its
    nominal and both limits, printed to the value's decimal place."""
    from mcal.report.certificate import _result_rows, gravity_words

    cfg = demo_like(unit={**demo_like()["unit"], "output_unit": "pulse/s"})
    frame, _ = simulate_units(cfg, 1, 46)
    r = calibrate(cfg, frame, attribution=False)
    u = r.units[0]
    assert u.coefficients["k1_x"].unit == "pulse/s/g" and u.coefficients["k0_x"].unit == "g"
    assert u.coefficients["k1_x"].nominal == 1000.0
    assert gravity_words(r.file).startswith("g is the standard acceleration of gravity, 9.80665")
    row = {x["name"]: x for x in _result_rows(u)}["k1_x"]
    assert row["nominal"] == "1000.0000" and row["limits"] == "999.9500 to 1000.0500"
    assert len(row["U"].split(".")[1]) == 4  # U 0.00xx: the decimal place of every number
    local = {**cfg, "gravity": {"value": 9.80123, "u": 2e-5, "source": "survey station 42"}}
    r2 = calibrate(local, frame, attribution=False)
    words = gravity_words(r2.file)
    assert "local acceleration of gravity, 9.80123 m/s²" in words and "survey station 42" in words


@pytest.mark.parametrize(
    ("over", "key"),
    [
        ({"gravity": {"value": 9.9}}, "gravity.value"),
        ({"gravity": {"value": 9.7}}, "gravity.value"),
        ({"unit": {**demo_like()["unit"], "output_unit": "a;b<c>"}}, "unit.output_unit"),
        ({"checks": {"p_invalid": 1.5}}, "checks.p_invalid"),
    ],
)
def test_certificate_inputs_out_of_range_are_one_line(tmp_path, capsys, over, key):
    cfg = demo_like(**over)
    p = tmp_path / "c.yaml"
    p.write_text(yaml.safe_dump(cfg, allow_unicode=True))
    assert main(["validate", str(p)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and key in err[0], err


def test_the_specifications_source_is_stated_and_text_is_not_a_tolerance(tmp_path, capsys):
    """tolerances.source names the specification on the certificate (and in
    calibration.json); text where a tolerance belongs is a one-line error naming the key."""
    from mcal.report.certificate import context

    tol = {**demo_like()["tolerances"], "source": "data sheet ACC-7 rev. B, table 3"}
    cfg = demo_like(tolerances=tol)
    frame, _ = simulate_units(cfg, 1, 47)
    r = calibrate(cfg, frame, attribution=False)
    assert r.file.specification == "data sheet ACC-7 rev. B, table 3"
    assert r.units[0].coefficients["k0_x"].tolerance  # the tolerances still apply
    assert context(r.units[0], r.file)["file"].specification.startswith("data sheet")
    bad = demo_like(tolerances={"k0": "tight"})
    p = tmp_path / "c.yaml"
    p.write_text(yaml.safe_dump(bad))
    assert main(["validate", str(p)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "tolerances" in err[0] and "k0" in err[0], err


def test_no_u_is_reported_below_the_laboratorys_cmc(tmp_path, capsys):
    """lab.cmc (ILAC-P14 §5.2): a coefficient whose computed U is below the CMC reports the
    CMC, marked so, and the decision and TUR use it; one above it is unchanged; a CMC that
    is not a positive number is one line, and --lab cannot set it."""
    cfg = demo_like()
    frame, _ = simulate_units(cfg, 1, 48)
    plain = calibrate(cfg, frame, attribution=False).units[0]
    U_e = plain.coefficients["E_xy"].U
    floored = calibrate(
        {**cfg, "lab": {**cfg.get("lab", {}), "cmc": {"E": 2 * U_e, "k0_x": 1e-12}}},
        frame,
        attribution=False,
    )
    u = floored.units[0]
    assert floored.file.cmc == {"E": 2 * U_e, "k0_x": 1e-12}
    e = u.coefficients["E_xy"]
    assert e.U == pytest.approx(2 * U_e) and e.cmc_floor
    assert e.tur == pytest.approx(plain.coefficients["E_xy"].tur / 2)
    k = u.coefficients["k0_x"]  # a CMC below the computed U changes nothing
    assert k.U == plain.coefficients["k0_x"].U and not k.cmc_floor
    bad = demo_like(lab={"cmc": {"E": -1e-5}})
    p = tmp_path / "c.yaml"
    p.write_text(yaml.safe_dump(bad))
    assert main(["validate", str(p)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "lab.cmc" in err[0], err
    good = tmp_path / "g.yaml"
    good.write_text(yaml.safe_dump(cfg))
    raw = tmp_path / "raw.csv"
    frame.to_csv(raw, index=False)
    argv = ["calibrate", str(good), "--raw", str(raw), "-o", str(tmp_path / "o"), "--lab"]
    assert main([*argv, "cmc=1e-5"]) == 1
    assert "set lab.cmc in the config" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_each_budget_line_names_its_reference_standard_and_the_certificate_its_traceability():
    """Issue 24 item 2: every Type B line names the standard it rests on, with the numbers the
    config gives it ("turntable T-01, calibration certificate TT-0142: angle-setting error
    u = 30″"), the local g with its source, the levelling's table and spec; the traceability
    statement is the lab's words and those references; what the lab has not stated is named
    as not stated, never left out."""
    from mcal.report.certificate import render_certificate

    cfg = yaml.safe_load(open("configs/demo.yaml"))
    cfg["gravity"] = {"value": 9.81234, "u": 2e-4, "source": "absolute gravimeter AG-7, 2026"}
    cfg["turntable"] = {
        "position_error": {"dist": "normal", "sigma": 30},
        "orthogonality": {"inner_middle": 20},
        "wobble": {"dist": "uniform", "low": -10, "high": 10},
        "certificate": "TT-0142 (Rotary Labs)",
    }
    cfg.setdefault("lab", {}).update(
        {"turntable": "T-01", "station": "DAQ-3", "traceability": "Angles to NMI X"}
    )
    cfg["calibration"] = {"tilt": "budget"}
    r = calibrate(cfg, "configs/demo-station.csv", attribution=False)
    unit = r.units[0]
    refs = {b.short: b.reference for b in unit.budget}
    table = "turntable T-01, calibration certificate TT-0142 (Rotary Labs)"
    assert refs["table: set"] == f"{table}: angle-setting error u = 30″"
    assert refs["table: wobble"] == f"{table}: axis wobble u = {20 / math.sqrt(12):.3g}″"
    assert refs["table: ortho"] == (
        f"{table}: non-orthogonality inner-middle 20″ (fixed), middle-outer 0″ (fixed)"
    )
    assert refs["gravity"] == (
        "local gravity g = 9.81234 m/s², u = 0.0002 m/s², from absolute gravimeter AG-7, 2026"
    )
    assert refs["tilt: levelling"].startswith(f"{table}: levelled to ±")
    assert "test station DAQ-3" in refs["noise: residuals"]
    trace = r.file.traceability
    assert trace.startswith("Angles to NMI X. Reference standards of the budget: g = the local")
    for short in ("table: set", "table: wobble", "table: ortho", "gravity", "tilt: levelling"):
        assert refs[short] in trace, short
    html = render_certificate(unit, r.file)
    assert html.count("Reference: ") == len(unit.budget)
    assert "TT-0142 (Rotary Labs): angle-setting error u = 30″" in html

    bare = yaml.safe_load(open("configs/demo.yaml"))
    bare["turntable"] = {"position_error": 5}
    bare.pop("lab", None)
    b = calibrate(bare, "configs/demo-station.csv", attribution=False)
    ref = {x.short: x.reference for x in b.units[0].budget}["table: set"]
    assert ref == (
        "turntable not identified (lab.turntable), calibration certificate not stated "
        "(turntable.certificate): angle-setting error 5″ (fixed)"
    )
    assert b.file.traceability.startswith(
        "Not stated by the laboratory (lab.traceability). Reference standards of the budget: "
        "g = the standard acceleration of gravity, 9.80665 m/s² (defined)"
    )


@pytest.mark.parametrize(
    ("rule", "value", "statement", "words"),
    [
        ("simple", 0.00049, "accept", "Pass: 0.000490 ± 0.000020 g; the measured value lies "
         "within the acceptance limits AL = TL (-0.000500 to 0.000500), simple acceptance "
         "(§4.2.1); p_c {pc}, a specific false-accept risk {risk}."),
        ("simple", 0.0005, "accept", "Pass: 0.000500 ± 0.000020 g; the measured value lies "
         "within the acceptance limits AL = TL (-0.000500 to 0.000500), simple acceptance "
         "(§4.2.1); p_c {pc}, a specific false-accept risk {risk}."),  # on the limit: 50 %
        ("simple", 0.005, "reject", "Fail: 0.005000 ± 0.000020 g; the measured value lies "
         "outside the acceptance limits AL = TL (-0.000500 to 0.000500), simple acceptance "
         "(§4.2.1); p_c {pc}."),  # 450 U beyond the limit: p_c < 0.01 %, never "0.00 %"
        ("simple", 0.00051, "reject", "Fail: 0.000510 ± 0.000020 g; the measured value lies "
         "outside the acceptance limits AL = TL (-0.000500 to 0.000500), simple acceptance "
         "(§4.2.1); p_c {pc}."),
        ("guarded", 0.00047, "accept", "Pass: 0.000470 ± 0.000020 g; acceptance based on guard "
         "band: the measured value lies within the acceptance limits AL = TL ∓ w (-0.000480 to "
         "0.000480, w = 0.000020) (§4.2.2); p_c {pc}."),
        ("non-binary", 0.00049, "conditional pass", "Conditional pass: 0.000490 ± 0.000020 g; "
         "the measured value lies within the tolerance limits (-0.000500 to 0.000500) but in "
         "the guard band, outside AL = TL ∓ w (-0.000480 to 0.000480, w = 0.000020) (§4.2.3); "
         "p_c {pc}."),
        ("non-binary", 0.00051, "conditional fail", "Conditional fail: 0.000510 ± 0.000020 g; "
         "the measured value lies outside the tolerance limits (-0.000500 to 0.000500) by at "
         "most the guard band w = 0.000020 (§4.2.3); p_c {pc}."),
        ("non-binary", 0.00053, "fail", "Fail: 0.000530 ± 0.000020 g; the measured value lies "
         "outside the tolerance limits (-0.000500 to 0.000500) by more than the guard band "
         "w = 0.000020 (§4.2.3); p_c {pc}."),
    ],
)  # fmt: skip
def test_each_coefficients_statement_reads_as_ilac_g8_words_it(rule, value, statement, words):
    """Issue 24 item 5: one coefficient's statement in ILAC-G8:09/2019 §4.2's words, generated
    from its numbers, just inside and just outside each limit (a k0 tolerance ±5e-4 g, U = 2e-5
    and w = U): the limits printed to U's decimal place, p_c and, for a simple pass, the
    specific false-accept risk 1 − p_c (p_c from a normal here, u = U/2)."""
    from scipy import stats

    from mcal.analysis.calibration.results import CoefficientResult
    from mcal.report import format as fmt
    from mcal.report.certificate import conformity_words

    U, lo, hi = 2e-5, -5e-4, 5e-4
    w = 0.0 if rule == "simple" else U
    pc = float(stats.norm.cdf(hi, value, U / 2) - stats.norm.cdf(lo, value, U / 2))
    c = CoefficientResult(
        value=value, unit="g", u=U / 2, dof_eff=None, k=2.0, U=U, least_squares=value,
        lower=lo, upper=hi, tolerance="±5e-4 g", w=w, statement=statement, p_c=pc,
    )  # fmt: skip
    risk = fmt.bounded_relation(1 - pc).replace("= ", "of ").replace("< ", "below ")
    expected = words.format(pc=fmt.bounded_relation(pc), risk=risk)
    if value == 0.0005:  # exactly on the limit: p_c is one half, and so is the risk
        assert "p_c = 50.00 %" in expected and "risk of 50.00 %" in expected
    if value == 0.005:
        assert "p_c < 0.01 %" in expected
    assert conformity_words(c, rule) == expected
    assert conformity_words(c.model_copy(update={"statement": None}), rule) is None


def test_the_certificate_lists_every_iso_17025_item_and_names_the_missing_ones():
    """Issue 24 item 10: every item of ISO/IEC 17025:2017 §7.8.2.1 (a-p) and §7.8.4.1 (a-f)
    appears in the certificate's contents annex with where it is; an item whose lab-section
    entry is missing reads "not stated (lab.<key>)", and stating it removes that."""
    import string

    from mcal.report.certificate import CONTENTS, render_certificate

    clauses = [f"7.8.2.1 {c}" for c in string.ascii_lowercase[:16]]
    clauses += [f"7.8.4.1 {c}" for c in "abcdef"]
    assert [c[0] for c in CONTENTS] == clauses
    cfg = yaml.safe_load(open("configs/demo.yaml"))
    cfg.setdefault("lab", {}).pop("adjustment", None)
    r = calibrate(cfg, "configs/demo-station.csv", attribution=False)
    html = render_certificate(r.units[0], r.file)
    annex = html[html.index("Annex: contents per ISO/IEC 17025") :]
    for clause in clauses:
        assert f"<td>{clause}</td>" in annex, clause
    assert "not stated (lab.adjustment)" in annex
    r2 = calibrate(cfg, "configs/demo-station.csv", lab={"adjustment": "none"}, attribution=False)
    annex2 = render_certificate(r2.units[0], r2.file).split("Annex: contents")[1]
    assert "lab.adjustment" not in annex2


def test_the_batched_joint_fit_finds_the_per_unit_fits_minimum():
    """Issue 24 item 11: the joint (tilt + coefficients) fit batched across units by variable
    projection reaches the per-unit scipy fit's minimum: 200 twentyfour units (data from
    tests/forward.py, tilts N(0, 30″) and ten of them 100 times larger, noise 0.01) give a
    residual sum of squares never above the per-unit fit's beyond rounding (1e-10 relative: a
    residual Y − A M of outputs near 1000 carries about 1e-13 of rounding, a relative 1e-11 in
    the sum), tilts within 1e-4 of their standard uncertainty and the same covariance to
    1e-9."""
    from mcal.analysis.calibration import tilt as cal
    from mcal.physics.model import response_matrix

    sch = build_scheme("twentyfour")
    rng = np.random.default_rng(11)
    c0 = np.array([1e-3, 2e-3, -1e-3, 1000, 1001, 999, 0.02, -0.01, 0.015, 0.005, -0.02, 0.01])
    n = 200
    theta = rng.normal(0.0, 30.0, (n, 2))
    theta[:10] *= 100.0
    Y = np.stack([
        forward.outputs(c0, sch.codes, "level", (a * forward.ARCSEC, b * forward.ARCSEC, 0.0))
        for a, b in theta
    ]) + rng.normal(0.0, 0.01, (n, sch.n_positions, 3))  # fmt: skip
    M = np.einsum("qp,upi->uqi", sch.H, Y)
    start = cal.linear_tilt_start(sch, response_matrix(c0), Y - np.einsum("pq,uqi->upi", sch.A, M))
    c, th, cov, res, ok = cal.joint_fit_batch(sch.C, Y, start)
    assert ok.all()
    for u in range(n):
        c_u, th_u, cov_u, res_u = cal._joint_fit(sch, Y[u], np.ones(3), start[u])
        assert np.sum(res[u] ** 2) <= np.sum(res_u**2) * (1 + 1e-10)
        sd = np.sqrt(np.diag(cov_u))
        assert np.all(np.abs(th[u] - th_u) <= 1e-4 * sd[12:]), u
        assert np.all(np.abs(c[u] - c_u) <= 1e-4 * sd[:12]), u
        np.testing.assert_allclose(cov[u], cov_u, rtol=1e-9, atol=1e-9 * np.abs(cov_u).max())
    # and the tilts are the true ones within the noise (an independent check of both fits)
    sd_theta = np.sqrt(np.diagonal(cov, axis1=1, axis2=2)[:, 12:] * 0.01**2)
    assert np.mean(np.abs(th - theta) / sd_theta < 3) > 0.98


def test_the_certificates_attribution_line_never_prints_a_probability_as_a_certainty():
    """The cause line of a failed unit's certificate states P(table beyond its spec | data)
    and P(unit out of tolerance | data) as the verdict's words do: a Monte Carlo estimate near
    0 or 1 is written as its bound ('< 0.1 %'), never as '= 0.00 %' or '= 100.00 %' (it read
    so for the demo's ST-03, whose recommendation beside it said '< 0.1 %')."""
    from mcal.report.certificate import render_certificate

    r = calibrate("configs/demo.yaml", "configs/demo-station.csv")
    failed = [u for u in r.units if u.verdict is not None and u.verdict.withheld is None]
    assert failed  # ST-03: E_xy out of tolerance, attributed to the unit
    for u in failed:
        html = render_certificate(u, r.file)
        line = html[html.index("Cause of the failure") :].split("</p>")[0]
        p = u.verdict.p_tilt_beyond_spec
        assert "= 0.00 %" not in line and "= 100.00 %" not in line, line
        if p is not None and p < 1e-3:
            assert "P(table beyond its levelling spec | data) &lt; 0.1 %" in line, line


def test_the_table_sources_moments_are_drawn_once_per_command(monkeypatch):
    """The turntable and gravity sources' moments are a Monte Carlo each (0.14 s with a
    turntable section here): loading the config draws none (its meaning checks need none),
    and `mcal calibrate` with a failing unit attributed draws them once, for the certificate's
    budget and the attribution's likelihood alike (it drew them four times: the load, the
    levelling spec, the set-up and the attribution). The problem resolved with the set-up's
    moments is the one resolved from scratch."""
    import pickle

    import mcal.config.calibration as config_calibration
    from mcal.config.calibration import force_sources
    from mcal.config.inference import inference_problem

    calls = []
    real = config_calibration.table_sources

    def counting(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(config_calibration, "table_sources", counting)
    cfg = yaml.safe_load(open("configs/demo.yaml"))
    cfg["turntable"] = {"position_error": {"dist": "normal", "sigma": 30}}
    campaign = load_config(cfg)
    assert calls == []
    r = calibrate(campaign, "configs/demo-station.csv")
    assert [u.serial for u in r.units if u.verdict is not None] == ["ST-03"]  # attributed
    assert len(calls) == 1
    again = inference_problem(campaign, table=force_sources(campaign))
    assert pickle.dumps(again) == pickle.dumps(inference_problem(campaign))
