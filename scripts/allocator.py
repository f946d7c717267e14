"""The allocator table of docs/performance.md: one unit's attribution after an engine run (as
on a Dask worker after a sweep), under three glibc malloc settings, each in a fresh process,
alternating, ``--repeats`` times; medians of CPU seconds, minor page faults and system seconds
a unit (units 2-6 of the worked example's fleet, ``mcal.bench.heap_probe``), and then, in the
same state, the engine and the random-number bound for 2·10⁶ calibrations (best of 3, wall).

    .venv/bin/python scripts/allocator.py [--repeats 4]     # prints a markdown table

Settings: ``mcal`` — engine.allocator's thresholds (mmap 32 MB, trim 64 MB), set at every
run and fit; ``glibc`` — glibc's own adaptive rule (``MCAL_MALLOC_TUNING=0``); ``fixed 128
kB`` — what the previous version set back after every engine run.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys

CHILD = r"""
import json, os, resource, statistics, sys, time
from mcal import runtime
runtime.from_environment(os.environ)  # MCAL_MALLOC_TUNING, as the mcal command line reads it
runtime.adopt(runtime.snapshot())  # a measurement process of mcal's own
from mcal.bench import bench_model, heap_probe, rng_bound
from mcal.engine.simulate import simulate
thresholds = None if sys.argv[1] == "mcal" else tuple(map(int, sys.argv[1].split(",")))
units = heap_probe(6, thresholds)[1:]  # the first unit pays the imports and first pages
def best(fn):
    times = []
    for _ in range(3):
        t0 = time.perf_counter(); fn(); times.append(time.perf_counter() - t0)
    return min(times)
engine = best(lambda: simulate(bench_model(), 2_000_000, seed=1))
bound = best(lambda: rng_bound(2_000_000))
print(json.dumps({"cpu": statistics.mean(u["cpu_s"] for u in units),
                  "faults": statistics.mean(u["faults"] for u in units),
                  "sys": statistics.mean(u["sys_s"] for u in units),
                  "rss": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                  "engine": engine, "bound": bound}))
"""

SETTINGS = {
    "mcal": ({}, "mcal"),
    "glibc": ({"MCAL_MALLOC_TUNING": "0"}, "mcal"),
    "mmap 4 MB, trim 64 MB": ({}, f"{4 << 20},{64 << 20}"),
    "fixed 128 kB": ({}, f"{128 << 10},{128 << 10}"),
}


def main() -> None:
    """Run the settings alternately and print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=4)
    args = ap.parse_args()
    runs: dict[str, list[dict]] = {k: [] for k in SETTINGS}
    for _ in range(args.repeats):
        for name, (env, arg) in SETTINGS.items():
            out = subprocess.run(
                [sys.executable, "-c", CHILD, arg],
                env={**os.environ, **env},
                capture_output=True,
                text=True,
                check=True,
            )
            runs[name].append(json.loads(out.stdout.strip().splitlines()[-1]))
    print(
        "| setting | CPU a unit [s] | page faults a unit | system time a unit [s] | peak RSS "
        "| engine, 2·10⁶ [s] | RNG bound, 2·10⁶ [s] |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for name, rs in runs.items():
        med = {k: statistics.median(r[k] for r in rs) for k in rs[0]}
        cpus = ", ".join(f"{r['cpu']:.2f}" for r in rs)
        print(
            f"| {name} | {med['cpu']:.2f} ({cpus}) | {med['faults']:,.0f} | "
            f"{med['sys']:.3f} | {med['rss']:.0f} MB | {med['engine']:.2f} | {med['bound']:.3f} |"
        )


if __name__ == "__main__":
    main()
