"""The uncertainty budget, the GUM validation, adaptive Monte Carlo and the turntable errors.

Oracles: explicit rotation-matrix products (scipy) for the gimbal model, closed forms (the
least-squares covariance, the gravity scale, a rotation about the vertical), the JCGM 101
§9.2 additive models with their exact distributions, and Monte Carlo standard errors
(relative s.e. of a standard deviation 1/√(2n)) for the Monte Carlo ones.
"""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest
import yaml
from scipy import integrate, optimize, stats
from scipy.spatial.transform import Rotation

from mcal.analysis.adaptive import adaptive_monte_carlo, batch_size
from mcal.analysis.budget import GumInputs, Inputs, budget, gum_validation, numerical_tolerance
from mcal.cli import main
from mcal.config import load_config, resolve
from mcal.engine.simulate import simulate, simulate_arrays
from mcal.physics import turntable as T
from mcal.physics.coefficients import COEFFICIENTS
from mcal.physics.positions import E_UP
from mcal.physics.rotations import rotation_soa
from mcal.physics.schemes import build_scheme
from mcal.workflow import run

from .conftest import base_config, normal_tilt

ARCSEC = math.pi / 648000.0
TABLE = {
    "position_error": {"dist": "normal", "sigma": 3},
    "orthogonality": {"inner_middle": 5, "middle_outer": {"dist": "normal", "sigma": 5}},
    "wobble": {"dist": "normal", "sigma": 1},
}


# --- the gimbal model --------------------------------------------------------------------------


@pytest.mark.parametrize("conv", ["level", "body"])
@pytest.mark.parametrize("scheme", ["twelve-90", "twentyfour"])
def test_turntable_forces_equal_explicit_rotation_products(conv, scheme):
    """f_p = (W Rz(o+ε_o) Ry(δ_mo) Rx(m+ε_m) Rz(δ_im) Ry(i+ε_i))ᵀ Rᵀ e_U (level) or
    Rᵀ Cᵀ e_U (body), times g_true/g, built matrix by matrix with scipy, to 1e-14.
    """
    sch = build_scheme(scheme)
    P, n = sch.n_positions, 4
    rng = np.random.default_rng(1)
    d = T.TableDraws(
        setting=rng.normal(0, 1e-3, (P, 3, n)),
        wobble=rng.normal(0, 1e-3, (P, 2, n)),
        orthogonality=rng.normal(0, 1e-3, (2, n)),
        gravity_scale=1 + rng.normal(0, 1e-5, n),
    )
    tilt = rng.normal(0, 1e-3, (3, n))
    R = rotation_soa(*tilt)
    f = T.forces(sch, R, conv, d)
    g = T.gimbal_angles(sch)

    def rot(axis, a):
        return Rotation.from_euler("xyz"[axis], a).as_matrix()

    for s in range(n):
        for p in range(P):
            e = d.setting[p, :, s]
            C = (
                rot(0, d.wobble[p, 0, s])
                @ rot(1, d.wobble[p, 1, s])
                @ rot(2, g[p, 0] + e[0])
                @ rot(1, d.orthogonality[0, s])
                @ rot(0, g[p, 1] + e[1])
                @ rot(2, d.orthogonality[1, s])
                @ rot(1, g[p, 2] + e[2])
            )
            Rs = R[:, :, s]
            ref = C.T @ Rs.T @ E_UP if conv == "level" else Rs.T @ C.T @ E_UP
            np.testing.assert_allclose(f[p, :, s], ref * d.gravity_scale[s], atol=1e-14)


def test_outer_axis_setting_error_does_nothing_on_a_level_table():
    """A rotation about level U leaves e_U alone: ε_o changes no specific force (exactly)."""
    sch = build_scheme("twentyfour")
    setting = np.zeros((sch.n_positions, 3, 2))
    setting[:, 0, :] = 1e-3
    f0 = T.forces(sch, np.eye(3)[:, :, None].repeat(2, 2), "level", T.TableDraws())
    f1 = T.forces(sch, np.eye(3)[:, :, None].repeat(2, 2), "level", T.TableDraws(setting=setting))
    np.testing.assert_allclose(f1, f0, atol=1e-16)


