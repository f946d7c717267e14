"""A fleet's two stages timed apart (docs/performance.md): the attribution of ``--units`` of
the worked example's units on two workers, then their acceptance PDFs on two workers, as
:func:`mcal.bench.bench_fleet` runs them.

    .venv/bin/python scripts/fleet_stages.py [--units 100] [--repeats 2]

After one unit attributed outside the timing (the kernel and the pool's imports). Prints one
JSON object: each repeat's attribution and PDF times [s] and the units per second with PDFs.
Runs at any revision that has :func:`mcal.bench.worked_example_fleet`, so two revisions can be
timed in turn; that is why it repeats bench_fleet's few lines instead of calling a helper,
and bench_fleet, which runs the attribution once more without the PDFs, does not report the
stages apart.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

import mcal.bench as bench
from mcal.analysis.attribution.attribute import attribute
from mcal.parallel import pmap
from mcal.report.acceptance import acceptance_pdf_task


def main(units: int, repeats: int) -> dict:
    """The stages' times, as a dict."""
    problem, data = bench.worked_example_fleet(units, 11)
    problem = problem.with_sampler(workers=2)
    attribute(problem, data[:1])
    out: dict = {"units": units, "attribution_s": [], "pdfs_s": [], "pdf_units_per_s": []}
    for _ in range(repeats):
        t0 = time.perf_counter()
        results = attribute(problem, data)
        t1 = time.perf_counter()
        results = [dataclasses.replace(r, verdict=bench.with_words(r.verdict)) for r in results]
        head = bench.verdict_file(problem, results[:1]).model_copy(update={"units": {}})
        pmap(acceptance_pdf_task, [(r, head, "bench") for r in results], 2)
        t2 = time.perf_counter()
        out["attribution_s"].append(round(t1 - t0, 2))
        out["pdfs_s"].append(round(t2 - t1, 2))
        out["pdf_units_per_s"].append(round(units / (t2 - t0), 2))
    return out


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--units", type=int, default=100)
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args()
    print(json.dumps(main(args.units, args.repeats)))
