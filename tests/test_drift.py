"""A linear bias drift over the test (``calibration.drift``, issue 25 item 4): estimated beside
the reported fit with its significance and its effect on each coefficient, or corrected with
the coefficients and reported with its U. The data are written from the definitions
(tests/forward.py and a drift of a few lines here), apart from mcal's estimator.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from mcal.config import load_config, resolve
from mcal.config.calibration import calibration_setup
from mcal.errors import ConfigError
from mcal.physics.coefficients import COEFFICIENTS, convert
from mcal.physics.schemes import build_scheme
from mcal.workflow import calibrate

from . import forward
from .conftest import normal_tilt
from .test_calibrate import coverage_band, demo_like, variance_ratio

#: twelve-90 with its first position repeated at the end: what separates a drift best.
CODES = [*build_scheme("twelve-90").codes, build_scheme("twelve-90").codes[0]]
#: The drift of each accelerometer [output per position step].
DRIFT = np.array([0.004, -0.003, 0.002])


def _config(drift: str, **calibration) -> dict:
    return demo_like(
        scheme=CODES,
        tilt=normal_tilt("level", 1),
        calibration={"tilt": "budget", "noise": "model", "levelling_samples": 4000,
                     "drift": drift, "attribution": False, **calibration},
    )  # fmt: skip


def _station(n: int, seed: int, drift=DRIFT) -> pd.DataFrame:
    """n units on CODES: forward.outputs with tilt N(0, 1″) in α and β, white noise 0.01, and
    out_i += drift_i × (p − (P − 1)/2) at the p-th position of the scheme's order."""
    c = load_config(_config("off"))
    truth = convert(resolve.nominal(c), c.spec.unit.form, "output")
    rng = np.random.default_rng(seed)
    P = len(CODES)
    step = np.arange(P) - (P - 1) / 2
    rows = []
    for u in range(n):
        a, b = rng.normal(0.0, 1.0, 2) * forward.ARCSEC
        y = forward.outputs(truth, CODES, "level", (a, b, 0.0)) + np.outer(step, drift)
        y = y + rng.normal(0.0, 0.01, y.shape)
        rows += [{"unit": f"U{u:03d}", "position": p + 1, "out_x": y[p, 0], "out_y": y[p, 1],
                  "out_z": y[p, 2]} for p in range(P)]  # fmt: skip
    return pd.DataFrame(rows)


def _values(r, names=COEFFICIENTS):
    return np.array([[x.coefficients[k].value for k in names] for x in r.units])


