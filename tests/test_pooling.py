"""Pooled attribution (issue 26 item 2): the units of one table and session share its tilt.

Test data: raw per-position outputs from the test suite's own forward model
(tests/forward.py), plus white noise, on the validation set-up (configs/validation-level.yaml:
level convention, twelve-90, so the raw outputs identify α and β) with the noise raised so
that one unit resolves the tilt only to about ±9″ against the ±10″ spec, and tolerances wide
enough that the noise alone fails no coefficient.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

import mcal
from mcal.config import load_config
from mcal.errors import McalError
from mcal.physics.coefficients import COEFFICIENTS, convert
from mcal.workflow.pilot import inference_problem

from . import forward

ROOT = Path(__file__).parents[1]
ARCSEC = np.pi / (180 * 3600)


def _config(tmp_path=None) -> dict:
    cfg = yaml.safe_load((ROOT / "configs" / "validation-level.yaml").read_text())
    cfg["noise"]["white"] = 0.12  # pulses per position: one unit resolves α to about ±9″
    cfg["tolerances"] = {"k0": {"abs": 1.0e-3}, "k1": {"rel": 1.0e-3}, "E": {"abs": 1.0e-3}}
    cfg["inference"]["importance_samples"] = 8000
    if tmp_path is not None:
        cfg["output"] = {"dir": str(tmp_path / "run"), "attribution_dir": str(tmp_path / "att")}
    return cfg


def _raw(campaign, sessions: dict, seed: int, table: str = "T-01") -> pd.DataFrame:
    """Raw outputs of healthy units: ``sessions`` {name: (units, (α, β) [arcsec])}."""
    problem = inference_problem(campaign)
    c_out = convert(problem.unit.reference, problem.form, "output")
    codes = problem.scheme.codes
    white = campaign.spec.noise.white
    rng = np.random.default_rng(seed)
    rows = []
    for session, (n, (a, b)) in sessions.items():
        for k in range(n):
            out = forward.outputs(c_out, codes, "level", (a * ARCSEC, b * ARCSEC, 0.0))
            out = out + white * rng.standard_normal(out.shape)
            for code, o in zip(codes, out, strict=True):
                rows.append(
                    {
                        "unit": f"{session}-{k}",
                        "position": code,
                        "out_x": o[0],
                        "out_y": o[1],
                        "out_z": o[2],
                        "table": table,
                        "session": session,
                    }
                )
    return pd.DataFrame(rows)


TILTED, LEVEL = (16.0, -4.0), (6.0, -2.0)  # arcsec: 1.6× and 0.6× the ±10″ spec in α


@pytest.fixture(scope="module")
def sessions():
    campaign = load_config(_config())
    raw = _raw(campaign, {"S-tilted": (8, TILTED), "S-level": (8, LEVEL)}, seed=21)
    pooled = mcal.infer(campaign, raw=raw)
    alone = mcal.infer(campaign, raw=raw.drop(columns=["table", "session"]))
    return campaign, raw, pooled, alone


def test_pooled_table_state_is_decided_where_each_unit_alone_is_not(sessions):
    """Alone, most units leave the table's state undetermined (1 − t < P(beyond) < t); pooled
    over the session the tilted table is beyond spec and the level one within it, and the
    pooled tilt interval holds the true tilt."""
    campaign, _, pooled, alone = sessions
    t = inference_problem(campaign).threshold
    pools = {p.columns["session"]: p for p in pooled.file.pools}
    # measured (seed 21): all 8 tilted-table units undetermined alone (P 0.06-0.53), and 3 of
    # the 8 level-table units (P 0.02-0.26); pooled 0.9987 and 0.023
    for name, least in (("S-tilted", 7), ("S-level", 3)):
        p_alone = [v.p_tilt_beyond_spec for v in alone.verdicts if v.serial.startswith(name)]
        undetermined = sum(1 - t < p < t for p in p_alone)
        assert undetermined >= least, (name, p_alone)
        # pooling sharpens: above every unit alone on the tilted table (0.9987 against at most
        # 0.53), below the median unit alone on the level one (0.023 against 0.042)
        if name == "S-tilted":
            assert pools[name].p_tilt_beyond_spec > max(p_alone)
        else:
            assert pools[name].p_tilt_beyond_spec < np.median(p_alone)
    assert pools["S-tilted"].table_state == "beyond spec"
    assert pools["S-tilted"].p_tilt_beyond_spec >= t
    assert pools["S-level"].table_state == "within spec"
    assert pools["S-level"].p_tilt_beyond_spec <= 1 - t
    # the pool's number under the other priors: monotone in the prior odds of beyond spec
    for p in pools.values():
        under = p.p_tilt_beyond_spec_under
        assert len(under) == 4
        lo, hi = under["prior_beyond_spec halved"], under["prior_beyond_spec doubled"]
        assert lo <= p.p_tilt_beyond_spec <= hi
        assert p.table_state_robust is True  # both decided well clear of the threshold
    for name, truth in (("S-tilted", TILTED), ("S-level", LEVEL)):
        p = pools[name]
        assert p.units == [f"{name}-{k}" for k in range(8)] and p.excluded == []
        for angle, value in zip(("alpha", "beta"), truth, strict=True):
            a = p.tilt[f"{angle}_arcsec"]
            assert a.lo <= value <= a.hi, (name, angle, a)


def test_each_pooled_verdict_is_conditioned_on_the_shared_tilt(sessions):
    """Every unit of a pool carries the pool's P(beyond), its columns and the number sharing,
    and its words say that the tilt is pooled."""
    _, _, pooled, _ = sessions
    for v in pooled.verdicts:
        session = v.serial.rsplit("-", 1)[0]
        p = next(p for p in pooled.file.pools if p.columns["session"] == session)
        assert v.pool == {"table": "T-01", "session": session}
        assert v.units_sharing == 8 and v.shared_tilt
        assert v.p_tilt_beyond_spec == p.p_tilt_beyond_spec
        assert any("pooled over the 8 units of table T-01" in w for w in v.warnings)
    assert pooled.file.settings.pool_by == ["table", "session"]


def test_a_pool_depends_on_its_own_units_only(sessions):
    """A pool's numbers are the same alone in the file, and with the pools in another order."""
    campaign, raw, pooled, _ = sessions
    tilted = raw[raw.session == "S-tilted"]
    level = raw[raw.session == "S-level"]
    again = mcal.infer(campaign, raw=pd.concat([level, tilted]))
    only = mcal.infer(campaign, raw=tilted)
    ref = {p.label: p.p_tilt_beyond_spec for p in pooled.file.pools}
    assert {p.label: p.p_tilt_beyond_spec for p in again.file.pools} == ref
    assert only.file.pools[0].p_tilt_beyond_spec == ref["table T-01, session S-tilted"]