@pytest.mark.parametrize("conv", ["level", "body"])
def test_fast_and_full_paths_agree_with_turntable_errors(conv):
    cfg = base_config(
        scheme="twelve-90",
        noise={"white": 0.0},
        tilt={"convention": conv, "alpha": {"dist": "normal", "sigma": 5}, "beta": 0, "gamma": 0},
        turntable=TABLE,
        gravity={"value": 9.80665, "u": 2e-5},
    )
    m = resolve.engine_model(load_config(cfg))
    _, fast = simulate_arrays(replace(m, path="fast"), 2000, 3)
    _, full = simulate_arrays(replace(m, path="full"), 2000, 3)
    np.testing.assert_allclose(fast, full, rtol=0, atol=1e-13)


def test_gravity_scales_the_response_exactly():
    """Output form: k̂1 = k1·g_true/g and k̂0 = k0 (a scale of f); first-order sensitivity of
    k1_x to g_true/g is k1_x, u_first = k1_x·u(g)/g.
    """
    cfg = base_config(
        tilt={"convention": "body", "alpha": 0, "beta": 0, "gamma": 0},
        noise={"white": 1e-9},
        gravity={"value": 9.81, "u": 1e-3},
    )
    m = resolve.engine_model(load_config(cfg))
    true, est = simulate_arrays(m, 1000, 2)
    ratio = est[3] / true[3]
    assert np.all(np.abs(est[0] - true[0]) < 1e-8)
    # 1000 draws: relative s.e. of a standard deviation 1/√(2·999) = 2.2 %; 0.1 is 4.5 of them
    assert np.std(ratio - 1) == pytest.approx(1e-3 / 9.81, rel=0.1)
    b = budget(m, 20000, 1)
    g = b.coefficients["k1_x"].budget["gravity"]
    assert g.sensitivity == pytest.approx(1.0, rel=1e-8)  # k1_x = 1.0 in base_config
    assert g.u_first == pytest.approx(1e-3 / 9.81, rel=1e-8)


# --- the budget ----------------------------------------------------------------------------------


def test_budget_white_noise_term_is_the_closed_form_and_the_sum_checks():
    cfg = base_config(
        tilt=normal_tilt("body", 10),
        noise={"white": 1e-5},
        turntable=TABLE,
    )
    m = resolve.engine_model(load_config(cfg))
    n = 50_000
    b = budget(m, n, 4)
    S = build_scheme("xu2019").AtA_inv
    for name, q in (("k0_y", 0), ("k1_z", 3), ("E_xy", 2)):
        w = b.coefficients[name].budget["white"]
        assert w.u_first == pytest.approx(1e-5 * math.sqrt(S[q, q]), rel=1e-12)
        # the Monte Carlo u of the noise alone: within 4 relative standard errors 1/√(2n)
        assert w.u_mc == pytest.approx(w.u_first, rel=4 / math.sqrt(2 * n))
        assert w.u_second == 0.0
    for name in COEFFICIENTS:
        uc = b.coefficients[name].u_combined
        # linear, independent sources: the variances add up to the Monte Carlo s.e.
        assert abs(uc.interaction) < 6 / math.sqrt(n), name
        assert uc.mc == pytest.approx(uc.gum_second, rel=6 / math.sqrt(2 * n)), name


