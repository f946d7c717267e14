"""Temperature (issue 25 item 5): a calibration at several temperatures gives the temperature
coefficients of bias and scale factor with their U and the values at a reference temperature;
the linear or quadratic model is chosen by an F-test; a run whose temperatures spread beyond
``checks.temperature_span`` is named. Data from the definitions (tests/forward.py), apart from
mcal's estimator.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from mcal.analysis.calibration.temperature import QUADRATIC_P, fit_temperature
from mcal.config import load_config, resolve
from mcal.errors import InputError
from mcal.physics.coefficients import convert
from mcal.workflow import calibrate

from . import forward
from .test_calibrate import coverage_band, demo_like

#: The unit's temperature coefficients (normalised form): k0 [g/°C] and k1 [relative /°C].
SLOPE_K0 = np.array([2e-6, -1e-6, 5e-7])
SLOPE_K1 = np.array([3e-5, -2e-5, 1e-5])
TEMPS = (5.0, 25.0, 45.0, 65.0)


def _runs(n_items: int, seed: int, temps=TEMPS, curve=0.0, jitter=0.05, cfg=None) -> pd.DataFrame:
    """n items, each calibrated at ``temps`` (the rows of one serial, the scheme repeated):
    k0(T) = k0 + a (T − 25) + curve (T − 25)², k1(T) = k1 (1 + b (T − 25)), tilt N(0, 5″),
    white noise 0.01, each position's temperature T + N(0, jitter)."""
    c = load_config(cfg or demo_like())
    nominal = np.array(resolve.nominal(c), dtype=float)
    rng = np.random.default_rng(seed)
    codes = resolve.scheme(c).codes
    rows = []
    for k in range(n_items):
        for T in temps:
            v = nominal.copy()
            v[0:3] += SLOPE_K0 * (T - 25) + curve * (T - 25) ** 2
            v[3:6] *= 1 + SLOPE_K1 * (T - 25)
            a, b = rng.normal(0.0, 5.0, 2) * forward.ARCSEC
            y = forward.outputs(convert(v, c.spec.unit.form, "output"), codes, "level", (a, b, 0.0))
            y = y + rng.normal(0.0, 0.01, y.shape)
            t = T + rng.normal(0.0, jitter, len(codes))
            rows += [{"unit": f"U{k:03d}", "position": p + 1, "out_x": y[p, 0],
                      "out_y": y[p, 1], "out_z": y[p, 2], "temperature": t[p]}
                     for p in range(len(codes))]  # fmt: skip
    return pd.DataFrame(rows)


def test_the_fit_recovers_exact_lines_and_curves_and_the_f_test_keeps_its_level():
    """Noise-free: a line and a parabola come back exactly (1e-12), the parabola as
    quadratic with 5 temperatures, and with 3 the model is linear and says why. With noise of
    known u on a true line, the F-test picks the quadratic for a fraction of 2000 series
    inside the 3.5σ binomial band of its level 0.05."""
    T = np.array([0.0, 20.0, 40.0, 60.0, 80.0])
    u = np.full(5, 1e-3)
    f = fit_temperature(T, 1.0 + 0.01 * (T - 40), u, 40.0)
    assert f.order == 1 and f.params == pytest.approx([1.0, 0.01], abs=1e-12)
    g = fit_temperature(T, 1.0 + 0.01 * (T - 40) + 1e-4 * (T - 40) ** 2, u, 40.0)
    assert g.order == 2 and g.params == pytest.approx([1.0, 0.01, 1e-4], abs=1e-12)
    h = fit_temperature(T[:3], 1.0 + 1e-4 * T[:3] ** 2, u[:3], 20.0)
    assert h.order == 1 and h.p_quadratic is None and "no degree of freedom" in h.reason
    rng = np.random.default_rng(1)
    chosen = [fit_temperature(T, 0.01 * T + rng.normal(0, 1e-3, 5), u, 40.0).order == 2
              for _ in range(2000)]  # fmt: skip
    lo, hi = coverage_band(QUADRATIC_P, 2000)
    assert lo <= np.mean(chosen) <= hi


def test_a_calibration_at_four_temperatures_recovers_the_coefficients_within_u():
    """300 units, each at 5, 25, 45 and 65 °C in one file: runs named <serial>@<T>C, each
    certified on its own; each unit's temperature model (reference 25 °C) holds the true
    slopes of k0 and k1 and the values at 25 °C within U for a fraction inside the 3.5σ
    binomial band of 95.45 % (normal k: the runs' u as known)."""
    cfg = demo_like(calibration={"reference_temperature": 25.0, "attribution": False,
                                 "levelling_samples": 4000})  # fmt: skip
    n = 300
    r = calibrate(cfg, _runs(n, seed=2, cfg=cfg), attribution=False)
    assert len(r.units) == 4 * n
    assert r.units[0].serial == "U000@5.0C" and r.units[0].item == "U000"
    model = r.file.temperature["U000"]
    assert list(model.runs) == ["U000@5.0C", "U000@25.0C", "U000@45.0C", "U000@65.0C"]
    assert model.reference_c == 25.0
    c = load_config(cfg)
    truth = {**{f"k0_{a}": (resolve.nominal(c)[i], SLOPE_K0[i]) for i, a in enumerate("xyz")},
             **{f"k1_{a}": (resolve.nominal(c)[3 + i], resolve.nominal(c)[3 + i] * SLOPE_K1[i])
                for i, a in enumerate("xyz")}}  # fmt: skip
    lo, hi = coverage_band(r.file.coverage_probability, n)
    for name, (at, slope) in truth.items():
        fits = [r.file.temperature[f"U{k:03d}"].coefficients[name] for k in range(n)]
        assert all(f.order in (1, 2) for f in fits)
        # the slope at T_ref, whichever order the F-test chose (the truth has no curvature)
        inside_slope = np.mean([abs(f.slope - slope) <= f.U_slope for f in fits])
        inside_at = np.mean([abs(f.at_reference - at) <= f.U_at_reference for f in fits])
        assert lo <= inside_at <= hi, (name, inside_at)
        assert lo <= inside_slope <= hi, (name, inside_slope)


