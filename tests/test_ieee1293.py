"""The IEEE Std 1293 terms (issue 25, in part): the closed forms of a tumble's Fourier series,
the exact observability of the terms by a scheme, the tumble schemes, the engine's forward
model on both paths (the bias an unmodelled term leaves), the budget's "unmodelled" source,
and the one-line refusals.
"""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest
import yaml

from mcal.cli import main
from mcal.config import load_config, resolve
from mcal.engine.simulate import simulate
from mcal.physics.coefficients import COEFFICIENTS, convert
from mcal.physics.ieee1293 import TERMS, observability, term_outputs
from mcal.physics.positions import tumble_matrix
from mcal.physics.schemes import build_scheme
from mcal.workflow import calibrate

from . import forward


def _unit_outputs(c_out, C, values):
    """Noise-free outputs of a unit (output form) in positions C[P, 3, 3] on a level table:
    the linear part from tests/forward.py's response, the IEEE 1293 part from mcal's terms."""
    k0, K = forward.response(c_out)
    f = C[:, 2, :]  # u_p = C_pᵀ e_U
    lin = k0 + f @ K.T
    return lin + term_outputs(np.asarray(c_out[3:6], float), f[:, :, None], values)[:, :, 0]


def test_a_tumbles_fourier_series_carries_the_closed_forms():
    """A tumble about x by φ puts f_z = cos φ on accelerometer z (mcal's tumble_matrix, checked
    here against the direction cosines), so with k1 (cos φ + K2 cos²φ + K3 cos³φ + Koq |cos φ|
    cos φ): DC = k0 + k1 K2/2, cos φ: k1 (1 + 3K3/4) + (8/3π) k1 Koq, cos 2φ: k1 K2/2,
    cos 3φ: k1 K3/4 + (8/15π) k1 Koq — the trigonometric identities cos²φ = (1 + cos 2φ)/2,
    cos³φ = (3 cos φ + cos 3φ)/4 and the Fourier coefficients of |cos φ| cos φ (8/3π and 8/15π
    for the first and third harmonics). 36 points resolve the third harmonic; the
    DFT recovers each to 1e-12 (relative to k1), except Koq's whose series does not stop (its
    fifth and higher harmonics alias onto the third: to 1e-3 k1 Koq)."""
    N = 360
    phi = 2 * np.pi * np.arange(N) / N
    C = np.stack([tumble_matrix(0, np.rad2deg(p)) for p in phi])
    np.testing.assert_allclose(C[:, 2, :], np.column_stack([0 * phi, np.sin(phi), np.cos(phi)]),
                               atol=1e-15)  # fmt: skip
    c = np.array([1e-3, 2e-3, -1e-3, 1000, 1001, 999, 0.02, -0.01, 0.015, 0.005, -0.02, 0.01])
    K2, K3, Koq = 3e-4, -2e-4, 5e-4
    for values, harmonics, tol in (
        ({"K2_z": K2, "K3_z": K3}, {0: c[2] + c[5] * K2 / 2, 1: c[5] * (1 + 3 * K3 / 4),
                                    2: c[5] * K2 / 2, 3: c[5] * K3 / 4}, 1e-12 * c[5]),
        ({"Koq_z": Koq}, {1: c[5] * (1 + 8 / (3 * np.pi) * Koq),
                          3: c[5] * 8 / (15 * np.pi) * Koq}, 1e-6 * c[5] * Koq),
    ):  # fmt: skip
        u = _unit_outputs(c, C, values)[:, 2]
        F = np.fft.rfft(u) / N
        cosine = {0: F[0].real, **{h: 2 * F[h].real for h in range(1, 4)}}
        for h, want in harmonics.items():
            assert cosine[h] == pytest.approx(want, rel=0, abs=tol), (values, h)
        # sin φ carries E_zy (f_y = sin φ) and nothing else of these terms
        assert -2 * F[1].imag == pytest.approx(c[11], rel=1e-9)


