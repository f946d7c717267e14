"""The measurements behind mcal.compute.WORKER_CONFIG and engine.simulate.MIN_TASK_BLOCKS.

docs/scale.md's figures, on this machine's cores, alternating, ``--repeats`` times:

- ``fleet``: a 40-unit fleet (``mcal.bench.worked_example_fleet``) on a 2-worker LocalCluster
  with Dask's own worker settings, with WORKER_CONFIG, and with WORKER_CONFIG but the nanny's
  ``MALLOC_TRIM_THRESHOLD_=65536`` — wall time, and the CPU seconds of each worker's main
  thread (the event loop: profiler, ticks, monitors) during the fleet;
- ``sweep``: a 25-value sweep at 10⁶ samples a value, locally and on a 2-worker LocalCluster,
  with MIN_TASK_BLOCKS as it is and set to 1 (tasks of TASKS_PER_WORKER per worker only).

    .venv/bin/python scripts/dask_settings.py [fleet|sweep|all] [--repeats 2]
"""

from __future__ import annotations

import argparse
import os
import time


def _main_thread_cpu() -> float:
    import threading

    import psutil

    main = threading.main_thread().native_id
    return sum(t.user_time + t.system_time for t in psutil.Process().threads() if t.id == main)


def fleet(repeats: int) -> None:
    """The worker settings' rows."""
    import mcal.compute as compute
    from mcal.analysis.attribution.attribute import attribute
    from mcal.bench import worked_example_fleet

    problem, data = worked_example_fleet(40, 5, "S")
    mine = dict(compute.WORKER_CONFIG)
    nanny = "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_"
    settings = {
        "Dask's defaults": {nanny: 65536},  # the nanny's default; the other keys absent
        "WORKER_CONFIG": mine,
        "WORKER_CONFIG, nanny's MALLOC_TRIM_THRESHOLD_": {**mine, nanny: 65536},
    }
    rows: dict[str, list] = {k: [] for k in settings}
    for _ in range(repeats):
        for name, cfg in settings.items():
            os.environ.pop("MALLOC_TRIM_THRESHOLD_", None)  # a nanny leaves it in its parent
            compute.WORKER_CONFIG = cfg
            try:
                with compute.executor("dask", 2) as ex:
                    ex.client.run(lambda: __import__("mcal.analysis.attribution.attribute"))
                    c0 = ex.client.run(_main_thread_cpu)
                    t0 = time.perf_counter()
                    attribute(problem, data, executor=ex)
                    wall = time.perf_counter() - t0
                    c1 = ex.client.run(_main_thread_cpu)
            finally:
                compute.WORKER_CONFIG = mine
            rows[name].append((wall, [c1[w] - c0[w] for w in c1]))
    print("| 40-unit fleet, 2 Dask workers | wall [s] | workers' main threads [s CPU] |")
    print("| --- | --- | --- |")
    for name, rs in rows.items():
        walls = " / ".join(f"{w:.1f}" for w, _ in rs)
        cpus = " / ".join("+".join(f"{c:.2f}" for c in cs) for _, cs in rs)
        print(f"| {name} | {walls} | {cpus} |")


def sweep(repeats: int) -> None:
    """The task-size rows."""
    import mcal.engine.simulate as engine
    from mcal.compute import executor
    from mcal.config import load_config
    from mcal.workflow.campaign import _run

    cfg = {
        "name": "scale",
        "noise": {"white": 1e-5},
        "tilt": {"convention": "body", "alpha": 0, "beta": {"dist": "normal", "sigma": 5}},
        "sweep": {"tilt": {"angle": "alpha", "values": [10.0 * k for k in range(25)]}},
        "monte_carlo": {"samples": 1_000_000, "budget": False},
        "output": {"samples": False},
        "decision": {"uncertainty_samples": 1000},
    }
    campaign = load_config(cfg)
    minimum = engine.MIN_TASK_BLOCKS
    rows: dict[str, list] = {}
    with executor("dask", 2) as dask:
        _run(campaign, None, dask)  # the workers' imports and first pages
        for _ in range(repeats):
            for blocks in (minimum, 1):
                engine.MIN_TASK_BLOCKS = blocks
                for backend in ("local", "dask"):
                    t0 = time.perf_counter()
                    if backend == "local":
                        with executor("local", 2) as local:
                            _run(campaign, None, local)
                    else:
                        _run(campaign, None, dask)
                    rows.setdefault((blocks, backend), []).append(time.perf_counter() - t0)
        engine.MIN_TASK_BLOCKS = minimum
    print("| 25-value sweep × 10⁶ samples | local, 2 processes [s] | Dask, 2 workers [s] |")
    print("| --- | --- | --- |")
    for blocks in (minimum, 1):
        cells = [" / ".join(f"{t:.2f}" for t in rows[(blocks, b)]) for b in ("local", "dask")]
        print(f"| MIN_TASK_BLOCKS = {blocks} | {cells[0]} | {cells[1]} |")


def main() -> None:
    """Run the chosen measurements and print their tables."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("what", nargs="?", default="all", choices=("fleet", "sweep", "all"))
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args()
    if args.what in ("fleet", "all"):
        fleet(args.repeats)
    if args.what in ("sweep", "all"):
        sweep(args.repeats)


if __name__ == "__main__":
    main()
