"""What a table cell costs WeasyPrint (docs/calibration.md, Speed): a page with one table of
``rows`` × 8 numeric cells, rendered to PDF with mcal's report style sheet and with none, against
the same page without the rows; CPU time, best of the repeats, in one process, alternated.

    .venv/bin/python scripts/weasyprint_cells.py [--rows 60] [--repeats 6]

Prints one JSON object: per style sheet, the page's time with and without the rows [s] and
the cost of one cell [ms].
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from mcal.report.pdf import html_document

CSS = (Path(__file__).resolve().parents[1] / "mcal/report/templates/report.css").read_text()


def page(rows: int, css: str) -> str:
    """The test page: ``rows`` rows of 8 numeric cells in a certificate-style table."""
    cells = "".join(f'<td class="num">-0.00{i}23</td>' for i in range(8))
    table = '<table class="small fixed">' + f"<tr>{cells}</tr>" * rows + "</table>"
    return f"<html><head><style>{css}</style></head><body>{table}</body></html>"


def main() -> None:
    """Time the pages and print the figures."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--rows", type=int, default=60)
    ap.add_argument("--repeats", type=int, default=6)
    args = ap.parse_args()
    pages = {
        (name, n): page(n, css)
        for name, css in (("report.css", CSS), ("none", ""))
        for n in (0, args.rows)
    }
    best = dict.fromkeys(pages, float("inf"))
    for html in pages.values():
        html_document(html).write_pdf()  # fonts loaded
    for _ in range(args.repeats):
        for key, html in pages.items():
            t0 = time.process_time()
            html_document(html).write_pdf()
            best[key] = min(best[key], time.process_time() - t0)
    out = {}
    for name in ("report.css", "none"):
        empty, full = best[name, 0], best[name, args.rows]
        out[name] = {
            "empty_s": round(empty, 3),
            f"rows_{args.rows}_s": round(full, 3),
            "ms_per_cell": round(1000 * (full - empty) / (8 * args.rows), 3),
        }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
