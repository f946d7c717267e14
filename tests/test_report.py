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
from mcal.cli import main
from mcal.config import resolve
from mcal.physics.coefficients import COEFFICIENTS
from mcal.report import CampaignReport, render_campaign
from mcal.report.acceptance import render_acceptance
from mcal.report.campaign import from_folder
from mcal.report.pdf import pdf_bytes, write_pdf
from mcal.report.plots import sweep_curves

from .conftest import base_config

ROOT = __import__("pathlib").Path(__file__).parents[1]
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


def test_chinese_text_without_a_chinese_font_warns_and_still_renders(monkeypatch):
    """mcal's behaviour when the machine lacks the font (not whether this machine has it):
    a warning naming the package to install, and a PDF all the same."""
    import warnings

    from mcal.report import pdf

    html = f"<p>{CHINESE}</p>"
    monkeypatch.setattr(pdf, "cjk_font_available", lambda: False)
    with pytest.warns(UserWarning, match="fonts-wqy-microhei"):
        data = pdf_bytes(html)
    assert data.startswith(b"%PDF")
    monkeypatch.setattr(pdf, "cjk_font_available", lambda: True)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        pdf_bytes(html)
        pdf_bytes("<p>only Latin text</p>")  # no Chinese, no warning either way


def test_html_render_holds_the_numbers_of_summary_json(campaign_dir):
    """The printed overall pass rate is the fraction of calibrations whose every estimate is
    within its tolerance — counted here from the per-sample estimates and the tolerances of
    base_config (not read back from summary.json, which the report is made from) — to the
    printed digits."""
    import pandas as pd

    summary = json.loads((campaign_dir / "summary.json").read_text())
    html = render_campaign(from_folder(campaign_dir))
    printed = re.search(
        r"Pass rate under the decision rule, all coefficients: <b>([0-9.]+) %</b>", html
    ).group(1)
    decimals = len(printed.split(".")[1]) if "." in printed else 0
    est = pd.read_parquet(campaign_dir / "samples.parquet")
    unit = base_config()["unit"]
    k0, k1 = np.array(unit["k0"]), np.array(unit["k1"])
    ok = np.ones(len(est), bool)
    for i, axis in enumerate("xyz"):  # k0 ± 1e-4, k1 ± 5e-5·k1, E within ±8e-5 (simple rule)
        ok &= np.abs(est[f"est_k0_{axis}"] - k0[i]) <= 1e-4
        ok &= np.abs(est[f"est_k1_{axis}"] - k1[i]) <= 5e-5 * abs(k1[i])
    for name in ("xy", "xz", "yx", "yz", "zx", "zy"):
        ok &= np.abs(est[f"est_E_{name}"]) <= 8e-5
    assert float(printed) == pytest.approx(round(100 * ok.mean(), decimals), abs=10**-decimals / 2)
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
    # No temporary left; the manifest still describes the first report.
    assert sorted(p.name for p in tmp_path.iterdir()) == ["manifest.json", "report.pdf"]
    import hashlib

    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert manifest["files"]["report.pdf"]["sha256"] == hashlib.sha256(first).hexdigest()
    monkeypatch.undo()
    write_pdf("<p>second</p>", target)
    assert "second" in pdf_text(target)[0][0]


def test_reports_build_offline_and_open_no_url(monkeypatch):
    """Only data: URLs are opened: file:, http: and https: resources are refused before
    anything is opened, and the report still renders (without them)."""
    import urllib.request

    from mcal.report.pdf import data_only_fetcher

    opened = []
    real_open = urllib.request.OpenerDirector.open

    def spy(self, req, *a, **kw):
        opened.append(getattr(req, "full_url", req))
        return real_open(self, req, *a, **kw)

    monkeypatch.setattr(urllib.request.OpenerDirector, "open", spy)
    html = (
        '<style>p { background: url("file:///etc/passwd") }</style><p>x</p>'
        '<img src="http://example.invalid/logo.png"><img src="https://example.invalid/a.png">'
        '<img src="file:///etc/hostname">'
    )
    data = pdf_bytes(html)
    assert data.startswith(b"%PDF")
    assert not [u for u in opened if not str(u).startswith("data:")]
    fetcher = data_only_fetcher()
    for url in ("file:///etc/passwd", "http://example.invalid/", "https://example.invalid/"):
        with pytest.raises(ValueError, match="open no URL"):
            fetcher.fetch(url)
    assert fetcher.fetch("data:text/plain;base64,eA==").read() == b"x"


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
        CampaignReport(result.record, result.preview, result.campaign.resolved_yaml())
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


