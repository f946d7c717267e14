"""Control charts of a turntable's tilt per session (issue 26 item 3, in part): the individuals
chart (ISO 7870-2) and the EWMA chart (ISO 7870-6) against their closed forms and their
in-control behaviour, and ``mcal history status`` naming a table that drifts toward its spec.
"""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from mcal.analysis.control import D2, L_EWMA, LAMBDA, chart, moving_range_sigma
from mcal.cli import main
from mcal.io.history import open_history

from .test_calibrate import coverage_band


def test_the_charts_follow_their_closed_forms():
    """σ = mean |Δx| / 1.128; the EWMA z_t = λx_t + (1 − λ)z_{t−1} from CL; its limits'
    half-width Lσλ at the first session and Lσ√(λ/(2 − λ)) in the long run; d₂ = 1.128 is the
    mean range of two standard normal values, 2/√π (to the printed digits)."""
    x = np.array([1.0, 3.0, 2.0, 6.0, 5.0])
    assert moving_range_sigma(x) == pytest.approx((2 + 1 + 4 + 1) / 4 / D2, rel=1e-12)
    assert D2 == pytest.approx(2 / math.sqrt(math.pi), abs=5e-4)
    c = chart(x)
    z = [c.centre]
    for v in x:
        z.append(LAMBDA * v + (1 - LAMBDA) * z[-1])
    np.testing.assert_allclose(c.ewma, z[1:], rtol=1e-12)
    assert c.ewma_ucl[0] - c.centre == pytest.approx(L_EWMA * c.sigma * LAMBDA, rel=1e-12)
    long = chart(np.r_[x, np.zeros(200)], baseline=5)
    assert long.ewma_ucl[-1] - long.centre == pytest.approx(
        L_EWMA * long.sigma * math.sqrt(LAMBDA / (2 - LAMBDA)), rel=1e-9
    )
    with pytest.raises(ValueError, match="at least two sessions"):
        chart([1.0])


def test_in_control_sessions_alarm_at_the_normal_rate_and_a_drift_is_seen_by_the_ewma_first():
    """In control (normal sessions, σ from a 2000-session baseline): the individuals chart's
    alarms at the normal tail rate 0.27 % (2 × Φ(−3)) over 200 000 sessions, inside its 3.5σ
    binomial band. A drift of 0.1σ per session from session 50: over 300 series the EWMA
    alarms first on average, by more than 5 sessions."""
    from scipy import stats

    rng = np.random.default_rng(3)
    x = rng.normal(0.0, 1.0, 202_000)
    c = chart(x, baseline=2000)
    p = 2 * stats.norm.sf(3.0)
    lo, hi = coverage_band(p, 200_000)
    assert lo <= c.shewhart_alarm[2000:].mean() <= hi
    delays = []
    for _ in range(300):
        y = rng.normal(0.0, 1.0, 150)
        y[50:] += 0.1 * np.arange(100)
        c = chart(y, baseline=50)
        first = [int(np.argmax(a[50:])) if a[50:].any() else 100
                 for a in (c.shewhart_alarm, c.ewma_alarm)]  # fmt: skip
        delays.append(first)
    shewhart, ewma = np.mean(delays, axis=0)
    assert ewma + 5 < shewhart, (shewhart, ewma)


