"""The allocator table of docs/performance.md: one unit's attribution after an engine run (as
on a Dask worker after a sweep), under three glibc malloc settings, each in a fresh process,
alternating, ``--repeats`` times; medians of CPU seconds, minor page faults and system seconds
a unit (units 2-6 of the worked example's fleet), the peak RSS, and the engine's CPU time
for 2·10⁶ samples after the units.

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
import json, resource, sys, time
from mcal.engine import allocator
if sys.argv[1] != "mcal":  # mmap and trim thresholds in bytes
    mmap, trim = map(int, sys.argv[1].split(","))
    allocator.THRESHOLDS = {allocator.M_MMAP_THRESHOLD: mmap, allocator.M_TRIM_THRESHOLD: trim}
from mcal.analysis.attribution import attribute_task
from mcal.bench import bench_model, worked_example_fleet
from mcal.engine.simulate import simulate
problem, data = worked_example_fleet(6, 5, "S")
simulate(bench_model(), 200_000, seed=0)
tasks = [(problem, u, k) for k, u in enumerate(data)]
attribute_task(tasks[0])
r0, c0 = resource.getrusage(resource.RUSAGE_SELF), time.process_time()
for t in tasks[1:]:
    attribute_task(t)
r1, c1 = resource.getrusage(resource.RUSAGE_SELF), time.process_time()
n = len(tasks) - 1
c2 = time.process_time()
simulate(bench_model(), 2_000_000, seed=1)
engine = time.process_time() - c2
print(json.dumps({"cpu": (c1 - c0) / n, "faults": (r1.ru_minflt - r0.ru_minflt) / n,
                  "sys": (r1.ru_stime - r0.ru_stime) / n, "rss": r1.ru_maxrss / 1024,
                  "engine": engine}))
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
        "| engine, 2·10⁶ samples [s CPU] |"
    )
    print("| --- | --- | --- | --- | --- | --- |")
    for name, rs in runs.items():
        med = {k: statistics.median(r[k] for r in rs) for k in rs[0]}
        cpus = ", ".join(f"{r['cpu']:.2f}" for r in rs)
        print(
            f"| {name} | {med['cpu']:.2f} ({cpus}) | {med['faults']:,.0f} | "
            f"{med['sys']:.3f} | {med['rss']:.0f} MB | {med['engine']:.2f} |"
        )


if __name__ == "__main__":
    main()
