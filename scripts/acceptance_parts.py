"""Where one acceptance PDF's time goes (docs/performance.md), in this process, after one
report made outside the timing: the corner plot, the rest of the template, WeasyPrint's
parse-cascade-layout (``render``) and its PDF writing, and the garbage collector's time by
generation.

    .venv/bin/python scripts/acceptance_parts.py [--reports 8] [--freeze | --freeze-first]

``--freeze`` calls ``gc.freeze()`` after one report made outside the timing, as a pool worker
does after its first task (mcal.parallel); ``--freeze-first`` calls it before that report, as
a worker did before stop 40 (at its start only, before WeasyPrint was loaded).
Prints one JSON object: the mean of each part over ``--reports`` units [ms] and the
collections of each generation (count, total ms).
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import json
import time

import mcal.bench as bench
from mcal.analysis.attribution.attribute import attribute
from mcal.report import acceptance, plots
from mcal.report.pdf import data_only_fetcher, html_document, pdf_bytes


def main(reports: int, freeze: bool, freeze_first: bool = False) -> dict:
    """The parts' mean times and the collections, as a dict."""
    problem, data = bench.worked_example_fleet(reports + 1, 11)
    one = problem.with_sampler(workers=1)
    results = attribute(one, data)
    results = [dataclasses.replace(r, verdict=bench.with_words(r.verdict)) for r in results]
    head = bench.verdict_file(one, results[:1]).model_copy(update={"units": {}})
    if freeze_first:
        gc.freeze()
    pdf_bytes(acceptance.render_acceptance(results[0], head, "bench"))
    corner_s = [0.0]
    real_corner = plots.corner

    def timed_corner(*args, **kwargs):
        t0 = time.perf_counter()
        try:
            return real_corner(*args, **kwargs)
        finally:
            corner_s[0] += time.perf_counter() - t0

    plots.corner = timed_corner
    collections = {0: [0, 0.0], 1: [0, 0.0], 2: [0, 0.0]}
    started = [0.0]

    def on_gc(phase, info):
        if phase == "start":
            started[0] = time.perf_counter()
        else:
            c = collections[info["generation"]]
            c[0] += 1
            c[1] += time.perf_counter() - started[0]

    if freeze:
        gc.freeze()
    gc.callbacks.append(on_gc)
    parts = {"template_ms": 0.0, "render_ms": 0.0, "write_ms": 0.0}
    try:
        for r in results[1:]:
            t0 = time.perf_counter()
            html = acceptance.render_acceptance(r, head, "bench")
            t1 = time.perf_counter()
            document = html_document(html, data_only_fetcher()).render()
            t2 = time.perf_counter()
            document.write_pdf()
            t3 = time.perf_counter()
            parts["template_ms"] += t1 - t0
            parts["render_ms"] += t2 - t1
            parts["write_ms"] += t3 - t2
    finally:
        gc.callbacks.remove(on_gc)
        plots.corner = real_corner
    parts["template_ms"] -= corner_s[0]
    out = {"reports": reports, "freeze": "first" if freeze_first else "after" if freeze else "no"}
    out["corner_ms"] = round(corner_s[0] / reports * 1e3)
    out.update({k: round(v / reports * 1e3) for k, v in parts.items()})
    out["total_ms"] = sum(v for k, v in out.items() if k.endswith("_ms"))
    out["gc"] = {g: [n, round(t * 1e3)] for g, (n, t) in collections.items()}
    return out


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--reports", type=int, default=8)
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--freeze", action="store_true")
    group.add_argument("--freeze-first", action="store_true")
    args = parser.parse_args()
    print(json.dumps(main(args.reports, args.freeze, args.freeze_first)))