def test_scale_factor_is_second_order_in_the_body_convention_and_gum_fails_it():
    """Body convention, σ_tilt = 100″: k1's error is −k1(β² + γ²)/2 (first order only via
    the small misalignment E_xz); the
    second-order u equals the tilt-only Monte Carlo u (to 4 s.e.), and the GUM interval is
    not validated for k1 (one-sided distribution) while E (linear) is.
    """
    tilt = normal_tilt("body", 100, gamma={"dist": "normal", "sigma": 100})
    cfg = base_config(tilt=tilt, noise={"white": 1e-7})
    m = resolve.engine_model(load_config(cfg))
    n = 200_000
    b = budget(m, n, 5)
    k1 = b.coefficients["k1_x"].budget
    # first order only through the misalignment: ∂k̂1_x/∂β = E_xz cos β (K̂ = K Rᵀ)
    assert k1["beta"].sensitivity == pytest.approx(-1e-5, rel=1e-6)
    assert k1["beta"].u_first < 0.05 * k1["beta"].u_second
    theta = 100 * ARCSEC
    # closed form (k1_x = 1): central differences of step u/10 on cos β err by ~h²/12 ≈ 2e-10
    assert k1["beta"].u_second == pytest.approx(math.sqrt(0.5) * theta**2, rel=1e-6)
    assert k1["beta"].u_mc == pytest.approx(k1["beta"].u_second, rel=4 / math.sqrt(2 * n))
    res = simulate(m, n, 6)
    g = gum_validation(b.gum, res.errors, 1, n)
    # the GUM framework's estimate is the model at the input estimates: 0 (no mean shift);
    # its first-order u misses most of the Monte Carlo u, and the mean shift is named
    k1x = g["k1_x"]
    assert k1x.estimate == pytest.approx(0.0, abs=1e-12) and k1x.decided
    assert not k1x.validated and "below Monte Carlo" in k1x.reason
    assert "Monte Carlo's mean shifted by -" in k1x.reason
    assert g["E_xy"].validated, g["E_xy"]


def test_budget_is_reproducible_and_independent_of_the_chunk(tmp_path, monkeypatch):
    """monte_carlo.chunk reaches the budget's runs (it did not: the test could not fail) and
    changes none of its numbers; a recorder of the engine's chunk argument proves it arrives.
    """
    import mcal.analysis.budget as budget_module

    seen = []
    engine = budget_module.simulate

    def recording(m, n, seed, stream, chunk, **kw):
        seen.append(chunk)
        return engine(m, n, seed, stream, chunk, **kw)

    monkeypatch.setattr(budget_module, "simulate", recording)
    cfg = base_config(turntable=TABLE, monte_carlo={"samples": 40000, "budget_samples": 40000})
    a = run(cfg).summary["results"][0]["coefficients"]
    assert seen and set(seen) == {16384}
    seen.clear()
    cfg["monte_carlo"]["chunk"] = 32768
    b = run(cfg).summary["results"][0]["coefficients"]
    assert seen and set(seen) == {32768}  # 40 000 samples: 2 chunks instead of 3
    for name in COEFFICIENTS:
        assert a[name]["budget"] == b[name]["budget"]
        assert a[name]["gum"] == b[name]["gum"]


def test_inputs_error_is_zero_at_a_perfect_table():
    m = resolve.engine_model(load_config(base_config(turntable=TABLE)))
    inp = Inputs(m)
    x = np.zeros_like(inp.mean)
    x[inp.groups["gravity"]] = 1.0
    err = inp.error(x[:, None])
    assert np.abs(err).max() < 1e-15


# --- adaptive Monte Carlo (JCGM 101 §7.9 on its §9.2 examples) ----------------------------------


def _additive(kind):
    def batch(h):
        rng = np.random.default_rng([2024, h])
        M = batch_size(0.95)
        if kind == "normal":
            x = rng.standard_normal((4, M))
        elif kind == "rectangular":
            x = rng.uniform(-math.sqrt(3), math.sqrt(3), (4, M))
        else:
            a = 10 * math.sqrt(3)
            x = np.vstack([rng.standard_normal((3, M)), rng.uniform(-a, a, (1, M))])
        return x.sum(axis=0)[None]

    return batch


def _mixed_quantile() -> float:
    a = 10 * math.sqrt(3)

    def cdf(y):
        return integrate.quad(
            lambda x: stats.norm.cdf((y - x) / math.sqrt(3)) / (2 * a), -a, a, limit=200
        )[0]

    return optimize.brentq(lambda y: cdf(y) - 0.975, 0, 30)