def test_observability_of_the_seed_papers_scheme_and_of_the_tumbles():
    """Exact, from the design matrix. On xu2019: an unmodelled K2 goes into k0 at 1/3 (each
    axis is vertical in 4 of the 12 positions: mean f_i² = 1/3), K3 and Koq into k1 at 1
    (f³ = |f|f = f at ±1 g) — unidentified if fitted — and cross-coupling is 0 at every
    position (one axis vertical at a time). A 45° tumble cannot tell K3 and Koq from the
    scale factor (|sin| takes only 0, 0.707 and 1: three odd columns in a two-value space),
    a 30° tumble separates every term."""
    o = observability(build_scheme("xu2019"), list(TERMS))
    alias = {(a.term, a.coefficient): a.factor for a in o.aliases}
    for ax in "xyz":
        assert alias[(f"K2_{ax}", f"k0_{ax}")] == pytest.approx(1 / 3, rel=1e-12)
        assert alias[(f"K3_{ax}", f"k1_{ax}")] == pytest.approx(1.0, rel=1e-12)
        assert alias[(f"Koq_{ax}", f"k1_{ax}")] == pytest.approx(1.0, rel=1e-12)
        assert o.identified[f"K2_{ax}"] and not o.identified[f"K3_{ax}"]
        assert o.confounded[f"K3_{ax}"] == f"equals +1·f_{ax} at every position"
    assert all(not v for k, v in o.identified.items() if k.startswith("Kc_"))
    assert not [a for a in o.aliases if a.term.startswith("Kc_")]
    eight = observability(build_scheme("tumble-8"), list(TERMS))
    assert {k for k, v in eight.identified.items() if not v} == {
        f"{t}_{ax}" for t in ("K3", "Koq") for ax in "xyz"
    }
    assert all(observability(build_scheme("tumble-12"), list(TERMS)).identified.values())


def test_tumble_schemes_are_full_rank_and_named_by_their_angles():
    for n in (8, 12, 16, 24, 36):
        s = build_scheme(f"tumble-{n}")
        assert s.n_positions == 3 * n and s.codes[1] == f"TX{360 / n:g}"
        np.testing.assert_allclose(np.linalg.norm(s.U, axis=1), 1.0, rtol=1e-15)
        assert np.allclose([np.linalg.det(c) for c in s.C], 1.0)  # right-handed
    custom = build_scheme(["TX0", "TX90", "TY180", "UNW", "DNE", "NUE", "ENU", "ESD"])
    # about y the cyclic order is (y, z, x): f_z = sin φ, f_x = cos φ; at 180° x points down
    np.testing.assert_allclose(custom.U[2], [-1.0, 0.0, 0.0], atol=1e-15)


def _k2_config(**model) -> dict:
    return {
        "name": "k2", "seed": 3, "scheme": "xu2019",
        "tilt": {"convention": "level", "alpha": {"dist": "normal", "sigma": 5},
                 "beta": {"dist": "normal", "sigma": 5}},
        "noise": {"white": 0.01},
        "unit": {"form": "normalised", "k0": [2e-4, -1.5e-4, 1e-4], "k1": [1000, 1000, 1000]},
        "model": model,
        "monte_carlo": {"samples": 20000, "budget_samples": 20000},
        "output": {"samples": False},
    }  # fmt: skip


@pytest.mark.parametrize("path", ["fast", "full"])
def test_the_engine_simulates_the_terms_and_the_linear_fit_keeps_their_bias(path):
    """Both engine paths: K2_x = 1e-4 biases k0_x (normalised, g) by K2/3 and K3_y = 2e-4 biases
    k1_y by k1·K3 = 0.2 (xu2019, the observability's factors); the white noise's standard
    error of the mean error (u/√n, with u from the run) bounds the agreement at 4 s.e."""
    cfg = _k2_config(terms=["K2", "K3"], values={"K2_x": 1e-4, "K3_y": 2e-4})
    m = replace(resolve.engine_model(load_config(cfg)), path=path)
    r = simulate(m, 20000, 1, 0)
    se = r.errors.std / np.sqrt(20000)
    assert abs(r.errors.mean[0] - 1e-4 / 3) < 4 * se[0]
    assert abs(r.errors.mean[4] - 1000 * 2e-4) < 4 * se[4]
    base = simulate(replace(m, terms=()), 20000, 1, 0)
    assert abs(base.errors.mean[0]) < 4 * se[0] and abs(base.errors.mean[4]) < 4 * se[4]