def test_a_unit_the_pooled_model_does_not_fit_is_left_out():
    """One unit with an output off by 1000 noise σ: the fit check rejects it, so it is
    attributed alone (probabilities withheld) and the others share the tilt without it."""
    campaign = load_config(_config())
    raw = _raw(campaign, {"S": (4, TILTED)}, seed=5)
    bad = (raw.unit == "S-2") & (raw.position == raw.position.iloc[3])
    raw.loc[bad, "out_x"] += 1000 * campaign.spec.noise.white
    result = mcal.infer(campaign, raw=raw)
    (p,) = result.file.pools
    assert p.excluded == ["S-2"] and p.units == ["S-0", "S-1", "S-3"]
    v = {x.serial: x for x in result.verdicts}
    assert v["S-2"].pool_excluded and v["S-2"].withheld and v["S-2"].units_sharing == 1
    assert all(v[s].units_sharing == 3 and not v[s].pool_excluded for s in p.units)
    assert any("Left out of the pooled tilt" in w for w in v["S-2"].warnings)


def test_pool_by_none_and_config_choices(sessions):
    """--pool-by none (or inference.pool_by: none) fits each unit alone whatever the file has;
    pool_by: [session] pools by session alone."""
    campaign, raw, pooled, alone = sessions
    none = campaign.with_overrides({"inference.pool_by": "none"})
    r = mcal.infer(none, raw=raw)  # unit k alone keeps the stream of its index k
    assert r.file.pools == [] and all(v.pool is None for v in r.verdicts)
    assert [v.p_tilt_beyond_spec for v in r.verdicts] == [
        v.p_tilt_beyond_spec for v in alone.verdicts
    ]
    sub = raw[raw.unit.isin(["S-level-0", "S-level-1"])]
    by_session = mcal.infer(campaign.with_overrides({"inference.pool_by": ["session"]}), raw=sub)
    assert by_session.verdicts[0].pool == {"session": "S-level"}