def test_history_status_names_a_table_drifting_toward_its_spec(tmp_path, capsys):
    """30 sessions of a table level for its first 20 (the charts' baseline) whose α then walks
    1″ a session (units' u 0.5″, 3 units a session), β level; and a table level throughout:
    status shows the drifting table beyond its charts' limits and its EWMA beyond half the
    ±10″ spec, and no spec alarm for the level table (its EWMA stays near 0)."""
    url = f"sqlite:///{tmp_path / 'h.db'}"
    h = open_history(url)
    t = h.tables
    rng = np.random.default_rng(5)
    with h.engine.begin() as conn:
        conn.execute(t["runs"].insert().values(run_id=1, manifest_sha256="0" * 64,
                                               command="calibrate"))  # fmt: skip
        rows = []
        for s in range(30):
            for table, alpha in (("T-DRIFT", 1.0 * max(0, s - 19)), ("T-LEVEL", 0.0)):
                for _ in range(3):
                    rows.append({"run_id": 1, "unit": "U", "turntable": table,
                                 "session": f"2026-{1 + s // 28:02d}-{1 + s % 28:02d}",
                                 "status": "valid", "tilt_alpha": alpha + rng.normal(0, 0.5),
                                 "u_tilt_alpha": 0.5, "tilt_beta": rng.normal(0, 0.5),
                                 "u_tilt_beta": 0.5})  # fmt: skip
        conn.execute(t["records"].insert(), rows)
    tilts = h.session_tilts()
    assert len(tilts) == 60 and set(tilts.units) == {3}
    drift = tilts[tilts.turntable == "T-DRIFT"]
    assert drift.u_alpha.iloc[0] == pytest.approx(0.5 / math.sqrt(3), rel=1e-12)
    assert main(["history", "status", "--db", url, "--spec", "10"]) == 0
    out = capsys.readouterr().out
    lines = out.splitlines()
    start = next(k for k, x in enumerate(lines) if "turntable T-DRIFT" in x)
    end = next(k for k, x in enumerate(lines) if "turntable T-LEVEL" in x)
    drifting, level = "\n".join(lines[start:end]), "\n".join(lines[end:])
    assert "α's EWMA" in drifting and "(a drift)" in drifting
    assert "beyond half the ±10″ spec: re-level before units fail" in drifting
    assert "spec" not in level.split("\n", 1)[-1]  # no spec alarm for the level table


def test_status_report_writes_each_tables_pdf_with_its_alarms(tmp_path, capsys):
    """--report DIR: one turntable_<id>.pdf per table with two or more sessions, with its
    alarms, written with a manifest; a table name with markup reaches the PDF as text and its
    file name as letters and digits."""
    from pypdf import PdfReader

    url = f"sqlite:///{tmp_path / 'h.db'}"
    h = open_history(url)
    t = h.tables
    name = "<b>T-9</b>"
    with h.engine.begin() as conn:
        conn.execute(t["runs"].insert().values(run_id=1, manifest_sha256="0" * 64,
                                               command="calibrate"))  # fmt: skip
        conn.execute(t["records"].insert(), [
            {"run_id": 1, "unit": "U", "turntable": name, "session": f"2026-12-{s + 1:02d}",
             "status": "valid", "tilt_alpha": 2.0 * s, "u_tilt_alpha": 0.5,
             "tilt_beta": 0.1 * (-1) ** s, "u_tilt_beta": 0.5} for s in range(8)])  # fmt: skip
    out = tmp_path / "charts"
    assert main(["history", "status", "--db", url, "--spec", "10", "--report", str(out)]) == 0
    pdfs = sorted(p.name for p in out.glob("*.pdf"))
    assert len(pdfs) == 1 and pdfs[0].startswith("turntable_") and "<" not in pdfs[0]
    assert (out / "manifest.json").exists()
    text = "".join(p.extract_text() for p in PdfReader(out / pdfs[0]).pages)
    assert "Turntable <b>T-9</b>: levelling across sessions" in text
    assert "beyond half the ±10″ spec" in text


