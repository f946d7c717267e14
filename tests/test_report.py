"""Reports: HTML from jinja2 (no PDF engine), PDFs with WeasyPrint, atomic and offline.

Sources: issue 'PDF reports' (the sections a reviewer signs), DESIGN §3 (file names).
"""

from __future__ import annotations

import json
import re
import subprocess
import sys

import numpy as np
import pypdf
import pytest
import yaml

import mcal
from mcal.analysis.verdict import AcceptanceResult, AngleInterval, CoefficientCheck
from mcal.cli import main
from mcal.physics.coefficients import COEFFICIENTS
from mcal.report import CampaignReport, render_campaign
from mcal.report.acceptance import render_acceptance
from mcal.report.campaign import from_folder
from mcal.report.pdf import cjk_font_available, pdf_bytes, write_pdf
from mcal.report.plots import sweep_curves

from .conftest import base_config

CHINESE = "转台不水平度误差对加速度计标定精度影响分析"


def pdf_text(path) -> tuple[list[str], pypdf.PdfReader]:
    reader = pypdf.PdfReader(str(path))
    return [p.extract_text() for p in reader.pages], reader


def embedded_fonts(reader: pypdf.PdfReader) -> dict[str, bool]:
    """Font name -> embedded (has a FontFile stream), over all pages (Type0 descendants too)."""
    out = {}
    for page in reader.pages:
        fonts = page.get("/Resources", {}).get("/Font", {})
        for ref in fonts.values():
            font = ref.get_object()
            fonts_to_check = [font]
            if "/DescendantFonts" in font:
                fonts_to_check += [d.get_object() for d in font["/DescendantFonts"]]
            for f in fonts_to_check:
                desc = f.get("/FontDescriptor")
                if desc is None:
                    continue
                desc = desc.get_object()
                out[str(f.get("/BaseFont"))] = any(
                    k in desc for k in ("/FontFile", "/FontFile2", "/FontFile3")
                )
    return out


@pytest.fixture(scope="module")
def campaign_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("campaign")
    cfg = base_config(description=f"{CHINESE} — 测试", name="report-test")
    cfg["unit"]["serial"] = "SN-<script>alert(1)</script> & co"
    cfg["output"]["dir"] = str(d)
    p = d / "campaign.yaml"
    p.write_text(yaml.safe_dump(cfg, allow_unicode=True), encoding="utf-8")
    assert main(["run", str(p)]) == 0
    return d


def test_a_cjk_font_is_installed():
    assert cjk_font_available(), "no font covers Chinese: run 'make fonts' (fonts-wqy-microhei)"


def test_html_render_holds_the_numbers_of_summary_json(campaign_dir):
    summary = json.loads((campaign_dir / "summary.json").read_text())
    html = render_campaign(from_folder(campaign_dir))
    entry = summary["results"][0]
    # The printed overall pass rate equals the stored one to the printed digits.
    printed = re.search(r"Pass rate, all coefficients: <b>([0-9.]+) %</b>", html).group(1)
    decimals = len(printed.split(".")[1]) if "." in printed else 0
    assert float(printed) == pytest.approx(
        round(100 * entry["pass_all"]["rate"], decimals), abs=10**-decimals / 2
    )
    assert decimals >= 1  # n = 2000: se ≈ 1 %, two digits of it
    for name in COEFFICIENTS:
        assert f"<td>{name}</td>" in html
    assert summary["config_sha256"] in html


def test_markup_in_serial_and_description_comes_out_as_text(campaign_dir):
    html = render_campaign(from_folder(campaign_dir))
    assert "<script>" not in html
    assert "SN-&lt;script&gt;alert(1)&lt;/script&gt; &amp; co" in html
    pages, _ = pdf_text(campaign_dir / "report.pdf")
    assert "SN-<script>alert(1)</script> & co" in pages[0]


