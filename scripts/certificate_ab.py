"""A certificate's render time, this template against another revision's (docs/calibration.md,
Speed): the demo's certificates (``configs/demo.yaml`` on ``configs/demo-station.csv``,
calibrated here), each rendered to PDF/A-3b with the two templates in turn, in one process, so
that the machine's drift hits both alike.

    .venv/bin/python scripts/certificate_ab.py [--against d5074dc] [--repeats 4]
    .venv/bin/python scripts/certificate_ab.py --ua [--repeats 4]

Prints one JSON object: the median and range [s] of each template's renderings (the first
round, which loads the fonts, left out). With ``--ua``, this template rendered with
WeasyPrint's stock user-agent style sheet against mcal's narrowed one
(:func:`mcal.report.pdf.ua_stylesheet`).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import time
from pathlib import Path

import jinja2
import weasyprint

from mcal.report import certificate as C
from mcal.report import format as fmt
from mcal.report import pdf
from mcal.report.pdf import pdf_bytes
from mcal.report.render import environment
from mcal.workflow import calibrate

ROOT = Path(__file__).resolve().parents[1]
TEMPLATES = "mcal/report/templates"


def _environment_at(rev: str) -> jinja2.Environment:
    """The certificate's template and style sheet as they were at ``rev``."""

    def at(name: str) -> str:
        cmd = ["git", "-C", str(ROOT), "show", f"{rev}:{TEMPLATES}/{name}"]
        return subprocess.run(cmd, check=True, capture_output=True, text=True).stdout

    now = environment()
    env = jinja2.Environment(
        loader=jinja2.DictLoader({n: at(n) for n in ("certificate.html", "report.css")}),
        autoescape=True,
        undefined=jinja2.StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
    )
    env.filters.update(now.filters)
    env.globals.update(now.globals)
    return env


def main() -> None:
    """Render the certificates in turn and print the figures."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--against", default="d5074dc", help="the revision to compare with")
    ap.add_argument("--repeats", type=int, default=4)
    ap.add_argument("--ua", action="store_true", help="stock against narrowed UA style sheet")
    args = ap.parse_args()
    r = calibrate(ROOT / "configs/demo.yaml", ROOT / "configs/demo-station.csv")
    config_yaml = r.campaign.resolved_yaml()
    if args.ua:
        envs = {"stock UA sheet": environment(), "narrowed UA sheet": environment()}
    else:
        envs = {args.against: _environment_at(args.against), "now": environment()}
    narrowed = pdf._report_html()
    times: dict[str, list[float]] = {k: [] for k in envs}
    valid = [u for u in r.units if u.valid]
    for rep in range(args.repeats):
        for u in valid:
            # the context of now, with what an older template named otherwise
            ctx = {"pct": fmt.percent, **C.context(u, r.file)}
            files = C.attachments(u, r.file, config_yaml, r.stations[u.serial].lines)
            for name, env in envs.items():
                html = env.get_template("certificate.html").render(**ctx)
                stock = name == "stock UA sheet"
                pdf._report_html = (lambda: weasyprint.HTML) if stock else (lambda: narrowed)
                t0 = time.perf_counter()
                pdf_bytes(html, C.VARIANT, files)
                if rep > 0:  # the first round loads the fonts
                    times[name].append(time.perf_counter() - t0)
    print(
        json.dumps(
            {
                name: {
                    "median_s": round(statistics.median(v), 3),
                    "min_s": round(min(v), 3),
                    "max_s": round(max(v), 3),
                    "renderings": len(v),
                }
                for name, v in times.items()
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