def test_status_charts_a_reference_units_coefficients(tmp_path, capsys):
    """--reference SERIAL: a reference unit calibrated 30 times whose k0_x steps by 5σ after
    its 20th calibration gets alarms for k0_x only (its k1_x scatters in control); a serial not
    in the history is one line, exit 1, before anything is printed."""
    import datetime as dt

    url = f"sqlite:///{tmp_path / 'h.db'}"
    h = open_history(url)
    t = h.tables
    rng = np.random.default_rng(9)
    with h.engine.begin() as conn:
        for k in range(30):
            when = (dt.datetime(2026, 1, 1, tzinfo=dt.UTC) + dt.timedelta(days=7 * k)).isoformat()
            conn.execute(t["runs"].insert().values(run_id=k + 1, manifest_sha256=f"{k:064d}",
                                                   command="calibrate", name="ref"))  # fmt: skip
            conn.execute(t["records"].insert().values(
                record_id=k + 1, run_id=k + 1, unit="REF-1", time_utc=when, status="valid",
                turntable="T-REF", session=when[:10], tilt_alpha=rng.normal(0, 0.5),
                u_tilt_alpha=0.5, tilt_beta=rng.normal(0, 0.5), u_tilt_beta=0.5))  # fmt: skip
            k0 = 1e-4 + rng.normal(0, 1e-6) + (5e-6 if k >= 20 else 0.0)
            conn.execute(t["coefficients"].insert(), [
                {"record_id": k + 1, "name": "k0_x", "value": k0, "U": 2e-6},
                {"record_id": k + 1, "name": "k1_x", "value": 1000 + rng.normal(0, 1e-3),
                 "U": 2e-3}])  # fmt: skip
    assert main(["history", "status", "--db", url, "--reference", "REF-1"]) == 0
    out = capsys.readouterr().out
    assert "reference unit REF-1: 30 calibrations" in out
    alarms = [line for line in out.splitlines() if line.strip().startswith("alarm")]
    k0 = [line for line in alarms if " k0_x = " in line]
    # the 10 shifted calibrations are 5σ off: each beyond the individuals chart's 3σ; in control,
    # k1_x expects about 0.2 false alarms over 30 calibrations (2 or fewer: 99.9 %)
    assert len(k0) >= 8 and all(line[10:20] >= "2026-05-21" for line in k0)
    assert len(alarms) - len(k0) <= 2
    # the table's report: the reference unit's coefficients, k0_x in alarm with its chart
    from pypdf import PdfReader

    pdf = tmp_path / "charts" / "turntable_T-REF.pdf"
    argv = ["history", "status", "--db", url, "--reference", "REF-1", "--report", str(pdf.parent)]
    assert main(argv) == 0
    capsys.readouterr()
    text = "".join(p.extract_text() for p in PdfReader(pdf).pages)
    assert "4 Reference units" in text and "REF-1: 30 calibrations" in text
    assert "REF-1, k0_x: the calibrations (dots)" in text
    assert "REF-1, k1_x: the calibrations" not in text or len(alarms) > len(k0)
    assert main(["history", "status", "--db", url, "--reference", "NOPE"]) == 1
    cap = capsys.readouterr()
    assert cap.out == "" and "--reference NOPE: no valid calibration of it" in cap.err


def test_history_selects_a_table_or_session_and_refuses_an_unknown_one(tmp_path, capsys):
    """--table and --session select records for list, export and (--table) status; an unknown
    turntable or session, or a selection an action does not take, is one line, exit 1, and
    no file is written."""
    url = f"sqlite:///{tmp_path / 'h.db'}"
    h = open_history(url)
    t = h.tables
    with h.engine.begin() as conn:
        conn.execute(t["runs"].insert().values(run_id=1, manifest_sha256="1" * 64,
                                               command="infer"))  # fmt: skip
        rows = [{"run_id": 1, "unit": f"U{k}-{table}", "turntable": table, "session": s,
                 "status": "valid", "tilt_alpha": 1.0, "u_tilt_alpha": 0.5, "tilt_beta": 0.0,
                 "u_tilt_beta": 0.5}
                for table in ("T-01", "T-02") for s in ("2026-12-01", "2026-12-02")
                for k in range(2)]  # fmt: skip
        conn.execute(t["records"].insert(), rows)
    assert main(["history", "list", "--db", url, "--table", "T-02", "--session", "2026-12-02"]) == 0
    out = capsys.readouterr().out
    assert "selected: 2 record(s)" in out and "turntable T-01" not in out
    assert main(["history", "status", "--db", url, "--table", "T-01"]) == 0
    out = capsys.readouterr().out
    assert "turntable T-01: 2 sessions" in out and "T-02" not in out
    for argv, words in [
        (["list", "--table", "T-09"], "--table T-09: no such turntable in the history"),
        (["export", "--table", "T-01", "--session", "2027-01-01", "-o", str(tmp_path / "x.pq")],
         "--session 2027-01-01: no such session of turntable T-01"),
        (["status", "--session", "2026-12-01"], "does not select by session"),
        (["intervals", "--table", "T-01"], "does not select by table"),
    ]:  # fmt: skip
        r = subprocess.run([sys.executable, "-m", "mcal", "history", *argv, "--db", url],
                           capture_output=True, text=True)  # fmt: skip
        assert r.returncode == 1 and r.stderr.count("\n") == 1 and words in r.stderr, r.stderr
    assert not (tmp_path / "x.pq").exists()
