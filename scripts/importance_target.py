"""What the importance sampler's stopping ESS costs (docs/performance.md, issue 22): the worked
example's units (configs/xu2019-attribution.yaml) attributed serially at each
``posterior.TARGET_ESS``, alternated, with the tilts each unit's likelihood evaluated and the
units' P(beyond spec).

    .venv/bin/python scripts/importance_target.py 5000 2000 [--units 8] [--rounds 2]

Prints one JSON line per round and target: seconds a unit, tilts a unit, and each unit's
P(table beyond its spec | data).
"""

from __future__ import annotations

import argparse
import json
import time

import mcal.bench as bench
from mcal.analysis.attribution import likelihood, posterior
from mcal.analysis.attribution.attribute import attribute


def main() -> None:
    """Run the targets in turn and print the figures."""
    ap = argparse.ArgumentParser()
    ap.add_argument("targets", type=int, nargs="+")
    ap.add_argument("--units", type=int, default=8)
    ap.add_argument("--rounds", type=int, default=2)
    args = ap.parse_args()
    problem, data = bench.worked_example_fleet(args.units + 1, 11)
    one = problem.with_sampler(kernel="numba", sampler="importance", workers=1)
    attribute(one, data[:1])  # the kernel compiled or loaded
    tilts = [0]
    terms = likelihood.SpikeSlabLikelihood.pattern_terms

    def counted(self, theta):
        tilts[0] += len(theta)
        return terms(self, theta)

    likelihood.SpikeSlabLikelihood.pattern_terms = counted
    for _ in range(args.rounds):
        for target in args.targets:
            posterior.TARGET_ESS = target
            tilts[0] = 0
            t0 = time.perf_counter()
            files = [attribute(one, [u]) for u in data[1:]]  # one UnitAttribution each
            dt = time.perf_counter() - t0
            p = [f"{r[0].verdict.p_tilt_beyond_spec:.4g}" for r in files]
            print(
                json.dumps(
                    {
                        "target_ess": target,
                        "unit_s": round(dt / args.units, 3),
                        "tilts_per_unit": round(tilts[0] / args.units),
                        "p_beyond_spec": p,
                    }
                )
            )


if __name__ == "__main__":
    main()