def test_campaign_pdf_sections_pages_fonts_and_chinese(campaign_dir):
    pages, reader = pdf_text(campaign_dir / "report.pdf")
    text = "\n".join(pages)
    for section in (
        "1 Inputs",
        "1.1 Unit: nominal coefficients",
        "1.2 Scheme",
        "1.3 Tilt",
        "1.4 Noise",
        "1.5 Tolerances",
        "2 Results",
        "Appendix: resolved",
    ):
        assert section in text, section
    assert "report-test" in pages[0]
    assert CHINESE in text.replace("\n", "")
    n = len(reader.pages)
    assert 5 <= n <= 9
    assert f"page {n} of {n}" in pages[-1] and f"page 1 of {n}" in pages[0]
    summary = json.loads((campaign_dir / "summary.json").read_text())
    assert summary["config_sha256"] in pages[-1].replace("\n", "")
    fonts = embedded_fonts(reader)
    assert fonts and all(fonts.values()), fonts
    assert any("WenQuanYi" in f or "CJK" in f for f in fonts), fonts


def test_report_rebuilds_from_saved_results(campaign_dir, capsys):
    before = pdf_text(campaign_dir / "report.pdf")[0]
    (campaign_dir / "report.pdf").unlink()
    assert main(["report", str(campaign_dir)]) == 0
    after = pdf_text(campaign_dir / "report.pdf")[0]
    strip = re.compile(r"\d{4}-\d\d-\d\d \d\d:\d\d UTC")
    assert [strip.sub("", p) for p in after] == [strip.sub("", p) for p in before]


def test_report_on_a_folder_without_results_is_a_one_line_error(tmp_path):
    r = subprocess.run(
        [sys.executable, "-m", "mcal", "report", str(tmp_path)], capture_output=True, text=True
    )
    assert r.returncode == 1
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "summary.json" in lines[0] and "mcal run" in lines[0]
    assert not (tmp_path / "report.pdf").exists()


def test_existing_report_is_replaced_atomically(tmp_path, monkeypatch):
    target = tmp_path / "report.pdf"
    write_pdf("<p>first</p>", target)
    first = target.read_bytes()

    import mcal.io.atomic as atomic

    def broken_replace(src, dst):
        raise KeyboardInterrupt  # the build is interrupted just before the rename

    monkeypatch.setattr(atomic.os, "replace", broken_replace)
    with pytest.raises(KeyboardInterrupt):
        write_pdf("<p>second</p>", target)
    assert target.read_bytes() == first
    assert [p.name for p in tmp_path.iterdir()] == ["report.pdf"]  # no temporary left
    monkeypatch.undo()
    write_pdf("<p>second</p>", target)
    assert "second" in pdf_text(target)[0][0]


def test_reports_build_offline():
    from weasyprint.urls import FatalURLFetchingError

    with pytest.raises(FatalURLFetchingError):
        pdf_bytes('<p>x</p><img src="http://example.invalid/logo.png">')


def test_plots_are_deterministic():
    a = sweep_curves([1, 10, 100], {"x": [1e-6, 1e-5, 1e-4]}, "y", "t")
    b = sweep_curves([1, 10, 100], {"x": [1e-6, 1e-5, 1e-4]}, "y", "t")
    assert a == b
    assert "<text" not in a  # text drawn as paths
    assert "dc:date" not in a


def test_sweep_report_has_curves_and_table(tmp_path):
    cfg = base_config(
        tilt={"convention": "body", "equal": 0},
        noise={"white": 0.0},
        sweep={"tilt": [1, 10, 100, 1000, 3000, 6000]},
    )
    cfg["monte_carlo"] = {"samples": 2}
    cfg["output"]["dir"] = str(tmp_path)
    result = mcal.run(mcal.load_config(cfg))
    html = render_campaign(
        CampaignReport(result.summary, result.preview, result.campaign.resolved_yaml())
    )
    assert "2.1 Sweep over α = β = γ [arcsec]" in html
    assert html.count("Figure S") == 3
    assert "Per-value tables and histograms are given for sweeps of at most 4 values" in html