def test_a_quadratic_temperature_dependence_is_chosen_and_a_spread_run_named(tmp_path):
    """k0 bending by 4e-8 g/°C² over 5-65 °C: the F-test chooses the quadratic for k0 and the
    quadratic's U holds the truth; with checks.temperature_span 0.5 °C and one position 2 °C
    off its run, that run's warning names the position. The certificate has the model's table
    and figure."""
    from pypdf import PdfReader

    from mcal.cli import main

    cfg = demo_like(checks={"temperature_span": 0.5},
                    calibration={"reference_temperature": 25.0, "attribution": False,
                                 "levelling_samples": 4000})  # fmt: skip
    frame = _runs(1, seed=3, temps=(5.0, 20.0, 35.0, 50.0, 65.0), curve=4e-8, jitter=0.01, cfg=cfg)
    frame.loc[5, "temperature"] += 2.0  # position 6 of the first run
    r = calibrate(cfg, frame, attribution=False)
    k0 = r.file.temperature["U000"].coefficients["k0_x"]
    assert k0.order == 2 and abs(k0.quadratic - 4e-8) <= k0.k * k0.u_quadratic
    warn = [ch for ch in r.units[0].checks if ch.kind == "temperature"][0]
    assert warn.severity == "warning" and "positions 6 (" in warn.message
    info = [ch for ch in r.units[1].checks if ch.kind == "temperature"][0]
    assert info.severity == "info" and "within checks.temperature_span 0.5 °C" in info.message
    import yaml

    (tmp_path / "c.yaml").write_text(yaml.safe_dump(cfg))
    frame.to_csv(tmp_path / "raw.csv", index=False, float_format="%.17g")
    argv = ["calibrate", str(tmp_path / "c.yaml"), "--raw", str(tmp_path / "raw.csv")]
    assert main([*argv, "-o", str(tmp_path / "o")]) == 0
    from mcal.specbase import file_stem

    pdf = PdfReader(tmp_path / "o" / f"certificate_{file_stem(r.units[1].serial)}.pdf")
    text = "".join(p.extract_text() for p in pdf.pages)
    assert "calibrated with the same scheme at several temperatures" in text


def test_bad_temperature_input_is_one_line():
    """A temperature that is not a number names its line and column; a position repeated
    without a temperature column is listed twice; runs at one temperature are refused."""
    cfg = demo_like()
    frame = _runs(1, seed=4, temps=(25.0,))
    bad = frame.copy()
    bad["temperature"] = bad["temperature"].astype(object)
    bad.loc[3, "temperature"] = "warm"
    with pytest.raises(InputError, match=r"line 5, column temperature: 'warm'"):
        calibrate(cfg, bad, attribution=False)
    twice = pd.concat([frame, frame]).drop(columns="temperature")
    with pytest.raises(InputError, match="is listed twice .* needs the temperature column"):
        calibrate(cfg, twice, attribution=False)
    with pytest.raises(InputError, match=r"runs 1 and 2 are both at 25.0 °C"):
        calibrate(cfg, pd.concat([frame, frame]), attribution=False)
    assert math.isfinite(frame["temperature"].mean())


def test_a_certificate_task_carries_its_unit_and_its_runs_only(monkeypatch):
    """``mcal calibrate`` sends each certificate's worker the unit and the other runs of its
    item, not the whole file (pickled once per certificate, that was quadratic in the fleet).
    The certificate is the same page for page: its HTML from the slim file equals the one from
    the full file (the issue time fixed).
    """
    from mcal.report import certificate

    monkeypatch.setattr(certificate, "issued_now", lambda: "2026-12-24 00:00 UTC")
    cfg = demo_like(calibration={"reference_temperature": 25.0, "attribution": False,
                                 "levelling_samples": 2000})  # fmt: skip
    r = calibrate(cfg, _runs(2, seed=4, cfg=cfg), attribution=False)
    assert len(r.file.units) == 2 * len(TEMPS)
    unit = r.units[1]
    slim = certificate.unit_file(unit, r.file)
    assert sorted(slim.units) == sorted(r.file.temperature[unit.item].runs)
    assert len(slim.units) == len(TEMPS)
    full_html = certificate.render_certificate(unit, r.file)
    assert "several temperatures" in full_html
    assert certificate.render_certificate(unit, slim) == full_html