def test_the_budget_names_the_bias_of_each_unmodelled_term(tmp_path):
    """mcal run's budget has one source per selected term ("unmodelled K2") whose mean effect
    is the closed-form bias, with no GUM u (a fixed property of the unit)."""
    cfg = _k2_config(terms=["K2", "cross_coupling"], values={"K2_x": 1e-4, "Kc_zx": 5e-4})
    p = tmp_path / "k2.yaml"
    p.write_text(yaml.safe_dump(cfg))
    assert main(["run", str(p), "-o", str(tmp_path / "out"), "--no-report"]) == 0
    r = json.loads((tmp_path / "out" / "summary.json").read_text())["results"][0]
    labels = {s["name"]: s["label"] for s in r["budget_sources"]}
    assert (
        labels["K2"] == "unmodelled K2" and labels["cross_coupling"] == "unmodelled cross-coupling"
    )
    k2 = r["coefficients"]["k0_x"]["budget"]["K2"]
    # the one-source run has K2 alone acting (no tilt, no noise): K2/3 to rounding
    assert k2["mean_mc"] == pytest.approx(1e-4 / 3, rel=1e-9)
    assert k2["u_first"] == 0.0
    # cross-coupling: one axis vertical at a time, no coefficient sees it on a level table,
    # and its one-source run has no tilt to load a second axis: 0 to rounding (1e-15 of the
    # outputs' 1 g scale)
    cc = max(abs(v["budget"]["cross_coupling"]["mean_mc"]) for v in r["coefficients"].values())
    assert cc < 1e-15


@pytest.mark.parametrize(
    ("argv_model", "needle"),
    [
        ({"terms": ["K2"], "values": {"K3_x": 1e-4}}, "values.K3_x: not a coefficient"),
        ({"terms": ["K4"]}, "model.terms"),
    ],
)  # fmt: skip
def test_bad_term_config_is_one_line(tmp_path, capsys, argv_model, needle):
    p = tmp_path / "bad.yaml"
    p.write_text(yaml.safe_dump(_k2_config(**argv_model)))
    assert main(["run", str(p), "-o", str(tmp_path / "o")]) == 1
    err = capsys.readouterr().err.strip()
    assert needle in err and "\n" not in err and not (tmp_path / "o").exists()


def test_calibrate_refuses_a_term_the_scheme_does_not_identify_and_schemes_tells_it(
    tmp_path, capsys
):
    """On the seed paper's twelve positions K3 equals the k1 regressor (a³ = a at ±1 g): mcal
    calibrate refuses it in one line naming the coefficient, where it goes (k1_x × 1) and the
    smallest named scheme that separates them; nothing is written."""
    p = tmp_path / "k3.yaml"
    p.write_text(yaml.safe_dump(_k2_config(terms=["K2", "K3"], values={"K2_x": 1e-4})))
    argv = ["calibrate", str(p), "--raw", "configs/demo-station.csv", "-o", str(tmp_path / "c")]
    assert main(argv) == 1
    err = capsys.readouterr().err.strip()
    assert err == (
        "mcal: error: model.terms: K3_x is not identified by scheme xu2019 (3 coefficients in "
        "all): it equals +1·f_x at every position, so its value goes into k1_x (× 1) in the linear "
        "fit; scheme tumble-8 separates them (mcal schemes --terms)"
    )
    assert not (tmp_path / "c").exists()
    assert main(["schemes", "--terms", "K2,K3"]) == 0
    out = capsys.readouterr().out
    assert "not identified: K3_x — equals +1·f_x at every position" in out
    assert "left out of the fit, K2_x goes into k0_x × 0.3333" in out
    assert main(["schemes", "--terms", "K9"]) == 1
    assert "--terms K9: unknown term" in capsys.readouterr().err


# --- mcal calibrate fits the terms ---------------------------------------------------------------