def test_reproduction_report(tmp_path, capsys):
    assert main(["reproduce", "xu2019", "-o", str(tmp_path)]) == 0
    pages, reader = pdf_text(tmp_path / "report.pdf")
    text = "\n".join(pages)
    for section in (
        "1 Table 1 side by side",
        "2 Fitted misalignments",
        "3 Figures 5-7 redrawn",
        "4 What the bias columns are",
        "5 The text's two claims",
        "6 Errata of the printed rotation matrices",
    ):
        assert section in text, section
    assert "all six columns reproduced within the printed precision" in text.replace("\n", " ")
    assert "−sin β cos α cos γ + sin α sin γ" in text.replace("\n", " ")
    assert all(embedded_fonts(reader).values())


def hand_made_acceptance(**over) -> AcceptanceResult:
    checks = tuple(
        CoefficientCheck(
            name=n,
            unit="rad" if n.startswith("E") else "g",
            measured=v,
            lower=-0.02 if n.startswith("E") else None,
            upper=0.02 if n.startswith("E") else None,
            tolerance="±0.02 rad" if n.startswith("E") else None,
            passed=(abs(v) <= 0.02) if n.startswith("E") else None,
            p_within=0.97 if n.startswith("E") else None,
            corrected=(0.0033, 0.0031, 0.0035) if n.startswith("E") else None,
        )
        for n, v in zip(
            COEFFICIENTS,
            [1e-3] * 3 + [1.0] * 3 + [0.0253, -0.016, -0.012, 0.0203, 0.016, -0.016],
            strict=True,
        )
    )
    rng = np.random.default_rng(0)
    base = dict(
        serial="SN-4500",
        campaign="xu2019-attribution",
        description="工作示例 worked example",
        form="normalised",
        convention="body",
        scheme="xu2019",
        checks=checks,
        verdict="suspect-turntable",
        p_turntable=0.998,
        p_unit=0.002,
        p_tilt_beyond_spec=1.0,
        p_within_all=0.97,
        threshold=0.95,
        credible=0.9,
        turntable_spec_arcsec=10.0,
        tilt=(
            AngleInterval("alpha", 4500, 4490, 4510, True),
            AngleInterval("beta", 4500, 4491, 4509, True),
            AngleInterval("gamma", 4500, 4480, 4520, True, "weakly constrained"),
        ),
        recommendation="Re-level the turntable and recalibrate.",
        warnings=("hand-made result for the layout test",),
        diagnostics={
            "walkers": 32,
            "steps": 5000,
            "acceptance fraction": "0.34",
            "converged": "yes",
        },
        posterior=rng.normal(4500, 5, (3000, 3)),
        posterior_labels=("α [″]", "β [″]", "γ [″]"),
        config_sha256="0" * 64,
    )
    base.update(over)
    return AcceptanceResult(**base)


def test_acceptance_template_layout_from_a_hand_made_result(tmp_path):
    acc = hand_made_acceptance()
    html = render_acceptance(acc)
    assert "SUSPECT TURNTABLE" in html
    path = write_pdf(html, tmp_path / "acceptance_SN-4500.pdf")
    pages, reader = pdf_text(path)
    text = "\n".join(pages)
    for part in (
        "SN-4500",
        "FAIL ✗",
        "PASS ✓",
        "P(turntable | data)",
        "99.80 %",
        "Decision rule",
        "tested by",
        "reviewed by",
        "Corrected coefficients",
        "工作示例",
    ):
        assert part in text, part
    assert text.count("FAIL ✗") == 2  # E_xy = 0.0253 and E_yz = 0.0203 exceed 0.02
    assert all(embedded_fonts(reader).values())


def test_acceptance_without_posterior_says_so():
    html = render_acceptance(hand_made_acceptance(posterior=None, verdict="inconclusive"))
    assert "No posterior samples" in html and "INCONCLUSIVE" in html
