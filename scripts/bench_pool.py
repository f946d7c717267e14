"""Pooled attribution's speed (issue 26 item 5): one session of N units on one table, fitted
with one shared tilt, against the same units each alone.

    .venv/bin/python scripts/bench_pool.py            # 50 units (the target: < 30 s)
    .venv/bin/python scripts/bench_pool.py --units 10

The units: the worked example's (configs/xu2019-attribution.yaml, body convention, scheme
xu2019), healthy, on a table tilted by (15, -8, 5)″ against its ±10″ spec, simulated with
mcal.analysis.attribution.validation.simulate_measurement. Prints the wall time of the pooled
fit (one task: a session is one unit of work on the executor), the time of the units alone on the
configured workers, and P(beyond spec) pooled and alone.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import yaml

from mcal.analysis.attribution.attribute import attribute
from mcal.analysis.attribution.likelihood import resolve_kernel
from mcal.analysis.attribution.pooling import attribute_pooled
from mcal.analysis.attribution.posterior import UnitData
from mcal.analysis.attribution.validation import simulate_measurement
from mcal.config import load_config
from mcal.paper.xu2019 import data_path
from mcal.workflow.pilot import inference_problem

TILT = (15.0, -8.0, 5.0)


def main() -> None:
    """Simulate the session, time it pooled and alone, print the figures as JSON."""
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    ap.add_argument("--units", type=int, default=50)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    cfg = yaml.safe_load(data_path("xu2019-attribution.yaml").read_text())
    problem = inference_problem(load_config(cfg))
    rng = np.random.default_rng(args.seed)
    units = []
    for k in range(args.units):
        m, _ = simulate_measurement(problem, problem.unit.reference, list(TILT), rng)
        units.append(UnitData(f"U{k}", m, pool={"table": "T-01", "session": "S1"}))
    resolve_kernel(problem.sampler.kernel)  # the compiled kernel's load, outside the timings
    t0 = time.perf_counter()
    pooled = attribute_pooled(problem, units)
    t_pooled = time.perf_counter() - t0
    t0 = time.perf_counter()
    alone = attribute(problem, [UnitData(u.serial, u.measured) for u in units])
    t_alone = time.perf_counter() - t0
    p_alone = [r.verdict.p_tilt_beyond_spec for r in alone]
    print(
        json.dumps(
            {
                "units": args.units,
                "tilt_arcsec": TILT,
                "pooled_s": round(t_pooled, 2),
                "alone_s": round(t_alone, 2),
                "workers": problem.sampler.workers,
                "p_beyond_pooled": pooled[0].verdict.p_tilt_beyond_spec,
                "p_beyond_alone_min": min(p_alone),
                "p_beyond_alone_median": float(np.median(p_alone)),
                "p_beyond_alone_max": max(p_alone),
            },
            indent=1,
        )
    )


if __name__ == "__main__":
    main()