def _irwin_hall_quantile() -> float:
    a = math.sqrt(3)

    def cdf(y):
        s = (y + 4 * a) / (2 * a)
        return sum((-1) ** k * math.comb(4, k) * (s - k) ** 4 for k in range(int(s) + 1)) / 24

    return optimize.brentq(lambda y: cdf(y) - 0.975, 0, 4 * a - 1e-9)


@pytest.mark.parametrize(
    "kind,u_exact,q_exact",
    [("normal", 2.0, 1.959964 * 2.0), ("rectangular", 2.0, None), ("mixed", math.sqrt(103), None)],
)
def test_adaptive_monte_carlo_on_the_jcgm101_additive_models(kind, u_exact, q_exact):
    """Y = X1 + X2 + X3 + X4 (JCGM 101 §9.2.2-9.2.4): the adaptive result is within 2δ of the
    exact u and interval endpoints (the stopping rule holds 2s ≤ δ), and in the mixed case
    the GUM interval ±1.96 u (±19.9) is far outside δ of the exact one (±17.0): the case the
    GUM fails.
    """
    if q_exact is None:
        q_exact = _irwin_hall_quantile() if kind == "rectangular" else _mixed_quantile()
    r = adaptive_monte_carlo(_additive(kind), p=0.95, n_dig=2)
    delta = numerical_tolerance(float(r.u[0]), 2)
    assert r.decided_by == "tolerance" and r.batch_size == 10_000 and r.batches >= 2
    assert np.all(r.criteria["s_u"] <= r.criteria["delta"])
    assert abs(r.y[0]) <= 2 * delta
    assert abs(r.u[0] - u_exact) <= 2 * delta
    assert abs(r.low[0] + q_exact) <= 2 * delta and abs(r.high[0] - q_exact) <= 2 * delta
    if kind == "mixed":
        assert abs(1.959964 * u_exact - q_exact) > 4 * delta


def test_numerical_tolerance_follows_jcgm101():
    assert numerical_tolerance(5.53e-4, 2) == pytest.approx(0.5e-5)  # 55 × 10⁻⁵
    assert numerical_tolerance(2.0, 2) == pytest.approx(0.05)  # 20 × 10⁻¹
    assert numerical_tolerance(10.15, 1) == pytest.approx(5.0)  # 1 × 10¹
    assert numerical_tolerance(0.0025, 2) == pytest.approx(0.5e-4)  # JCGM 101 §7.9.2: 25 × 10⁻⁴
    # u that rounds up to the next decade: 9.96e-6 is 1.0e-5 = 10 × 10⁻⁶ at two digits
    assert numerical_tolerance(9.96e-6, 2) == pytest.approx(5e-7)
    assert numerical_tolerance(9.94e-6, 2) == pytest.approx(5e-8)  # 99 × 10⁻⁸
    assert numerical_tolerance(0.96, 1) == pytest.approx(0.5)  # 1 × 10⁰
    assert numerical_tolerance(0.94, 1) == pytest.approx(0.05)  # 9 × 10⁻¹


def test_campaign_samples_auto_runs_exactly_the_adaptive_batches():
    cfg = base_config(monte_carlo={"samples": "auto", "n_dig": 1}, output={"samples": False})
    r = run(cfg)
    entry = r.summary["results"][0]
    a = entry["adaptive"]
    assert a["decided_by"] == "tolerance" and a["samples"] == a["batches"] * 16384
    assert entry["samples"] == a["samples"]
    for c in a["criteria"].values():
        assert max(c["y"], c["u"], c["low"], c["high"]) <= c["delta"]
    # the summary's run is the batches' samples: its mean error equals the pooled one
    m = resolve.engine_model(load_config(cfg), None, None)
    true, est = simulate_arrays(m, a["samples"], cfg["seed"], 0)
    np.testing.assert_allclose(
        [entry["coefficients"][n]["mean_err"] for n in COEFFICIENTS],
        (est - true).mean(axis=1),
        rtol=1e-9,
        atol=1e-18,
    )
    assert run(cfg).summary["results"][0]["adaptive"] == a  # reproducible