#: The terms of the fit tests, with the unit's values (IEEE 1293 units) and its linear part.
TERM_VALUES = {"K2_x": 2e-4, "K2_y": -1e-4, "K2_z": 5e-5, "K3_x": -1.5e-4, "K3_y": 1e-4,
               "K3_z": 0.0, "Kc_xy": 1e-4, "Kc_xz": -5e-5, "Kc_yx": 0.0, "Kc_yz": 8e-5,
               "Kc_zx": -1e-4, "Kc_zy": 3e-5}  # fmt: skip
TERMS_FITTED = ["K2", "K3", "cross_coupling"]


def _terms_config(scheme: str = "tumble-12", **over) -> dict:
    cfg = _k2_config(terms=TERMS_FITTED, values=TERM_VALUES)
    cfg.update(
        scheme=scheme,
        unit={"form": "normalised", "k0": [2e-4, -1.5e-4, 1e-4], "k1": [1000, 1001, 999],
              "E": {"xy": 2e-5, "xz": -1e-5, "yx": 1.5e-5, "yz": 5e-6, "zx": -2e-5, "zy": 1e-5}},
        tolerances={"k0": {"abs": 5e-4}, "k1": {"rel": 5e-4}, "E": {"abs": 1e-4}},
        tilt={"convention": "level", "alpha": {"dist": "normal", "sigma": 1},
              "beta": {"dist": "normal", "sigma": 1}},
        calibration={"levelling_samples": 4000, "attribution": False, "noise": "model"},
        decision={"uncertainty_samples": 2000},
    )  # fmt: skip
    cfg.update(over)
    return cfg


def _term_station(codes, c_out, values, n, seed, white=0.01, tilt_sigma=1.0) -> pd.DataFrame:
    """Station outputs of n units written from the definitions, apart from mcal's model: the
    linear part by tests/forward.py (level convention, tilt N(0, tilt_sigma″) in α and β),
    the IEEE 1293 part as k1_i (K2 f_i² + K3 f_i³ + Σ_j Kc_ij f_i f_j) of the same tilted
    force, white noise."""
    rng = np.random.default_rng(seed)
    k1 = np.asarray(c_out[3:6], float)
    up = np.array([0.0, 0.0, 1.0])
    rows = []
    for u in range(n):
        a, b = rng.normal(0.0, tilt_sigma, 2) * forward.ARCSEC
        y = forward.outputs(c_out, codes, "level", (a, b, 0.0))
        R = forward.tilt(a, b, 0.0)
        for p, code in enumerate(codes):
            f = forward.position_matrix(code).T @ R.T @ up
            for i, ax in enumerate("xyz"):
                extra = values.get(f"K2_{ax}", 0) * f[i] ** 2
                extra += values.get(f"K3_{ax}", 0) * f[i] ** 3
                extra += sum(values.get(f"Kc_{ax}{bx}", 0) * f[i] * f[j]
                             for j, bx in enumerate("xyz") if j != i)  # fmt: skip
                y[p, i] += k1[i] * extra
        y = y + rng.normal(0.0, white, y.shape)
        rows += [{"unit": f"U{u:03d}", "position": p + 1, "out_x": y[p, 0], "out_y": y[p, 1],
                  "out_z": y[p, 2]} for p in range(len(codes))]  # fmt: skip
    return pd.DataFrame(rows)