@pytest.fixture(scope="module")
def attributed():
    """The worked example's SN-B (tilted by 4500″) attributed, and the file around it."""
    import mcal

    res = mcal.infer(
        mcal.load_config(ROOT / "configs" / "xu2019-attribution.yaml"),
        ROOT / "configs" / "xu2019-measured.csv",
    )
    return res


def test_acceptance_layout_from_a_real_attribution(tmp_path, attributed):
    unit = next(u for u in attributed.units if u.verdict.serial == "SN-B")
    html = render_acceptance(unit, attributed.file, "configs/xu2019-measured.csv")
    assert "SUSPECT TURNTABLE" in html
    path = write_pdf(html, tmp_path / "acceptance_SN-B.pdf")
    pages, reader = pdf_text(path)
    text = " ".join("\n".join(pages).split())
    for part in (
        "SN-B",
        "FAIL ✗",
        "PASS ✓",
        "Is the table beyond its levelling spec",
        "> 99.9 %",
        "What changed in the unit",
        "P(changed)",
        "Fit check",
        "Prior sensitivity",
        "prior_beyond_spec doubled",
        "Decision rule",
        "tested by",
        "reviewed by",
        # the data alone decide the cause: no two changes explain a tilt in three angles
        "Can the cause be told from the data alone? Yes",
    ):
        assert part in text, part
    assert text.count("FAIL ✗") == 2  # E_xy = 0.0255 and E_yz = 0.0224 exceed 0.02
    assert all(embedded_fonts(reader).values())
    # P(changed) is drawn as a bar per coefficient in the table (HTML, no figure): its
    # width is the probability, the threshold and the prior marked on every bar.
    v = unit.verdict
    for name, c in v.coefficients.items():
        assert f'style="width: {100 * c.p_changed:.2f}%"' in html, name
    assert html.count(f'class="mark threshold" style="left: {100 * v.threshold:.2f}%"') == 12
    assert html.count(f'class="mark prior" style="left: {100 * v.p_change:.2f}%"') == 12
    assert html.count("<img") == 1  # the corner plot only


def _text_outside_its_cell(document) -> list[tuple[str, float]]:
    """Every text run in a table cell of a rendered WeasyPrint document that ends past the
    cell's content box, with how far [px]."""
    from weasyprint.formatting_structure import boxes

    out = []
    for page in document.pages:
        for cell in page._page_box.descendants():
            if not isinstance(cell, boxes.TableCellBox):
                continue
            right = cell.content_box_x() + cell.width
            for text in cell.descendants():
                if isinstance(text, boxes.TextBox) and text.position_x + text.width > right + 0.01:
                    out.append((text.text, text.position_x + text.width - right))
    return out


def test_acceptance_tables_hold_their_text(attributed):
    """The acceptance report's tables have fixed column widths (WeasyPrint's automatic table
    layout measured every cell twice): for the worked example's three units and a unit whose
    data fit no explanation (the withheld layout), no text runs past its cell."""
    from mcal.analysis.attribution.attribute import UnitData, attribute, coefficients_from_raw
    from mcal.report.pdf import html_document
    from mcal.workflow.pilot import inference_problem

    from .test_inference import CONFIG, simulate_measurement

    p = inference_problem(mcal.load_config(CONFIG))
    rng = np.random.default_rng(5)
    _, raw = simulate_measurement(p, p.unit.reference, [0, 0, 0], rng, raw=True)
    raw = raw.copy()
    raw[4, 1] += 1000 * p.noise.white  # one output off by 1000 σ: a misfit
    misfit = attribute(p, [UnitData("misfit", coefficients_from_raw(p, raw), raw)])[0]
    assert misfit.verdict.withheld
    for unit in [*attributed.units, misfit]:
        html = render_acceptance(unit, attributed.file, "configs/xu2019-measured.csv")
        assert html.count('class="small fixed') >= 2
        assert _text_outside_its_cell(html_document(html).render()) == [], unit.verdict.serial


