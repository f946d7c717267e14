"""Attribution's speed per kernel and sampler (docs/performance.md, issue 22).

    .venv/bin/python scripts/attribution_speed.py numba importance 40   # the defaults
    .venv/bin/python scripts/attribution_speed.py numpy emcee 40        # the first version's

Four of the worked example's units (configs/xu2019-attribution.yaml) attributed serially after
one warm-up, each timed; then :func:`mcal.bench.bench_fleet` with ``UNITS`` units on two
workers, without and with their acceptance PDFs. Prints one JSON line.
"""

from __future__ import annotations

import json
import sys
import time

import mcal.bench as bench
from mcal.analysis.attribution.attribute import attribute


def main(kernel: str, sampler: str, units: int) -> dict:
    """The four single-unit times and the fleet figures, as a dict."""
    problem, data = bench.worked_example_fleet(max(units, 4), 11)
    one = problem.with_sampler(kernel=kernel, sampler=sampler, workers=1)
    attribute(one, data[:1])
    times = []
    for u in data[:4]:
        t0 = time.perf_counter()
        attribute(one, [u])
        times.append(round(time.perf_counter() - t0, 3))
    fleet_problem = problem.with_sampler(kernel=kernel, sampler=sampler, workers=2)
    original = bench.worked_example_fleet
    bench.worked_example_fleet = lambda n, seed, prefix="F": (
        fleet_problem,
        original(n, seed, prefix)[1],
    )
    try:
        fleet = bench.bench_fleet(units)
    finally:
        bench.worked_example_fleet = original
    return {"kernel": kernel, "sampler": sampler, "unit_s": times, **fleet}


if __name__ == "__main__":
    kernel, sampler, units = sys.argv[1], sys.argv[2], int(sys.argv[3])
    print(json.dumps(main(kernel, sampler, units)))