def test_calibrate_fits_the_terms_and_their_u_covers_the_truth():
    """tumble-12 (36 positions), K2, K3 and cross-coupling fitted with the twelve coefficients
    of 600 units (white noise 0.01 as the Type B noise model, tilt N(0, 1″) per angle from the
    config's tilt section, budgeted): every term coefficient is in
    IEEE 1293's units, |K̂ − K| ≤ U for a fraction in the 3.5σ binomial band of 95.45 % per
    coefficient (the twelve and the terms), and the mean squared error against u² is 1
    within 4 of its standard errors (which a u 10 % wrong fails, checked on the same data).
    Left out of the fit, the same units' k0_x carries the terms' least-squares image."""
    from .test_calibrate import coverage_band, variance_ratio

    cfg = _terms_config()
    c = load_config(cfg)
    truth_out = convert(resolve.nominal(c), c.spec.unit.form, "output")
    n = 600
    frame = _term_station(resolve.scheme(c).codes, truth_out, TERM_VALUES, n, seed=12)
    r = calibrate(cfg, frame, attribution=False)
    u0 = r.units[0]
    order = {"K2": 0, "K3": 1, "Kc": 2}  # term_names: per term, then per accelerometer
    assert list(u0.terms) == sorted(TERM_VALUES, key=lambda n: order[n[:2]])
    assert u0.terms["K2_x"].unit == "g/g²" and u0.terms["K3_x"].unit == "g/g³"
    assert u0.tilt.mode == "budget"
    assert any("IEEE 1293 terms" in ch.message for ch in u0.checks)  # why not joint
    assert r.units[0].residuals.dof == 36 - 4 - 4  # K2, K3 and two Kc per accelerometer
    truth = np.concatenate([resolve.nominal(c), [TERM_VALUES[k] for k in u0.terms]])
    allnames = list(COEFFICIENTS) + list(u0.terms)
    value = np.array([[x.coefficients[k].value for k in COEFFICIENTS]
                      + [x.terms[k].value for k in u0.terms] for x in r.units])  # fmt: skip
    U = np.array([[x.coefficients[k].U for k in COEFFICIENTS]
                  + [x.terms[k].U for k in u0.terms] for x in r.units])  # fmt: skip
    u = np.array([[x.coefficients[k].u for k in COEFFICIENTS]
                  + [x.terms[k].u for k in u0.terms] for x in r.units])  # fmt: skip
    inside = np.abs(value - truth) <= U
    lo, hi = coverage_band(r.file.coverage_probability, n)
    per = inside.mean(axis=0)
    assert np.all((per >= lo) & (per <= hi)), dict(zip(allnames, per, strict=True))
    ratio, se = variance_ratio(value - truth, u)
    assert abs(ratio - 1) <= 4 * se, (ratio, se)
    for wrong in (0.9, 1.1):
        r_wrong, se_wrong = variance_ratio(value - truth, wrong * u)
        assert abs(r_wrong - 1) > 4 * se_wrong, (wrong, r_wrong, se_wrong)
    # every budget line has the terms' u, and the combined u is their root sum of squares
    line = u0.budget
    assert all(set(b.u) == set(allnames) for b in line)
    combined = np.sqrt(sum(b.u["K2_x"] ** 2 for b in line if b.combined))
    assert combined == pytest.approx(u0.terms["K2_x"].u, rel=1e-6)  # correlated parts: none
    # The linear fit of the same data keeps the terms' least-squares image in k0_x (normalised,
    # g): the regression of x's term output on [1, f] over the positions (numpy, from the
    # forward model's forces), within 4 standard errors of the mean of 30 units (each misfit
    # starts the exchanged-position search over all 36 positions: 0.2 s a unit).
    lin_cfg = _terms_config(model={})
    lin_cfg["calibration"]["tilt"] = "budget"  # a joint tilt would absorb part of the terms
    lin = calibrate(lin_cfg, frame[frame.unit < "U030"], attribution=False)
    err0 = np.array([x.coefficients["k0_x"].value for x in lin.units]) - resolve.nominal(c)[0]
    f = np.array([forward.position_matrix(code)[2] for code in resolve.scheme(c).codes])
    v = TERM_VALUES
    term_x = f[:, 0] * (v["K2_x"] * f[:, 0] + v["K3_x"] * f[:, 0] ** 2 + v["Kc_xy"] * f[:, 1]
                        + v["Kc_xz"] * f[:, 2])  # fmt: skip
    alias = np.linalg.lstsq(np.column_stack([np.ones(len(f)), f]), term_x, rcond=None)[0][0]
    se0 = err0.std(ddof=1) / np.sqrt(len(err0))
    assert len(err0) == 30 and abs(alias) > 20 * se0  # a bias the test can see
    assert abs(err0.mean() - alias) <= 4 * se0, (err0.mean(), alias)