def test_acceptance_markup_in_a_serial_is_text(attributed):
    from dataclasses import replace as dc_replace

    unit = attributed.units[0]
    bad = dc_replace(unit, verdict=unit.verdict.model_copy(update={"serial": "<b>x</b> & y"}))
    html = render_acceptance(bad, attributed.file)
    assert "&lt;b&gt;x&lt;/b&gt; &amp; y" in html and "<b>x</b>" not in html


@pytest.mark.parametrize(
    ("value", "U", "printed"),
    [
        # the certificate line: 0.00019529999 ± 5.39e-06 printed with 11 digits
        (0.00019529999, 5.39e-6, ("0.0001953", "0.0000054")),
        (0.00019529999, 5.31e-6, ("0.0001953", "0.0000054")),  # U rounds *up*
        (1000.00441, 0.0044, ("1000.0044", "0.0044")),
        (1000.00441, 0.00441, ("1000.0044", "0.0045")),
        (2.2e-5, 9.96e-6, ("0.000022", "0.000010")),  # up to the next decade: 1.0e-5
        (12.345, 0.1, ("12.35", "0.10")),  # half away from zero
        (-0.33333, 0.55, ("-0.33", "0.55")),
        (749.99, 391.0, ("750", "400")),
        (5e-9, 1.234e-10, ("5.00e-9", "1.3e-10")),  # scientific, same decimal place
    ],
)
def test_results_are_rounded_as_gum_and_ilac_p14_ask(value, U, printed):
    """GUM 7.2.6 / ILAC-P14 §5.4: U to two significant digits rounded up, the value to the
    same decimal place; what the certificate and the acceptance report print."""
    from decimal import Decimal

    from mcal.report.format import result

    v_text, U_text = result(value, U)
    assert (v_text, U_text) == printed
    assert float(U_text) >= U  # never smaller than the computed U
    # the same decimal place: the two texts' last digits are at one power of ten
    assert Decimal(v_text).as_tuple().exponent == Decimal(U_text).as_tuple().exponent


@pytest.mark.parametrize(
    ("p", "text"),
    [(0.0, "< 0.01 %"), (1e-12, "< 0.01 %"), (0.99999, "> 99.99 %"), (1.0, "> 99.99 %"),
     (0.5, "50.00 %"), (1e-4, "0.01 %"), (0.9999, "99.99 %")],
)  # fmt: skip
def test_a_computed_probability_is_never_printed_as_a_certainty_it_is_not(p, text):
    """p_c = 1 − 1e-12 is not "100.00 %" and a risk of 1e-12 is not "0.00 %"; nor is a tail
    that underflowed to exactly 0 (a value 450 U beyond its limit) "0 %"."""
    from mcal.report import format as fmt

    assert fmt.bounded_percent(p) == text


def test_the_campaign_report_reads_typed_records_the_same_from_a_run_and_from_its_folder(
    tmp_path,
):
    """The campaign report is built from the typed summary and the typed config: a run's own
    records (its Campaign's spec, no YAML parsed) and the same run read back from its folder
    (summary.json and config.yaml validated) give the same HTML, budget and GUM table
    included. A sweep with a budget and a turntable source exercises every section.
    """
    from mcal.report.campaign import from_folder

    cfg = base_config(
        tilt={"convention": "body", "equal": 0},
        noise={"white": 1e-4},
        sweep={"tilt": [10, 1000]},
        turntable={"position_error": {"dist": "normal", "sigma": 5}},
    )
    cfg["monte_carlo"] = {"samples": 4000, "budget": True, "budget_samples": 4000}
    cfg["output"]["dir"] = str(tmp_path / "run")
    result = mcal.run(mcal.load_config(cfg))
    result.save(tmp_path / "run", report=False)
    issued = "2026-12-24 00:00 UTC"
    own = CampaignReport(
        result.record,
        result.preview,
        result.campaign.resolved_yaml(),
        issued,
        config_spec=result.campaign.spec,
    )
    html = render_campaign(own)
    assert "GUM validated" in html and "Figure S" in html
    import dataclasses

    back = dataclasses.replace(from_folder(tmp_path / "run"), issued=issued)
    assert back.config_spec is None  # the folder's config.yaml is the source here
    assert render_campaign(back) == html