def test_samples_auto_at_the_cap_is_said(recwarn):
    cfg = base_config(
        monte_carlo={"samples": "auto", "n_dig": 4, "max_samples": 3 * 16384},
        output={"samples": False},
    )
    entry = run(cfg).summary["results"][0]
    assert entry["adaptive"]["decided_by"] == "max_samples"
    assert any("reached max_samples" in str(w.message) for w in recwarn.list)


# --- bad input ----------------------------------------------------------------------------------

BAD = [
    ({"monte_carlo": {"n_dig": 5}}, "monte_carlo.n_dig = 5: must be <= 4"),
    ({"monte_carlo": {"n_dig": 0}}, "monte_carlo.n_dig = 0: must be >= 1"),
    (
        {"monte_carlo": {"samples": "auto", "max_samples": 1000}},
        "samples: auto needs max_samples of at least one batch (16384 samples)",
    ),
    (
        {"turntable": {"wobble": {"dist": "normal", "sigma": -1}}},
        "turntable.wobble.sigma = -1: must be >= 0",
    ),
    (
        {"turntable": {"tilt_error": 3}},
        "turntable.tilt_error: unknown key; allowed here: position_error, orthogonality, wobble",
    ),
    ({"gravity": {"value": 9.8, "u": -1}}, "gravity.u = -1: must be >= 0"),
]


@pytest.mark.parametrize("over,message", BAD, ids=[m[:30] for _, m in BAD])
def test_bad_budget_config_is_one_line_and_writes_nothing(tmp_path, capsys, over, message):
    cfg = base_config(output={"dir": str(tmp_path / "out")})
    for k, v in over.items():
        cfg[k] = {**cfg.get(k, {}), **v}
    (tmp_path / "c.yaml").write_text(yaml.safe_dump(cfg))
    rc = main(["run", str(tmp_path / "c.yaml")])
    err = capsys.readouterr().err
    assert rc == 1 and err.count("\n") == 1 and message in err, err
    assert not (tmp_path / "out").exists()


def test_summary_json_carries_the_budget_and_validates(tmp_path):
    jsonschema = pytest.importorskip("jsonschema")
    from mcal import schemas

    cfg = base_config(
        turntable=TABLE,
        gravity={"value": 9.8, "u": 1e-4},
        output={"dir": str(tmp_path / "o"), "samples": False},
        monte_carlo={"samples": 20000},
    )
    (tmp_path / "c.yaml").write_text(yaml.safe_dump(cfg))
    assert main(["run", str(tmp_path / "c.yaml"), "--no-report"]) == 0
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    jsonschema.validate(s, schemas.load("summary.schema.json"))
    r = s["results"][0]
    assert [x["name"] for x in r["budget_sources"]] == [
        "alpha",
        "beta",
        "white",
        "position_error",
        "wobble",
        "orthogonality",
        "gravity",
    ]
    c = r["coefficients"]["E_xy"]
    assert set(c["budget"]["orthogonality"]) == {
        "u_mc",
        "mean_mc",
        "sensitivity",
        "u_first",
        "u_second",
    }
    assert set(c["gum"]) >= {
        "estimate",
        "u_first",
        "u_second",
        "interval",
        "d_low",
        "d_high",
        "delta",
        "validated",
    }