def test_the_fitted_terms_reach_the_certificate_and_the_files(tmp_path):
    """calibration.json holds each unit's terms (value, u, U in IEEE 1293's units) beside the
    coefficients; the certificate prints them in their own table without a statement; a
    failing unit is not attributed (attribution's model has no terms) and says so."""
    from pypdf import PdfReader

    cfg = _terms_config()
    cfg["calibration"]["attribution"] = True
    c = load_config(cfg)
    truth = convert(resolve.nominal(c), c.spec.unit.form, "output")
    truth[0] += 1.0  # k0_x 1 output unit (1e-3 g) off its nominal: beyond its ±5e-4 g
    frame = _term_station(resolve.scheme(c).codes, truth, TERM_VALUES, 2, 5)
    raw = tmp_path / "raw.csv"
    frame.to_csv(raw, index=False, float_format="%.17g")
    cp = tmp_path / "t.yaml"
    cp.write_text(yaml.safe_dump(cfg))
    assert main(["calibrate", str(cp), "--raw", str(raw), "-o", str(tmp_path / "o")]) == 0
    doc = json.loads((tmp_path / "o" / "calibration.json").read_text())
    t = doc["units"]["U000"]["terms"]["K2_x"]
    assert t["unit"] == "g/g²" and t["U"] > 0 and abs(t["value"] - 2e-4) <= t["U"]
    assert doc["units"]["U000"]["decision"]["failed"] == ["k0_x"]
    msgs = [ch["message"] for ch in doc["units"]["U000"]["checks"]]
    assert any(m.startswith("not attributed: attribution's model has the linear") for m in msgs)
    pdf = PdfReader(tmp_path / "o" / "certificate_U000.pdf")
    text = "".join(pg.extract_text() for pg in pdf.pages)
    assert "Terms fitted with the coefficients — the IEEE Std 1293 terms" in text
    assert "Kc_yz" in text


def test_design_names_the_terms_that_matter_and_the_schemes_that_separate_them(tmp_path):
    """mcal design: per scheme, the configured terms it identifies and the bias each leaves
    out of the fit (K3_y on xu2019: k1·K3 = 0.2 in k1_y, 40 % of a 5e-4 relative tolerance on
    k1 = 1000; K2_x: K2/3 in k0_x), and a lever naming the schemes that identify them all
    (tumble-12 of the study; the 45° tumble too, as Koq is not among the terms)."""
    cfg = _k2_config(terms=["K2", "K3"], values={"K2_x": 1e-4, "K3_y": 2e-4})
    cfg["tolerances"] = {"k0": {"abs": 1e-4}, "k1": {"rel": 5e-4}, "E": {"abs": 1e-4}}
    p = tmp_path / "k3.yaml"
    p.write_text(yaml.safe_dump(cfg))
    argv = ["design", str(p), "-o", str(tmp_path / "d"), "--samples", "2000", "--specs", "0,10"]
    assert main([*argv, "--schemes", "xu2019,tumble-12", "--no-report"]) == 0
    d = json.loads((tmp_path / "d" / "design.json").read_text())
    xu = d["schemes"]["xu2019"]["terms"]
    bias = {(b["term"], b["coefficient"]): b for b in xu["biases"]}
    assert bias[("K3_y", "k1_y")]["bias"] == pytest.approx(0.2, rel=1e-12)
    assert bias[("K3_y", "k1_y")]["share"] == pytest.approx(0.4, rel=1e-12)
    assert bias[("K2_x", "k0_x")]["bias"] == pytest.approx(1e-4 / 3, rel=1e-12)
    assert "K3_y" in xu["unidentified"] and "K2_x" in xu["identified"]
    assert set(d["schemes"]["tumble-12"]["terms"]["identified"]) >= {"K2_x", "K3_y"}
    lever = next(x for x in d["levers"] if x.startswith("the IEEE 1293 terms"))
    assert "K3_y moves k1_y by 0.2 (40 % of its tolerance half-width)" in lever
    assert "tumble-12" in lever and "tumble-8" in lever