def _layout(document) -> list[tuple]:
    """Every box of every page, margin boxes included: its kind, position, size and text,
    exactly (a fingerprint of the layout; the same renderer on the same input repeats itself
    to the bit)."""
    return [
        (type(box).__name__, box.position_x, box.position_y, box.width, box.height)
        + (getattr(box, "text", None),)
        for page in document.pages
        for box in page._page_box.descendants()
    ]


def test_the_narrowed_user_agent_sheet_lays_out_every_report_box_for_box(campaign_dir, attributed):
    """Issue 24 item 11 (certificates under 0.5 s): mcal's reports render with WeasyPrint's
    HTML5 user-agent sheet minus its universal pseudo-element rules (`::marker` scoped to li,
    the footnote and note rules left out), which its cascade matched on every element. Each
    kind of report — campaign, acceptance, certificate, invalid-measurement report and fleet
    summary, from real runs — has the same boxes at the same places with the same text, on
    the same pages, and the same PDF outline, as with the stock sheet. The fingerprint is not
    blind: a list item that is not an li, whose marker the narrowed sheet does not style (its
    letter then takes the item's upper case), changes it."""
    weasyprint = pytest.importorskip("weasyprint")
    from mcal.report.certificate import (
        invalid_context,
        render_certificate,
        summary_context,
        unit_file,
    )
    from mcal.report.pdf import data_only_fetcher, html_document, ua_stylesheet
    from mcal.report.render import render

    assert ua_stylesheet() is not None  # the pinned WeasyPrint's sheet has the five rules once
    templates = ROOT / "mcal" / "report" / "templates"
    for path in templates.iterdir():  # what the narrowing relies on
        text = path.read_text()
        assert "footnote" not in text and "list-item" not in text and "note-" not in text
    r = mcal.calibrate(ROOT / "configs/demo.yaml", ROOT / "configs/demo-station.csv")
    valid = next(u for u in r.units if u.valid)
    invalid = next(u for u in r.units if not u.valid)  # ST-04, exchanged positions
    assert r.units[0].decision is not None
    htmls = {
        "campaign": render_campaign(from_folder(campaign_dir)),
        "acceptance": render_acceptance(
            next(u for u in attributed.units if u.verdict.serial == "SN-B"), attributed.file
        ),
        "certificate": render_certificate(valid, unit_file(valid, r.file)),
        "invalid": render(
            "invalid.html", **invalid_context(invalid, unit_file(invalid, r.file), 1e-6)
        ),
        "summary": render(
            "calibration_summary.html",
            **summary_context(r.file, r.units, resolve.limits(r.campaign)),
        ),
    }
    item = htmls["invalid"].replace(
        "<h2>",
        '<div style="display: list-item; list-style: lower-alpha inside; '
        'text-transform: uppercase">an item</div><h2>',
        1,
    )
    for name, html in {**htmls, "item": item}.items():
        stock = weasyprint.HTML(string=html, url_fetcher=data_only_fetcher()).render()
        ours = html_document(html).render()
        same = _layout(ours) == _layout(stock)
        assert same == (name != "item"), name
        if name != "item":
            assert len(ours.pages) == len(stock.pages) > 0
            assert ours.make_bookmark_tree() == stock.make_bookmark_tree(), name