# --- bad input ----------------------------------------------------------------------------


def _cli(*args, cwd):
    return subprocess.run(
        [sys.executable, "-m", "mcal", *args], capture_output=True, text=True, cwd=cwd
    )


@pytest.fixture
def files(tmp_path):
    cfg = _config(tmp_path)
    path = tmp_path / "c.yaml"
    path.write_text(yaml.safe_dump(cfg))
    raw = _raw(load_config(cfg), {"S": (2, LEVEL)}, seed=1)
    return tmp_path, path, raw


@pytest.mark.parametrize(
    "edit, pool_by, expected",
    [
        (lambda f: f.drop(columns=["session"]), "table,session", "needs the column(s) session"),
        (lambda f: f.assign(session=["S", "X"] * (len(f) // 2)), None, "a unit is measured in"),
        (lambda f: f.assign(table=""), None, "column table: empty"),
        (lambda f: f, "table,bogus", "inference.pool_by"),
    ],
    ids=["pooling columns missing", "two sessions in one unit", "empty table", "bad column"],
)
def test_bad_pooling_input_is_one_line_and_writes_nothing(files, edit, pool_by, expected):
    tmp_path, config, raw = files
    path = tmp_path / "raw.csv"
    edit(raw).to_csv(path, index=False)
    args = ["infer", str(config), "--raw", str(path), "--no-report"]
    if pool_by:
        args += ["--pool-by", pool_by]
    r = _cli(*args, cwd=tmp_path)
    assert r.returncode == 1, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and expected in lines[0], r.stderr
    assert "Traceback" not in r.stderr
    assert not (tmp_path / "att").exists()


def test_pooling_with_the_full_path_is_refused(files):
    _, config, raw = files
    cfg = yaml.safe_load(config.read_text())
    cfg["inference"].update(spread_shape="uniform", pool_by=["table", "session"])
    with pytest.raises(McalError, match="pool_by: pooling units needs method closed-form"):
        inference_problem(load_config(cfg))
    cfg["inference"]["pool_by"] = "auto"  # auto, and the file has the columns
    with pytest.raises(McalError, match="needs inference.method closed-form"):
        mcal.infer(load_config(cfg), raw=raw)


def test_cli_pools_prints_the_pool_and_records_it_in_the_history(files):
    tmp_path, config, raw = files
    cfg = yaml.safe_load(config.read_text())
    cfg["history"] = {"url": f"sqlite:///{tmp_path / 'h.db'}"}
    config.write_text(yaml.safe_dump(cfg))
    path = tmp_path / "raw.csv"
    raw.to_csv(path, index=False)
    r = _cli("infer", str(config), "--raw", str(path), "--no-report", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "pool table T-01, session S: 2 units, table within spec" in r.stdout
    doc = json.loads((tmp_path / "att" / "verdict.json").read_text())
    assert doc["pools"][0]["units"] == ["S-0", "S-1"]
    assert doc["units"]["S-0"]["pool"] == {"table": "T-01", "session": "S"}
    from mcal.io.history import open_history

    h = open_history(cfg["history"]["url"])
    tilts = h.session_tilts()
    assert list(tilts.turntable) == ["T-01"] and list(tilts.session) == ["S"]
    assert int(tilts.units.iloc[0]) == 2
    # the two records share one pooled posterior: one estimate, its u not divided by √2
    # 1/√(1/u²) of the one estimate: u back to rounding (a few ulp), not u/√2
    sd = doc["pools"][0]["tilt"]["alpha_arcsec"]["sd"]
    assert tilts.u_alpha.iloc[0] == pytest.approx(sd, rel=1e-12)


# --- prior-predictive calibration of the pooled P(beyond) -------------------------------------


def _check_calibration(summary: dict) -> None:
    """Over pools drawn from the model's own prior the mean pooled P(beyond) equals the
    frequency of the event, within 3 binomial sd of that frequency given the predictions
    (each pool its own Bernoulli); so does every reliability bin."""
    assert summary["withheld"] == 0 and summary["converged"] == summary["pools"]
    gap = abs(summary["mean_p_beyond"] - summary["observed_beyond"])
    assert gap <= 3 * summary["sd_observed_given_p"] + 1e-12, summary
    for row in summary["reliability_beyond"]:
        assert abs(row["observed"] - row["mean_p"]) <= row["band_3sigma"] + 1e-12, row


def test_pooled_p_beyond_is_calibrated_on_the_prior():
    """16 pools of 3 units on the validation set-up (raw outputs; a pool's tilt from the
    mixture prior, each unit's changes from the spike-and-slab)."""
    from mcal.analysis.attribution.validation import (
        pooled_calibration_summary,
        pooled_prior_predictive_study,
    )

    p = inference_problem(load_config(ROOT / "configs" / "validation-level.yaml"))
    p = p.with_sampler(importance_samples=8000)
    _check_calibration(pooled_calibration_summary(pooled_prior_predictive_study(p, 16, 3, 3)))


@pytest.mark.slow
@pytest.mark.parametrize("white", [0.002, 0.12])
def test_pooled_p_beyond_is_calibrated_on_the_prior_full(white):
    """200 pools of 4 units, at the validation set-up's noise and at the raised noise of the
    tests above (one unit resolves α to about ±9″: more pools near the spec);
    docs/validation.md#pooled-attribution."""
    from mcal.analysis.attribution.validation import (
        pooled_calibration_summary,
        pooled_prior_predictive_study,
    )

    cfg = yaml.safe_load((ROOT / "configs" / "validation-level.yaml").read_text())
    cfg["noise"]["white"] = white
    p = inference_problem(load_config(cfg))
    summary = pooled_calibration_summary(pooled_prior_predictive_study(p, 200, 4, 7))
    print(json.dumps(summary))
    _check_calibration(summary)


@pytest.mark.parametrize("times", [10.0, 100.0])
def test_a_gross_change_in_one_pooled_unit_is_that_units_change(times):
    """Four units on a level table, one with E_xy changed by 10 or 100 tolerance half-widths
    (the forward model of tests/forward.py, from the changed coefficients): that unit is
    reject-unit with P(E_xy changed) ≥ 0.99 and stays in the pool (a change is never a
    misfit); the table stays within spec and the other units are accepted."""
    campaign = load_config(_config())
    problem = inference_problem(campaign)
    raw = _raw(campaign, {"S": (4, LEVEL)}, seed=8)
    j = COEFFICIENTS.index("E_xy")
    c = problem.unit.reference.copy()
    c[j] += times * (problem.upper[j] - problem.lower[j]) / 2
    c_out = convert(c, problem.form, "output")
    rng = np.random.default_rng(9)
    out = forward.outputs(
        c_out, problem.scheme.codes, "level", (LEVEL[0] * ARCSEC, LEVEL[1] * ARCSEC, 0.0)
    )
    out = out + campaign.spec.noise.white * rng.standard_normal(out.shape)
    rows = raw.unit == "S-1"
    raw.loc[rows, ["out_x", "out_y", "out_z"]] = out
    r = mcal.infer(campaign, raw=raw)
    (p,) = r.file.pools
    assert p.excluded == [] and p.units == [f"S-{k}" for k in range(4)]
    assert p.table_state == "within spec"
    v = {x.serial: x for x in r.verdicts}
    assert v["S-1"].verdict == "reject-unit" and v["S-1"].p_changed["E_xy"] >= 0.99
    assert all(v[s].verdict == "accept" for s in ("S-0", "S-2", "S-3"))


def test_a_pool_left_with_one_unit_is_that_units_own_fit():
    """Two units, one with a gross output error: the other is fitted alone (units_sharing 1)
    and the pool's record is its; with both in error no probability is given for the table."""
    campaign = load_config(_config())
    raw = _raw(campaign, {"S": (2, TILTED)}, seed=5)
    kick = 1000 * campaign.spec.noise.white
    raw.loc[(raw.unit == "S-1") & (raw.position == raw.position.iloc[3]), "out_x"] += kick
    r = mcal.infer(campaign, raw=raw)
    (p,) = r.file.pools
    v = {x.serial: x for x in r.verdicts}
    assert p.units == ["S-0"] and p.excluded == ["S-1"] and v["S-0"].units_sharing == 1
    assert p.p_tilt_beyond_spec == v["S-0"].p_tilt_beyond_spec is not None
    raw.loc[(raw.unit == "S-0") & (raw.position == raw.position.iloc[3]), "out_x"] += kick
    (p,) = mcal.infer(campaign, raw=raw).file.pools
    assert p.p_tilt_beyond_spec is None and p.table_state.startswith("not determined")


def test_calibrate_records_the_table_and_session_columns(tmp_path):
    """The same raw file feeds mcal calibrate: each unit's record and certificate name its
    table and session, the history takes them, and a table other than lab.turntable (whose
    errors and certificate the budget uses) is one line, exit 1, nothing written."""
    from pypdf import PdfReader

    raw = pd.read_csv(ROOT / "configs" / "demo-station.csv", comment="#")
    table = load_config(ROOT / "configs" / "demo.yaml").spec.lab.turntable
    raw = raw.assign(table=table, session="2026-12-10 shift A")
    path = tmp_path / "station.csv"
    raw.to_csv(path, index=False)
    cfg = yaml.safe_load((ROOT / "configs" / "demo.yaml").read_text())
    cfg["history"] = {"url": f"sqlite:///{tmp_path / 'h.db'}"}
    config = tmp_path / "demo.yaml"
    config.write_text(yaml.safe_dump(cfg))
    out = tmp_path / "cal"
    argv = ["calibrate", str(config), "--raw", str(path), "--no-attribution", "-o", str(out)]
    r = _cli(*argv, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    doc = json.loads((out / "calibration.json").read_text())
    u = doc["units"]["ST-01"]
    assert u["table"] == table and u["session"] == "2026-12-10 shift A"
    text = "".join(p.extract_text() for p in PdfReader(out / "certificate_ST-01.pdf").pages)
    assert "session 2026-12-10 shift A" in " ".join(text.split())
    from mcal.io.history import open_history

    f = open_history(cfg["history"]["url"]).frame()
    assert set(f.session) == {"2026-12-10 shift A"} and set(f.turntable) == {table}
    raw.assign(table="TT-9").to_csv(path, index=False)
    r = _cli(*argv[:-2], "-o", str(tmp_path / "cal2"), cwd=ROOT)
    assert r.returncode == 1 and r.stderr.count("\n") == 1, r.stderr
    assert "measured on table 'TT-9' but lab.turntable is" in r.stderr
    assert not (tmp_path / "cal2").exists()