def test_the_issues_body_convention_case_reproduces():
    """k1 = 1000, white 1e-3, σ_tilt = 100″ (body): first-order GUM u(k1) = 5.0e-4, the
    second-order u and Monte Carlo 5.5e-4 (= √(5e-4² + (k1σ²)²)). The GUM framework's
    estimate is the model at the input estimates (0, not the mean shift), and its interval is
    not validated — the reason gives the shortfall, "first-order u 10 % below Monte Carlo"
    and the mean shift — while E and k0 are (200 000 samples, n_dig 1: the endpoints' s.e.
    within δ/5; at n_dig 2 they are "not decided").
    """
    tilt = {
        "convention": "body",
        **{a: {"dist": "normal", "sigma": 100} for a in "alpha beta gamma".split()},
    }
    unit = {"serial": "P", "form": "output", "k0": [0.0] * 3, "k1": [1000.0] * 3, "E": {}}
    cfg = base_config(
        unit=unit,
        tilt=tilt,
        noise={"white": 1e-3},
        tolerances={},
        monte_carlo={"samples": 200_000, "budget_samples": 50_000, "n_dig": 1},
        output={"samples": False},
    )
    e = run(cfg).summary["results"][0]["coefficients"]
    g = e["k1_x"]["gum"]
    exact = math.hypot(5e-4, 1000 * (100 * ARCSEC) ** 2)
    # closed forms: σ√((AᵀA)⁻¹)₁₁ = 1e-3/2 (E = 0: no first-order tilt term), and the exact
    # second-order term; the central differences err by ~1e-10 relative
    assert g["u_first"] == pytest.approx(5.0e-4, rel=1e-9)
    assert g["u_second"] == pytest.approx(exact, rel=1e-6)
    assert e["k1_x"]["std_err"] == pytest.approx(exact, rel=4 / math.sqrt(4e5))
    assert g["estimate"] == pytest.approx(0.0, abs=1e-12)
    assert not g["validated"] and "first-order u 10% below Monte Carlo" in g["reason"]
    shift = e["k1_x"]["mean_err"]
    assert f"mean shifted by {shift:+.3g}" in g["reason"]
    assert shift == pytest.approx(-1000 * (100 * ARCSEC) ** 2, rel=0.02)  # −k1(β² + γ²)/2
    assert not g["higher_order"]["validated"]  # right u, but a one-sided distribution
    assert e["E_xy"]["gum"]["validated"] and e["k0_x"]["gum"]["validated"]
    cfg["monte_carlo"]["n_dig"] = 2
    e2 = run(cfg).summary["results"][0]["coefficients"]
    assert not e2["E_xy"]["gum"]["decided"] and "δ/5" in e2["E_xy"]["gum"]["reason"]


def test_gum_validation_near_the_numerical_tolerance():
    """JCGM 101 §8 at the edge: u = 2 (n_dig 2: δ = 0.05), 10⁶ samples (endpoint s.e.
    √(0.025·0.975/n)/φ(1.96)·u = 0.0053). d = 0.9δ is validated; d = δ + 1 s.e. is *not
    decided* (within twice the Monte Carlo's own standard error); d = δ + 5 s.e. is not
    validated, with its reason.
    """
    from types import SimpleNamespace

    u, n = 2.0, 10**6
    U = 1.959963984540054 * u
    se = math.sqrt(0.025 * 0.975 / n) / (
        math.exp(-0.5 * 1.959963984540054**2) / math.sqrt(2 * math.pi) / u
    )
    delta = 0.05
    d = np.zeros(12)
    d[:3] = [0.9 * delta, delta + se, delta + 5 * se]
    errors = SimpleNamespace(
        mean=np.zeros(12),
        std=np.full(12, u),
        quantiles={0.025: np.full(12, -U), 0.975: U + d},
    )
    gum = GumInputs(np.zeros(12), np.zeros(12), np.full(12, u), np.full(12, u))
    g = gum_validation(gum, errors, 2, n)
    k0x, k0y, k0z = (g[c] for c in ("k0_x", "k0_y", "k0_z"))
    assert k0x.delta == pytest.approx(delta) and k0x.mc_endpoint_se == pytest.approx(se)
    assert k0x.validated and k0x.reason == ""
    assert not k0y.validated and k0y.reason.startswith("not decided")
    assert not k0z.validated and "asymmetry" in k0z.reason