def test_a_large_fleets_strip_is_one_image_inside_vector_axes():
    """The fleet summary's strip plots: up to FLEET_VECTOR_UNITS units every marker and bar
    is a vector path; beyond it they are embedded images (WeasyPrint draws SVG a path at a
    time: 200 units' strips took 7 s of the summary), with the axes, limits and labels still
    vector, the same bytes on every call, and the image's pixels showing the bars."""
    import base64
    import io
    from types import SimpleNamespace

    from PIL import Image

    from mcal.report.plots import FLEET_VECTOR_UNITS, fleet_strip

    lower, upper = np.full(12, -1e-3), np.full(12, 1e-3)
    names = ("k0_x", "k0_y", "k0_z")

    def fleet(n):
        rng = np.random.default_rng(3)
        coef = lambda: SimpleNamespace(value=rng.normal(0, 4e-4), U=2e-4)  # noqa: E731
        return [SimpleNamespace(coefficients={k: coef() for k in names}) for _ in range(n)]

    small = fleet_strip(fleet(FLEET_VECTOR_UNITS), names, lower, upper, "k0")
    large = fleet_strip(fleet(FLEET_VECTOR_UNITS + 1), names, lower, upper, "k0")
    assert "<image" not in small and small.count("<path") > 3 * FLEET_VECTOR_UNITS
    assert 1 <= large.count("<image") <= len(names)  # matplotlib merges adjacent rasterised artists
    assert large.count("<path") < small.count("<path") / 3  # 41 units' paths: ~2 a marker
    assert large == fleet_strip(fleet(FLEET_VECTOR_UNITS + 1), names, lower, upper, "k0")
    png = base64.b64decode(large.split('xlink:href="data:image/png;base64,')[1].split('"')[0])
    pixels = np.asarray(Image.open(io.BytesIO(png)).convert("L"))
    # the markers and bars are drawn in it: 123 markers of 2.5 pt are each about 7 px across
    # at 200 dpi, some 4000 dark pixels before the bars; 500 is a floor an empty image fails
    assert (pixels < 200).sum() > 500


@pytest.mark.parametrize(
    ("p", "text"),
    [(1e-3, "0.1 %"), (9.99e-4, "< 0.1 %"), (0.999, "99.9 %"), (0.9991, "> 99.9 %"),
     (0.0, "< 0.1 %"), (1.0, "> 99.9 %"), (None, "—")],
)  # fmt: skip
def test_the_attributions_percentages_are_bounds_at_their_last_digit(p, text):
    """The attribution's one-decimal percentages (wording.pct), which the certificates'
    two-decimal ones share: at and just past the last printed digit, a probability is a value
    on one side and a bound on the other, compared as a probability (1e-3 is "0.1 %")."""
    from mcal.analysis.attribution.wording import pct, stated

    assert pct(p) == text
    assert stated(p) == (text if text[0] in "<>—" else f"= {text}")


def test_a_laid_out_figures_png_is_matplotlibs_pixels_as_rgb_and_keeps_transparency():
    """``to_png(fig, tight=False)`` draws on the figure's Agg canvas and writes RGB at zlib
    level 1 (WeasyPrint re-encodes every PNG; an RGBA one twice). Against matplotlib's own
    ``savefig`` of the same figure: the same size, dpi and pixels; a figure with a
    transparent background keeps its alpha channel."""
    import io

    from matplotlib.figure import Figure
    from PIL import Image

    from mcal.report.plots import to_png

    def figure(transparent: bool):
        fig = Figure(figsize=(2.0, 1.5))
        ax = fig.subplots()
        ax.plot(np.linspace(0, 1, 50), np.linspace(0, 1, 50) ** 2, ".", alpha=0.4)
        ax.set_title("α β γ")
        if transparent:
            fig.patch.set_alpha(0.0)
        return fig

    for transparent in (False, True):
        reference = io.BytesIO()
        figure(transparent).savefig(reference, format="png", dpi=120)
        want = Image.open(reference)
        got = Image.open(io.BytesIO(to_png(figure(transparent), dpi=120, tight=False)))
        assert got.size == want.size == (240, 180)
        assert round(got.info["dpi"][0]) == 120
        assert got.mode == ("RGBA" if transparent else "RGB")
        assert np.array_equal(np.asarray(got), np.asarray(want.convert(got.mode)))