def test_a_corrected_drift_is_recovered_and_the_coefficients_cover_the_truth():
    """drift: correct on 500 units: the coefficients and the three drifts (g per position,
    drift/k1) within U for a fraction in the 3.5σ binomial band of 95.45 %, the mean squared
    error against u² 1 within 4 standard errors (a u 10 % wrong fails it on the same data);
    the plain fit of the same data (drift: off) keeps the drift's least-squares image in x's
    coefficients (numpy's regression of the drift on [1, f] over the positions), within 4 s.e.
    """
    n = 500
    frame = _station(n, seed=3)
    cfg = _config("correct")
    c = load_config(cfg)
    r = calibrate(cfg, frame, attribution=False)
    drifts = ["drift_x", "drift_y", "drift_z"]
    assert list(r.units[0].terms) == drifts
    assert r.units[0].terms["drift_x"].unit == "g/position"
    assert r.units[0].residuals.dof == len(CODES) - 5
    truth = np.concatenate([resolve.nominal(c), DRIFT / 1000.0])  # k1 = 1000 output/g
    value = np.array([[*[x.coefficients[k].value for k in COEFFICIENTS],
                       *[x.terms[k].value for k in drifts]] for x in r.units])  # fmt: skip
    U = np.array([[*[x.coefficients[k].U for k in COEFFICIENTS],
                   *[x.terms[k].U for k in drifts]] for x in r.units])  # fmt: skip
    u = np.array([[*[x.coefficients[k].u for k in COEFFICIENTS],
                   *[x.terms[k].u for k in drifts]] for x in r.units])  # fmt: skip
    lo, hi = coverage_band(r.file.coverage_probability, n)
    per = (np.abs(value - truth) <= U).mean(axis=0)
    assert np.all((per >= lo) & (per <= hi)), per
    ratio, se = variance_ratio(value - truth, u)
    assert abs(ratio - 1) <= 4 * se, (ratio, se)
    for wrong in (0.9, 1.1):
        rw, sw = variance_ratio(value - truth, wrong * u)
        assert abs(rw - 1) > 4 * sw, (wrong, rw, sw)
    plain = calibrate(_config("off"), frame, attribution=False)
    err = _values(plain) - resolve.nominal(c)
    f = np.array([forward.position_matrix(code)[2] for code in CODES])
    step = np.arange(len(CODES)) - (len(CODES) - 1) / 2
    image = np.linalg.lstsq(np.column_stack([np.ones(len(f)), f]), step, rcond=None)[0]
    # x's drift into k0_x [g], k1_x [output/g], E_xy and E_xz [rad] (normalised: ÷ k1 = 1000)
    bias = DRIFT[0] * image * np.array([1e-3, 1.0, 1e-3, 1e-3])
    idx = [COEFFICIENTS.index(n) for n in ("k0_x", "k1_x", "E_xy", "E_xz")]
    s = err[:, idx].std(axis=0, ddof=1) / math.sqrt(n)
    big = np.abs(bias) > 10 * s
    assert big.any()  # a bias the test can see
    assert np.all(np.abs(err[:, idx].mean(axis=0) - bias) <= 4 * s), (err[:, idx].mean(0), bias)


def test_an_estimated_drift_is_tested_and_its_effect_named():
    """drift: estimate reports the plain fit and, per accelerometer, a "drift" check: a warning
    where the drift is significant (p < 0.001), with how far correcting it moves each of that
    accelerometer's coefficients — the difference of drift: correct and drift: off on the same
    units (a drift 4× the other test's), printed to 3 digits. Without drift the test's p-value
    is uniform: over 300 units × 3 accelerometers the fraction below 0.05 is in its 3.5σ
    binomial band."""
    frame = _station(3, seed=4, drift=4 * DRIFT)
    est = calibrate(_config("estimate"), frame, attribution=False)
    off = calibrate(_config("off"), frame, attribution=False)
    cor = calibrate(_config("correct"), frame, attribution=False)
    np.testing.assert_array_equal(_values(est), _values(off))  # the reported fit is the plain
    assert est.units[0].terms is None
    checks = [ch for ch in est.units[0].checks if ch.kind == "drift"]
    assert [ch.axis for ch in checks] == ["x", "y", "z"]
    assert all(ch.severity == "warning" and ch.p_value < 1e-3 for ch in checks)
    shift = _values(cor)[0, 0] - _values(off)[0, 0]
    assert f"k0_x by {shift:+.3g}" in checks[0].message
    assert checks[0].message.endswith("calibrate with calibration.drift: correct")
    clean = calibrate(_config("estimate"), _station(300, seed=5, drift=np.zeros(3)))
    p = np.array([ch.p_value for x in clean.units for ch in x.checks if ch.kind == "drift"])
    assert len(p) == 900
    lo, hi = coverage_band(0.05, 900)
    assert lo <= (p < 0.05).mean() <= hi


def test_a_scheme_that_cannot_separate_a_drift_is_refused_in_one_line():
    """Four positions (x, y, z up and z down) fit the linear model exactly; with the drift the
    design is rank deficient: one line naming the key and what to do."""
    six = build_scheme("six")
    up = {tuple(np.round(six.U[p]).astype(int)): code for p, code in enumerate(six.codes)}
    codes = [up[(1, 0, 0)], up[(0, 1, 0)], up[(0, 0, 1)], up[(0, 0, -1)]]
    with pytest.raises(ConfigError, match=r"calibration.drift: scheme custom's 4 positions "
                       r"cannot separate a linear drift .* repeat the first position"):  # fmt: skip
        calibration_setup(load_config(_config("correct", noise="model") | {"scheme": codes}))
