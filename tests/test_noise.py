"""The station's noise from time series (issue 25 item 4, in part): the Allan deviation
pooled over a unit's positions and the noise terms read from it (IEEE Std 952 conventions),
checked against the closed forms of synthetic white noise, flicker noise and rate random walk,
and carried into calibration.json and the certificate's checks.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from mcal.config import load_config, resolve
from mcal.io.allan import noise_terms, pooled_adev
from mcal.physics.coefficients import convert
from mcal.workflow import calibrate

from . import forward
from .test_calibrate import demo_like


def _white_plus_walk(rng, n, rate, N, K):
    """White noise of coefficient N (σ(τ) = N/√τ) plus a random walk of coefficient K
    (σ(τ) = K √(τ/3)) sampled at ``rate``: per-sample σ N √rate and walk steps K/√rate."""
    return N * math.sqrt(rate) * rng.standard_normal(n) + np.cumsum(
        K / math.sqrt(rate) * rng.standard_normal(n)
    )


def test_white_noise_gives_the_minus_half_slope_and_its_coefficient():
    """12 positions × 6000 samples at 100 Hz of white noise N = 0.01: σ(τ) = N/√τ at every
    octave τ to 3 % (each τ pools ≥ 12 × 6000/τ_samples overlapping estimates: at the longest,
    τ = 512 samples, about 12 × 11 independent intervals, a relative s.e. near 1/√264 = 6 %;
    3 % is checked on the first eight octaves, where there are 100 times more), N to 1 %, and
    the minimum not reached (white noise keeps falling: the dwell can only help)."""
    rng = np.random.default_rng(1)
    rate, N = 100.0, 0.01
    taus, adev = pooled_adev([_white_plus_walk(rng, 6000, rate, N, 0.0) for _ in range(12)], rate)
    np.testing.assert_allclose(adev[:8], N / np.sqrt(taus[:8]), rtol=0.03)
    t = noise_terms(taus, adev)
    assert t["white"] == pytest.approx(N, rel=0.01)
    assert not t["minimum_reached"] and t["rate_random_walk"] is None
    assert t["tau_min_s"] == taus[-1]


def _flicker(rng, n, rate, h):
    """Flicker (1/f) noise of one-sided PSD S(f) = h/f, by shaping white noise's spectrum
    (Kasdin 1995's frequency-domain method): |X(f)|² ∝ h/f, the f = 0 bin zeroed."""
    f = np.fft.rfftfreq(n, 1.0 / rate)
    spec = np.zeros(len(f), dtype=complex)
    white = rng.standard_normal(len(f) - 1) + 1j * rng.standard_normal(len(f) - 1)
    spec[1:] = white * np.sqrt(h / f[1:] * rate * n / 4.0)
    return np.fft.irfft(spec, n)


def test_flicker_noise_gives_the_flat_allan_deviation():
    """Flicker noise S(f) = h/f: the Allan deviation is flat, σ² = 2 ln 2 · h (IEEE Std 952,
    Annex C), at every octave τ from 0.04 to 20 s — within 5 % of the closed form (12 records
    of 2¹⁶ samples at 100 Hz: at 20 s about 12 × 32 independent intervals, a relative standard
    error near 1/√768 = 3.6 %; below 0.04 s the shaping's discrete spectrum bends the curve,
    beyond 20 s the record's length does) — and the slope of log σ against log τ over those
    octaves within ±0.05 of 0, against white noise's −½ and a random walk's +½."""
    rng = np.random.default_rng(7)
    rate, h = 100.0, 1e-4
    series = [_flicker(rng, 2**16, rate, h) for _ in range(12)]
    taus, adev = pooled_adev(series, rate)
    mid = (taus >= 0.04) & (taus <= 20.0)
    assert mid.sum() >= 8
    np.testing.assert_allclose(adev[mid], math.sqrt(2 * math.log(2) * h), rtol=0.05)
    slope = np.polyfit(np.log(taus[mid]), np.log(adev[mid]), 1)[0]
    assert abs(slope) < 0.05, slope


def test_white_noise_and_random_walk_give_the_minimum_at_the_closed_form_dwell():
    """N = 0.01, K = 3e-3: σ²(τ) = N²/τ + K²τ/3 is lowest at τ* = √3 N/K = 5.8 s; on the octave
    grid the minimum is at 6.4 s (the grid point nearest τ*, where the curve is 0.3 % above
    its minimum against 8 % at 3.2 and 12.8 s), the curve turns up after it, and K read from the
    last point (25.6 s, where the white part still adds N²/τ: K_est = √(K² + 3N²/τ²) = 1.003 K)
    is within 15 % (about 2.5 standard errors of an Allan estimate pooled over 12 × 15
    intervals)."""
    rng = np.random.default_rng(2)
    rate, N, K = 10.0, 0.01, 3e-3
    taus, adev = pooled_adev([_white_plus_walk(rng, 4000, rate, N, K) for _ in range(12)], rate)
    t = noise_terms(taus, adev)
    assert t["minimum_reached"]
    assert t["tau_min_s"] == pytest.approx(6.4)
    assert t["rate_random_walk"] == pytest.approx(K, rel=0.15)
    assert t["white"] == pytest.approx(N, rel=0.03)
    closed = np.sqrt(N**2 / taus + K**2 * taus / 3)
    np.testing.assert_allclose(adev, closed, rtol=0.2)


def test_a_time_series_file_carries_its_noise_to_calibration_json_and_the_checks():
    """Through mcal calibrate: each accelerometer's Allan noise in the unit's record, and one
    info line in its checks naming the recommended dwell or that the curve still falls."""
    cfg = demo_like()
    c = load_config(cfg)
    sch = resolve.scheme(c)
    y = forward.outputs(convert(resolve.nominal(c), c.spec.unit.form, "output"), sch.codes, "level")
    rng = np.random.default_rng(3)
    rows = []
    n, rate = 256, 10.0
    for p in range(sch.n_positions):
        x = y[p] + np.column_stack([_white_plus_walk(rng, n, rate, 0.01, 0.0) for _ in range(3)])
        rows += [
            {"unit": "TS", "position": p + 1, "t": 100 * p + k / rate,
             "out_x": x[k, 0], "out_y": x[k, 1], "out_z": x[k, 2]}
            for k in range(n)
        ]  # fmt: skip
    r = calibrate(cfg, pd.DataFrame(rows), attribution=False)
    u = r.units[0]
    assert set(u.noise) == {"x", "y", "z"}
    assert u.noise["x"].white == pytest.approx(0.01, rel=0.1)
    info = next(c for c in u.checks if c.kind == "noise")
    assert (
        info.severity == "info" and "x: white" in info.message and "still falling" in info.message
    )
    per_position = calibrate(cfg, pd.DataFrame(rows).groupby(["unit", "position"], as_index=False)
                             [["out_x", "out_y", "out_z"]].mean(), attribution=False)  # fmt: skip
    assert per_position.units[0].noise is None
    # the certificate and the fleet summary draw the Allan deviation of a time-series unit,
    # and only of one (the per-position unit has no curve to draw)
    from mcal.report.certificate import render_certificate, summary_context

    caption = "Allan deviation of each accelerometer's time series, pooled over the positions"
    assert caption in render_certificate(u, r.file)
    assert caption not in render_certificate(per_position.units[0], per_position.file)
    assert summary_context(r.file, r.units, resolve.limits(r.campaign))["adev"].startswith(
        "data:image/svg+xml;base64,"
    )
    assert (
        summary_context(r.file, r.units, resolve.limits(r.campaign))["adev_units"] == 1
        and summary_context(
            per_position.file, per_position.units, resolve.limits(per_position.campaign)
        )["adev"]
        is None
    )