def test_a_corner_plot_drawn_again_on_the_processs_figure_has_a_fresh_figures_pixels():
    """``plots.corner`` keeps one figure per size and draws each plot on it again (its axes
    and ticks were half of a corner plot's time). Whatever was drawn before — other scales,
    signs, sample counts, spec lines in and out of view, truths, another size between — each
    plot has the pixels of the same plot on a new figure (the path taken while another thread
    holds the figure, forced here by holding its lock)."""
    import io

    from PIL import Image

    from mcal.report import plots

    rng = np.random.default_rng(7)
    cases = [
        (rng.normal(size=(3000, 3)) * [3.0, 5.0, 8.0], None, 10.0),
        (rng.normal(size=(800, 3)) * [2e3, 40.0, 1e-2] + [-5e3, 7.0, 0.1], [-5e3, 7.0, 0.1], 10.0),
        (rng.standard_t(3, size=(5000, 2)) * 20.0, None, 30.0),
        (rng.normal(size=(2000, 3)) * 0.5 + 12.0, [12.0, 11.0, 13.0], None),
        (np.abs(rng.normal(size=(1500, 3))) * 300.0, None, 10.0),
    ]
    labels = ["α [″]", "β [″]", "γ [″]"]

    def pixels(png: bytes) -> np.ndarray:
        return np.asarray(Image.open(io.BytesIO(png)))

    for x, truths, spec in cases + cases[::-1]:
        kw = dict(levels=(0.5, 0.95), truths=truths, spec=spec)
        drawn_again = plots.corner(x, labels[: x.shape[1]], **kw)
        figure = plots._CORNER_FIGURES[x.shape[1]]
        with plots._CORNER_LOCK:
            fresh = plots.corner(x, labels[: x.shape[1]], **kw)
        assert plots._CORNER_FIGURES[x.shape[1]] is figure  # the fresh one was not kept
        assert np.array_equal(pixels(drawn_again), pixels(fresh))
    assert sorted(plots._CORNER_FIGURES) == [2, 3]


def test_a_corner_plots_panels_line_up_and_show_the_spec_lines_near_the_samples():
    """Each angle's axis is the same on every panel of its column and row: the samples'
    extremes, widened (2 % beyond the line) to show a ±spec line that lies within one span of
    them; a line further off is not drawn and does not widen the axis."""
    from mcal.report import plots

    rng = np.random.default_rng(3)
    x = rng.normal(size=(2000, 3)) * [3.0, 0.2, 40.0] + [0.0, 5.0, 0.0]
    plots.corner(x, ["α", "β", "γ"], spec=10.0)
    axes = np.asarray(plots._CORNER_FIGURES[3].axes).reshape(3, 3)
    lo, hi = x.min(axis=0), x.max(axis=0)
    # α: both lines within a span (spread ≈ 22) -> shown; β: 5 ± 0.7, 10 is over 5 spans away
    # -> not shown; γ: the lines lie inside the samples -> the extremes exactly
    width = max(hi[0], 10.0) - min(lo[0], -10.0)
    want = [
        (
            min(lo[0], -10.0 - 0.02 * width) if lo[0] > -10 else lo[0],
            max(hi[0], 10.0 + 0.02 * width) if hi[0] < 10 else hi[0],
        ),
        (lo[1], hi[1]),
        (lo[2], hi[2]),
    ]
    for i in range(3):
        dashed = [ln.get_xdata()[0] for ln in axes[i, i].lines if ln.get_linestyle() == "--"]
        assert sorted(dashed) == ([] if i == 1 else [-10.0, 10.0])
        for ax in axes[i:, i]:
            assert ax.get_xlim() == pytest.approx(want[i], rel=1e-12)
        for ax in axes[i, :i]:
            assert ax.get_ylim() == pytest.approx(want[i], rel=1e-12)
