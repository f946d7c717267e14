"""Conformity assessment (issue 'Conformity decisions with measurement uncertainty'):
mcal.conformity against published values, a peer package and brute force; decision rules in
campaigns and on measured units; the design study.

Sources and tolerances:
- NCSLI RP-19 (draft) table of unconditional and conditional false-accept risk for TUR 4, as
  reproduced in suncal's test suite (test/test_risk.py): to 2e-6 in percent, the table's own
  integration precision (its values are Simpson integrals good to about 1e-6 relative);
- the Deaver case (process N(0, 4), test N(0, 1), limits ±8), the classic R_C ≈ 0.008,
  R_P ≈ 0.015 (suncal's test: ±0.0005), and suncal 1.7's risk functions (peer, normal and
  uniform priors, guard bands, a risk-targeted guard band) to 1e-9;
- brute-force Monte Carlo of the joint risks to 5 binomial standard errors;
- campaign rates against the analytic risks of the same Gaussian set-up, 5 s.e.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import yaml
from scipy import stats

import mcal
from mcal.cli import main
from mcal.config import resolve
from mcal.config.inference import inference_problem as resolve_inference
from mcal.conformity import (
    DecisionRule,
    acceptance_limits,
    conformance_probability,
    global_risks,
)
from mcal.physics.coefficients import COEFFICIENTS
from mcal.workflow.pilot import inference_problem

from .conftest import base_config

suncal_risk = pytest.importorskip("suncal.risk")


# --- mcal.conformity ---------------------------------------------------------------------------


def test_rp19_table_of_false_accept_risk():
    """Unconditional (joint, R_C) and conditional false-accept risk in percent for TUR 4 at
    in-tolerance probabilities 0.6 … 0.99 (NCSLI RP-19 draft table)."""
    ufar = [4.83860326, 3.92234109, 2.85583037, 1.59995312, 0.87100925, 0.19991684]
    cfar = [8.26008199, 5.72322042, 3.63227145, 1.79880430, 0.92389664, 0.20243866]
    for itp, uf, cf in zip([0.6, 0.7, 0.8, 0.9, 0.95, 0.99], ufar, cfar, strict=True):
        sigp = 1.0 / stats.norm.ppf((1 + itp) / 2)  # ITP = P(|Y| ≤ 1)
        g = global_risks(stats.norm(0, sigp), sigp / 4, -1.0, 1.0)
        assert 100 * g.consumer == pytest.approx(uf, abs=2e-6)
        assert 100 * g.consumer_conditional == pytest.approx(cf, abs=2e-6)
        assert g.p_conforming == pytest.approx(itp, rel=1e-12)


def test_deaver_case_and_conditional_rates_are_different_numbers():
    g = global_risks(stats.norm(0, 4), 1.0, -8.0, 8.0)
    assert g.consumer == pytest.approx(0.008, abs=5e-4)
    assert g.producer == pytest.approx(0.015, abs=5e-4)
    assert g.consumer_conditional == pytest.approx(g.consumer / g.p_accept, rel=1e-12)
    assert g.producer_conditional == pytest.approx(g.producer / g.p_conforming, rel=1e-12)
    assert g.consumer_conditional != pytest.approx(g.consumer, rel=1e-3)


@pytest.mark.parametrize(
    "prior",
    [stats.norm(0.0, 0.5), stats.norm(0.3, 0.5), stats.uniform(-1.2, 2.4), stats.norm(0, 0.05)],
    ids=["normal", "off-centre", "uniform", "narrow"],
)
@pytest.mark.parametrize("w", [0.0, 0.1, -0.05])
def test_global_risks_equal_suncal(prior, w):
    """suncal 1.7 (risk_simpson) as a peer, with and without guard bands (to 1e-9)."""
    u = 0.2
    a = acceptance_limits(-1.0, 1.0, w=w)
    g = global_risks(prior, u, -1.0, 1.0, a.lower, a.upper)
    test = stats.norm(0, u)
    assert g.consumer == pytest.approx(suncal_risk.PFA(prior, test, -1, 1, GBL=w, GBU=w), abs=1e-9)
    assert g.producer == pytest.approx(suncal_risk.PFR(prior, test, -1, 1, GBL=w, GBU=w), abs=1e-9)


def test_global_risks_equal_brute_force_monte_carlo():
    """2e6 units: true ~ prior, measured = true + N(0, u²); joint and conditional rates
    within 5 binomial standard errors of the integrals."""
    rng = np.random.default_rng(1)
    prior, u, lo, hi, al, au = stats.norm(0.2, 0.6), 0.25, -1.0, 1.0, -0.8, 0.8
    n = 2_000_000
    true = prior.rvs(n, random_state=rng)
    y = true + u * rng.standard_normal(n)
    good = (true >= lo) & (true <= hi)
    acc = (y >= al) & (y <= au)
    g = global_risks(prior, u, lo, hi, al, au)
    for name, k, m in (
        ("consumer", (~good & acc).sum(), n),
        ("producer", (good & ~acc).sum(), n),
        ("consumer_conditional", (~good & acc).sum(), acc.sum()),
        ("producer_conditional", (good & ~acc).sum(), good.sum()),
    ):
        p = k / m
        assert getattr(g, name) == pytest.approx(p, abs=5 * math.sqrt(p * (1 - p) / m)), name


def test_specific_conformance_probability_and_the_issue_example():
    """JCGM 106 §7.2: p_c = Φ((T_U − y)/u) − Φ((T_L − y)/u). The issue's unit measured at
    E_xy = 4.0014e-5 with u ≈ 5e-7 against |E| ≤ 4e-5: it fails simple acceptance with a
    conformance probability of 0.489 — not a certainty either way."""
    c = conformance_probability(4.0014e-5, 5e-7, -4e-5, 4e-5)
    assert c.p_c == pytest.approx(stats.norm.cdf((4e-5 - 4.0014e-5) / 5e-7), rel=1e-12)
    assert 0.48 < c.p_c < 0.5 and c.consumer_risk == pytest.approx(1 - c.p_c)
    v = conformance_probability(np.array([0.0, 1.0, 3.0]), np.array([1.0, 0.0, 0.0]), -2, 2)
    np.testing.assert_allclose(v.p_c, [stats.norm.cdf(2) - stats.norm.cdf(-2), 1.0, 0.0])
    rule = DecisionRule("non-binary", k=2.0, r=1.0)
    assert rule.statement(4.0014e-5, -4e-5, 4e-5, 1e-6) == "conditional fail"
    # The true 4.03e-5 measured at 3.99e-5: simple acceptance accepts a non-conforming unit,
    # a guard band w = U = 1e-6 rejects it.
    assert DecisionRule("simple").statement(3.99e-5, -4e-5, 4e-5, 0.0) == "accept"
    assert DecisionRule("guarded", r=1.0).statement(3.99e-5, -4e-5, 4e-5, 1e-6) == "reject"


def test_non_binary_statements_at_their_boundaries():
    rule = DecisionRule("non-binary", r=1.0)
    y = np.array([0.0, 0.9, 0.9000001, 1.0, 1.05, 1.1, 1.1000001, -0.95, -1.2])
    got = list(rule.statement(y, -1.0, 1.0, 0.1))
    assert got == [
        "pass",
        "pass",
        "conditional pass",
        "conditional pass",
        "conditional fail",
        "conditional fail",
        "fail",
        "conditional pass",
        "fail",
    ]
    assert list(rule.accepted(got)) == [True, True] + [False] * 7


def test_acceptance_limits_by_risk_targets_and_r_times_u():
    """A consumer's-risk guard band equals suncal's guardband.target (1e-9); a producer's-risk
    target may need acceptance beyond the tolerance (w < 0); w = r·U; errors."""
    prior = stats.norm(0, 4)
    a = acceptance_limits(-8, 8, prior=prior, u=2.0, consumer_risk=0.01)
    want = suncal_risk.guardband.target(prior, stats.norm(0, 2), LL=-8, UL=8, target_PFA=0.01)
    assert a.w == pytest.approx(want, abs=1e-9)
    assert global_risks(prior, 2.0, -8, 8, a.lower, a.upper).consumer == pytest.approx(0.01)
    # Simple acceptance already below the target: no guard band.
    assert acceptance_limits(-8, 8, prior=prior, u=0.1, consumer_risk=0.01).w == 0.0
    p = acceptance_limits(-8, 8, prior=prior, u=1.0, producer_risk=0.005)
    assert p.w < 0
    assert global_risks(prior, 1.0, -8, 8, p.lower, p.upper).producer == pytest.approx(0.005)
    assert acceptance_limits(-1, 1, r=1.0, U=0.2).w == pytest.approx(0.2)
    with pytest.raises(ValueError, match="leaves no acceptance interval"):
        acceptance_limits(-1, 1, w=1.0)


def test_point_mass_prior():
    g = global_risks(0.5, 0.2, -1, 1)
    assert g.consumer == 0.0 and g.p_conforming == 1.0
    assert g.producer == pytest.approx(stats.norm.sf((1 - 0.5) / 0.2), rel=1e-9)


# --- decision rules in campaigns ---------------------------------------------------------------


def gaussian_campaign(**decision):
    """One coefficient matters: E_xy's true value spreads N(2e-5, (2e-5)²) across the lot,
    white noise only, no tilt — its estimation error is Gaussian, so the campaign's rates must
    equal JCGM 106's integrals for prior N(2e-5, 2e-5²), u = the campaign's own u."""
    cfg = base_config()
    cfg["tilt"] = {"convention": "body", "equal": 0}
    cfg["unit"]["spread"] = {"E_xy": {"dist": "normal", "sigma": 2e-5}}
    cfg["tolerances"] = {"E_xy": {"abs": 4e-5}}
    cfg["monte_carlo"]["samples"] = 200_000
    cfg["output"]["samples"] = False
    if decision:
        cfg["decision"] = decision
    return mcal.load_config(cfg)


@pytest.mark.parametrize(
    "decision",
    [
        {},
        {"rule": "guarded", "guard": {"r": 1.0}},
        {"rule": "guarded", "guard": {"consumer_risk": 0.002}},
    ],
    ids=["simple", "guarded r=1", "guarded R_C=0.002"],
)
def test_campaign_risks_equal_jcgm106_integrals(decision):
    c = gaussian_campaign(**decision)
    res = mcal.run(c)
    e = res.summary["results"][0]["coefficients"]["E_xy"]
    d, conf = e["decision"], e["conformity"]
    u = d["u"]
    # u is the campaign's own: the LS noise of E_xy, σ/2 for this scheme's 12 positions.
    assert u == pytest.approx(1e-5 / 2, rel=5 * d["u_se"] / u)
    g = global_risks(stats.norm(2e-5, 2e-5), u, -4e-5, 4e-5, d["accept_lower"], d["accept_upper"])
    for key, analytic in (
        ("consumer_risk", g.consumer),
        ("producer_risk", g.producer),
        ("p_nonconforming_given_accepted", g.consumer_conditional),
        ("p_rejected_given_conforming", g.producer_conditional),
        ("p_conforming", g.p_conforming),
        ("p_accept", g.p_accept),
    ):
        r = conf[key]
        assert r["rate"] == pytest.approx(analytic, abs=5 * max(r["se"], 1 / r["n"])), key
    if decision.get("guard", {}).get("consumer_risk"):
        assert conf["consumer_risk"]["rate"] == pytest.approx(
            0.002, abs=5 * conf["consumer_risk"]["se"]
        )
    if decision:
        assert d["w"] > 0 and d["accept_upper"] == pytest.approx(4e-5 - d["w"])
    rule = res.summary["decision_rule"]
    assert rule["rule"] == (decision.get("rule") or "simple") and rule["description"]
    assert "false_reject_rate" not in json.dumps(res.summary)
    assert "false_accept_rate" not in json.dumps(res.summary)


def test_non_binary_campaign_counts_the_four_statements():
    c = gaussian_campaign(rule="non-binary", guard={"r": 1.0})
    e = mcal.run(c).summary["results"][0]["coefficients"]["E_xy"]
    st = e["conformity"]["statements"]
    assert sum(v["count"] for v in st.values()) == e["pass"]["n"]
    assert st["pass"]["count"] == e["pass"]["count"]  # only a pass is an acceptance
    assert all(v["count"] > 0 for v in st.values())


def test_limited_by_only_below_100_percent(tmp_path):
    cfg = base_config()
    cfg["tolerances"] = {"E": {"abs": 1.0}}  # nothing ever fails
    res = mcal.run(mcal.load_config(cfg))
    pa = res.summary["results"][0]["pass_all"]
    assert pa["rate"] == 1.0 and pa["limiting"] is None


@pytest.mark.parametrize(
    ("spread", "limiting"),
    [
        # E_xy alone spread at σ = T (its nominal 2e-5 inside ±8e-5): P(pass) = 0.668
        ({"E_xy": {"dist": "normal", "sigma": 8e-5}}, "E_xy"),
        # and k1_z at σ = 2T: P(pass) = P(|z| ≤ 0.5) = 0.383, below E_xy's
        (
            {
                "E_xy": {"dist": "normal", "sigma": 8e-5},
                "k1_z": {"dist": "normal", "sigma": 2 * 5e-5 * 0.99},
            },
            "k1_z",
        ),
        # the same two, E_xy wider (σ = 4T: 0.197) and k1_z at σ = T/2 (0.954)
        (
            {
                "E_xy": {"dist": "normal", "sigma": 32e-5},
                "k1_z": {"dist": "normal", "sigma": 0.5 * 5e-5 * 0.99},
            },
            "E_xy",
        ),
    ],
)
def test_the_limiting_coefficient_is_the_one_rejected_most_often(spread, limiting):
    """pass_all.limiting names the checked coefficient with the lowest pass rate (its
    definition); on a level, noise-free-enough table only the spread coefficients fail, at
    the normal's closed-form rates (checked to 4 binomial standard errors at n = 20 000), and
    the others pass at 100 %."""
    cfg = base_config(
        tilt={"convention": "body", "alpha": 0, "beta": 0, "gamma": 0},
        monte_carlo={"samples": 20000},
        output={"samples": False},
    )
    cfg["unit"]["spread"] = spread
    summary = mcal.run(mcal.load_config(cfg)).summary["results"][0]
    coefficients = summary["coefficients"]
    assert summary["pass_all"]["limiting"] == limiting
    # true = nominal + spread; E's tolerance is |E| ≤ 8e-5 about 0 (nominal E_xy = 2e-5),
    # k1_z's 0.99 ± 5e-5·0.99 about its nominal
    nominal_and_limits = {
        "E_xy": (2e-5, -8e-5, 8e-5),
        "k1_z": (0.99, 0.99 * (1 - 5e-5), 0.99 * (1 + 5e-5)),
    }
    for name, d in spread.items():
        nom, lo, hi = nominal_and_limits[name]
        want = stats.norm.cdf((hi - nom) / d["sigma"]) - stats.norm.cdf((lo - nom) / d["sigma"])
        got = coefficients[name]["pass"]["rate"]
        assert abs(got - want) < 4 * math.sqrt(want * (1 - want) / 20000), (name, got, want)
    others = [c for c in COEFFICIENTS if c not in spread]
    assert all(coefficients[c]["pass"]["rate"] == 1.0 for c in others)
    rates = {c: coefficients[c]["pass"]["rate"] for c in COEFFICIENTS}
    assert rates[limiting] == min(rates.values())


@pytest.mark.parametrize(
    ("decision", "expected"),
    [
        ({"rule": "strict"}, "decision.rule = 'strict': allowed"),
        ({"rule": "guarded", "guard": {"r": -1}}, "decision.guard.r = -1: must be >= 0"),
        (
            {"rule": "guarded", "guard": {"consumer_risk": 1.5}},
            "decision.guard.consumer_risk = 1.5: must be < 1",
        ),
        (
            {"rule": "guarded", "guard": {"consumer_risk": 0}},
            "decision.guard.consumer_risk = 0: must be > 0",
        ),
        ({"rule": "guarded", "guard": {"r": 1, "consumer_risk": 0.01}}, "give exactly one of r"),
        ({"guard": {"r": 1}}, "a guard band needs rule: guarded or non-binary"),
        (
            {"rule": "guarded", "guard": {"w": {"E": 8e-5}}},
            "decision.guard.w: E_xy = 8e-05 leaves no acceptance interval",
        ),
        ({"rule": "guarded", "guard": {"w": {"bogus": 1e-6}}}, "unknown guard band entry 'bogus'"),
    ],
)
def test_decision_config_errors(decision, expected):
    cfg = base_config(decision=decision)
    with pytest.raises(mcal.ConfigError) as e:
        mcal.load_config(cfg)
    assert expected in str(e.value) and "\n" not in str(e.value), str(e.value)


def test_guard_band_r_times_u_that_leaves_nothing_is_an_error_before_anything_is_written(tmp_path):
    cfg = base_config(decision={"rule": "guarded", "guard": {"r": 100.0}})
    cfg["output"]["dir"] = str(tmp_path / "out")
    p = tmp_path / "c.yaml"
    p.write_text(yaml.safe_dump(cfg))
    assert main(["run", str(p)]) == 1
    assert not (tmp_path / "out").exists()


# --- measured units ----------------------------------------------------------------------------


def test_measured_units_get_uncertainty_conformance_probability_and_decision(tmp_path):
    """mcal infer under a guarded rule: every checked coefficient has u, U, p_c and the rule's
    statement; a coefficient inside the tolerance but in the guard band is rejected, so the
    unit is attributed as failing."""
    from mcal.analysis.attribution.attribute import UnitData, attribute
    from mcal.analysis.attribution.validation import simulate_measurement

    cfg = yaml.safe_load(open("configs/validation-body.yaml"))
    cfg["decision"] = {"rule": "guarded", "guard": {"w": {"E": 1e-5}}}
    c = mcal.load_config(cfg)
    p = inference_problem(c)
    assert p.acceptance is not None and p.acceptance.w[COEFFICIENTS.index("E_xy")] == 1e-5
    true = p.unit.reference.copy()
    j = COEFFICIENTS.index("E_xy")
    true[j] = 7.5e-5  # inside |E| ≤ 8e-5, inside the 1e-5 guard band
    m, _ = simulate_measurement(p, true, [0.0, 0.0, 0.0], np.random.default_rng(2))
    v = attribute(p, [UnitData("G", m)])[0].verdict
    e = v.coefficients["E_xy"]
    assert e.decision == "reject" and v.measured_fails and "E_xy" in v.failed
    assert e.u > 0 and e.U == pytest.approx(2 * e.u) and 0 < e.conformance_probability < 1
    assert abs(e.measured) <= 8e-5  # within the tolerance all the same
    assert v.coefficients["k0_x"].decision == "accept"


def test_the_config_layer_resolves_without_a_pilot_and_the_pilot_u_is_the_error_spread(
    monkeypatch,
):
    """Issue 23 item 3: resolving the inference problem and the calibration set-up runs no
    simulation (the engine's simulate is replaced by one that fails); the workflow's pilot
    gives u as the standard deviation of the estimation errors, checked against a direct
    Monte Carlo of the same draws (same seed and stream: equal to rounding), and its
    acceptance is the one the inference problem carries."""
    import mcal.engine.simulate as engine_simulate
    from mcal.config.calibration import calibration_setup
    from mcal.seeds import UNCERTAINTY_STREAM
    from mcal.workflow import pilot

    c = mcal.load_config("configs/demo.yaml")
    real = engine_simulate.simulate

    def no_simulation(*args, **kwargs):
        raise AssertionError("the config layer ran a simulation")

    monkeypatch.setattr(engine_simulate, "simulate", no_simulation)
    monkeypatch.setattr(pilot, "simulate", no_simulation)
    assert resolve_inference(c).acceptance is None
    calibration_setup(c)
    assert not hasattr(c, "acceptance") and not hasattr(c, "inference_problem")
    monkeypatch.setattr(pilot, "simulate", real)
    u, u_se, n = pilot.measurement_uncertainty(c)
    n_cfg = c.spec.decision.uncertainty_samples
    errors = real(resolve.engine_model(c), n_cfg, c.spec.seed, UNCERTAINTY_STREAM).errors
    assert n == n_cfg
    np.testing.assert_allclose(u, errors.std, rtol=1e-12)
    np.testing.assert_allclose(u_se, u / np.sqrt(2 * (n - 1)), rtol=1e-12)
    a = inference_problem(c).acceptance
    assert a is not None
    np.testing.assert_allclose(a.u, u, rtol=1e-12)


# --- design ------------------------------------------------------------------------------------


def test_sensitivity_equals_finite_differences_and_the_body_symmetry():
    """The exact first-order sensitivity against central differences at h = 0.1″ (their
    truncation error is ~1e-13 absolute here); in the body convention the bias does not move
    and every full-rank scheme has the same sensitivity (K̂ = K Rᵀ); with 180° pairs in the
    level convention nothing moves at first order."""
    from dataclasses import replace

    from mcal.analysis.attribution.validation import noise_free
    from mcal.analysis.design import sensitivity
    from mcal.physics.schemes import build_scheme

    c = mcal.load_config("configs/demo.yaml")
    base = resolve_inference(c)
    for convention in ("body", "level"):
        for name in ("xu2019", "twelve-90", "twelve-180", "twentyfour"):
            s = build_scheme(name)
            S = sensitivity(s, convention, resolve.nominal(c), c.spec.unit.form)
            p = replace(base, scheme=s, convention=convention)
            h = 0.1
            fd = np.column_stack(
                [
                    (
                        noise_free(p, resolve.nominal(c), np.eye(3)[a] * h)
                        - noise_free(p, resolve.nominal(c), -np.eye(3)[a] * h)
                    )
                    / (2 * h)
                    for a in range(3)
                ]
            )
            np.testing.assert_allclose(S, fd, atol=1e-12 * 1000, rtol=1e-6)
    body = [
        sensitivity(build_scheme(n), "body", resolve.nominal(c), c.spec.unit.form)
        for n in ("xu2019", "twentyfour")
    ]
    np.testing.assert_allclose(body[0], body[1], atol=1e-18)
    assert np.all(np.abs(body[0][:3]) < 1e-12)
    level180 = sensitivity(
        build_scheme("twelve-180"), "level", resolve.nominal(c), c.spec.unit.form
    )
    assert np.all(np.abs(level180) < 1e-15)


def test_design_answers_the_question(tmp_path):
    """mcal design on the seed paper's set-up (small): the largest spec is found, the body
    convention's schemes tie, the curves rise with the spec (common random numbers), and the
    files are written; bad input is one line, exit 1."""
    out = tmp_path / "d"
    assert (
        main(
            [
                "design",
                "configs/xu2019-attribution.yaml",
                "-o",
                str(out),
                "--schemes",
                "xu2019,twelve-90",
                "--samples",
                "20000",
                "--specs",
                "0,1000,2000,3000,4000",
            ]
        )
        == 0
    )
    d = json.loads((out / "design.json").read_text())
    a, b = d["schemes"]["xu2019"], d["schemes"]["twelve-90"]
    assert a["max_spec_arcsec"] == b["max_spec_arcsec"]
    assert 2000 <= a["max_spec_arcsec"] < 4000
    rp = [r["producer_risk"]["rate"] for r in a["risks"]]
    assert rp == sorted(rp) and rp[0] == 0 and rp[-1] > 0.01
    assert d["recommended"] == "xu2019" and (out / "design.pdf").exists()
    assert set(a["sensitivity"]) == set(COEFFICIENTS)
    # design.json is the typed DesignFile and valid against its shipped JSON Schema
    import jsonschema

    from mcal import schemas
    from mcal.analysis.design_results import DesignFile

    jsonschema.validate(d, schemas.load("design.schema.json"))
    typed = DesignFile.from_json((out / "design.json").read_text())
    assert typed.schemes["xu2019"].max_spec_arcsec == a["max_spec_arcsec"]
    broken = {**d, "schemes": {"xu2019": {**a, "risks": [{"spec_arcsec": 0.0}]}}}
    with pytest.raises(jsonschema.ValidationError, match="consumer_risk"):
        jsonschema.validate(broken, schemas.load("design.schema.json"))
    for args, msg in (
        (["--schemes", "bogus"], "unknown scheme 'bogus'"),
        (["--producer-risk", "1.5"], "a risk target must be in (0, 1)"),
        (["--specs", "1,x"], "expected numbers"),
    ):
        bad = tmp_path / "bad"
        assert main(["design", "configs/xu2019-attribution.yaml", "-o", str(bad), *args]) == 1
        assert not bad.exists(), msg


def test_design_says_when_no_spec_is_level_enough(tmp_path, capsys):
    out = tmp_path / "d"
    assert (
        main(
            [
                "design",
                "configs/demo.yaml",
                "-o",
                str(out),
                "--schemes",
                "twelve-180",
                "--samples",
                "20000",
                "--specs",
                "0,10",
                "--no-report",
            ]
        )
        == 0
    )
    d = json.loads((out / "design.json").read_text())
    assert d["schemes"]["twelve-180"]["max_spec_arcsec"] is None and d["recommended"] is None
    assert "no spec is level enough" in capsys.readouterr().out


def test_campaign_report_names_probabilities_by_definition(tmp_path):
    """The report labels the joint risks and the conditional rates by their definitions, never
    'false accept'/'false reject'; a mean error within 2 s.e. of zero is shown as that bound;
    the rule is stated in words."""
    from mcal.report import CampaignReport, render_campaign

    c = gaussian_campaign(rule="guarded", guard={"r": 1.0})
    res = mcal.run(c.with_overrides(samples=20000))
    html = render_campaign(CampaignReport(res.record, res.preview, c.resolved_yaml()))
    for part in (
        "P(non-conforming and accepted)",
        "P(conforming and rejected)",
        "P(non-conforming | accepted)",
        "P(rejected | conforming)",
        "Guarded acceptance, binary (ILAC-G8:09/2019 §4.2.2)",
        "|·| &lt;",
    ):
        assert part in html, part
    assert "false accept" not in html.lower() and "false reject" not in html.lower()


def test_jcgm106_example_9_5_4_one_sided_gamma_prior():
    """JCGM 106:2012 §9.5.4: a gamma prior of the true values (shape 4, scale 0.25), a
    one-sided upper tolerance limit T_U = 2 and a measurement with u = 0.25. The published
    figures, to their printed digits: R_C = 0.00802, R_P = 0.01744, and the acceptance limit
    A_U = 1.6718 for R_C = 0.1 %. Passing a lower limit of 0 (the gamma's own support bound,
    which a measured value can cross) is a different problem: R_P = 0.03131."""
    prior = stats.gamma(4, scale=0.25)
    g = global_risks(prior, 0.25, -math.inf, 2.0)
    assert round(g.consumer, 5) == 0.00802 and round(g.producer, 5) == 0.01744
    assert round(global_risks(prior, 0.25, 0.0, 2.0).producer, 5) == 0.03131
    a = acceptance_limits(-math.inf, 2.0, prior=prior, u=0.25, consumer_risk=0.001)
    assert round(a.upper, 4) == 1.6718 and a.lower == -math.inf
    assert global_risks(prior, 0.25, -math.inf, 2.0, None, a.upper).consumer == pytest.approx(
        0.001, rel=1e-9
    )


def test_design_ranks_every_scheme_and_names_what_binds(tmp_path, capsys):
    """mcal design always ranks the schemes — by the worse joint risk over its target, then
    R_C, then R_P, at the lab's levelling spec — and names the binding constraint with its
    numbers: a level table that already misses a target means the unit (its spread under the
    rule, the measurement's U) binds, not the tilt, with the guard band as a lever."""
    from mcal.analysis.design_levers import rank_schemes

    # the ranking rule on a hand-made table (no simulation): worse-over-target first
    def scheme(rc, rp):
        rate = {"rate": 0.0, "se": 0.0, "count": 0, "n": 1}
        return {"risks": [{"spec_arcsec": 10.0, "consumer_risk": {**rate, "rate": rc},
                           "producer_risk": {**rate, "rate": rp}}]}  # fmt: skip

    table = {"a": scheme(0.018, 0.47), "b": scheme(0.0194, 0.0416), "c": scheme(0.0005, 0.009)}
    order = [r["scheme"] for r in rank_schemes(table, 10.0, 0.01, 0.001)]
    assert order == ["c", "b", "a"]  # c meets both (0.9× its target); a's R_P is 47×
    cfg = yaml.safe_load(open("configs/demo.yaml"))
    p = tmp_path / "demo.yaml"
    p.write_text(yaml.safe_dump(cfg, allow_unicode=True))
    out = tmp_path / "d"
    argv = ["design", str(p), "-o", str(out), "--schemes", "twelve-180,twentyfour,xu2019"]
    assert main([*argv, "--samples", "20000", "--specs", "0,10,100", "--no-report"]) == 0
    text = capsys.readouterr().out
    d = json.loads((out / "design.json").read_text())
    assert d["reference_spec_arcsec"] == 10.0  # the lab's levelling spec
    ranked = [r["scheme"] for r in d["ranking"]]
    assert sorted(ranked) == ["twelve-180", "twentyfour", "xu2019"]
    worst = [r["worst_over_target"] for r in d["ranking"]]
    assert worst == sorted(worst)
    assert d["binding"].startswith("the unit, not the tilt") and "P(conforming)" in d["binding"]
    assert any("guard band" in lever for lever in d["levers"])
    assert "ranking at ±10″" in text and "binding: the unit" in text and "lever:" in text


@pytest.mark.parametrize(
    ("rc0", "max_spec", "binds"),
    [
        (0.001, 2.0, "the tilt"),  # R_C exactly at its target on a level table: met
        (0.001 * (1 + 1e-9), 2.0, "the unit, not the tilt"),  # just beyond it: the unit binds
        (0.02, None, "the unit, not the tilt"),  # many times the target
        (0.0005, 50.0, "none"),  # met on a table looser than its ±10″
        (0.0005, 10.0, "none"),  # met exactly up to its ±10″
        (0.0005, 9.99, "the tilt"),  # met only just inside it
    ],
)
def test_the_binding_constraint_at_its_limits(rc0, max_spec, binds):
    """binding_constraint's three answers on hand-made curves, at and beside each boundary:
    a level-table risk equal to its target meets it (the definition is R ≤ target); a
    largest spec equal to the table's own meets it."""
    from types import SimpleNamespace

    from mcal.analysis.design_levers import binding_constraint, rank_schemes

    def rate(r):
        return {"rate": r, "se": 0.0, "count": 0, "n": 1}

    rows = [
        {"spec_arcsec": s, "consumer_risk": rate(c), "producer_risk": rate(0.005),
         "p_conforming": rate(0.99), "tur_min": 4.5, "tur_min_coefficient": "E_xy"}
        for s, c in ((0.0, rc0), (10.0, max(rc0, 0.002)))
    ]  # fmt: skip
    schemes = {"s": {"risks": rows, "max_spec_arcsec": max_spec}}
    setup = SimpleNamespace(decision_rule=SimpleNamespace(rule="simple"))
    ranking = rank_schemes(schemes, 10.0, 0.01, 0.001)
    guard = {"scheme": "s", "spec_arcsec": 10.0, "r": 0.5, "feasible": True,
             "consumer_risk": rate(0.001), "producer_risk": rate(0.02),
             "producer_risk_simple": rate(0.005)}  # fmt: skip
    text, levers = binding_constraint(schemes, ranking, 10.0, 0.01, 0.001, setup, guard)
    assert text.startswith(binds), text
    if binds == "the tilt":
        assert levers[0] == f"re-level the table to ±{max_spec:.3g}″"
    if binds.startswith("the unit"):
        assert any(
            "guard band w = 0.5·U" in lever and "R_P 0.005 → 0.02 (over its target 0.01)" in lever
            for lever in levers
        )
    if binds == "none":
        assert levers == []


def test_the_guard_band_lever_meets_the_consumers_risk_target_and_states_its_cost():
    """Issue 24 item 8: the design computes the guard band that meets the R_C target and the R_P
    it costs. Checked through the design's own guarded rule (apply_rule, not guard_lever's
    margins): the demo lot on twentyfour at ±10″ (20 000 calibrations) with decision.rule
    guarded at r a hair above the lever's r meets R_C ≤ 0.001 with the lever's R_C and R_P,
    and a hair below it misses the target (the lever's r is the smallest on these samples);
    at r = 0 the guarded rule is simple acceptance and gives the lever's simple R_P."""
    from mcal.analysis.design import DesignTask, guard_lever, scheme_curves
    from mcal.config import load_config

    cfg = yaml.safe_load(open("configs/demo.yaml"))
    n, target = 20000, 0.001
    g = guard_lever(resolve.campaign_setup(load_config(cfg)), "twentyfour", 10.0, n, target)
    assert g["feasible"] and g["r"] > 0
    assert g["consumer_risk"]["count"] <= target * n < g["consumer_risk"]["count"] + 1

    def risks(r):
        c = dict(cfg, decision={**cfg.get("decision", {}), "rule": "guarded", "guard": {"r": r}})
        setup = resolve.campaign_setup(load_config(c))
        curve = scheme_curves(DesignTask(setup, "twentyfour", (10.0,), n, 0))
        row = curve["curve"][0]
        return row["consumer_risk"]["count"], row["producer_risk"]["count"]

    assert risks(g["r"] * (1 + 1e-9)) == (g["consumer_risk"]["count"], g["producer_risk"]["count"])
    assert risks(g["r"] * (1 - 1e-6))[0] > target * n
    assert risks(0.0)[1] == g["producer_risk_simple"]["count"]


def test_the_guard_band_lever_with_a_coefficient_measured_without_error():
    """A checked coefficient whose estimate has no error (u = 0: no noise reaches it) takes
    no guard band (w = r·U = 0): it neither blocks every unit nor is ignored. Without output
    noise and tilt, every coefficient is exact, so the lever's r is 0 and both risks are the
    simple rule's (checked against scheme_curves)."""
    from mcal.analysis.design import DesignTask, guard_lever, scheme_curves
    from mcal.config import load_config

    cfg = yaml.safe_load(open("configs/demo.yaml"))
    cfg["noise"] = {"white": 0.0}
    cfg["tilt"] = {"convention": cfg["tilt"]["convention"], "alpha": 0, "beta": 0}
    c = resolve.campaign_setup(load_config(cfg))
    g = guard_lever(c, "twentyfour", 0.0, 5000, 0.001)
    row = scheme_curves(DesignTask(c, "twentyfour", (0.0,), 5000, 0))["curve"][0]
    assert g["r"] == 0.0 and g["feasible"]
    assert g["consumer_risk"]["count"] == row["consumer_risk"]["count"] == 0
    assert g["producer_risk"]["count"] == row["producer_risk"]["count"] == 0
