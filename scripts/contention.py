"""How much two busy cores slow each other on this machine (docs/performance.md, "What a
user sees of the cores"): the demo config's fast-path engine run (``simulate`` in one
process, one worker, the numba kernel where installed, one BLAS thread as mcal's workers
have) alone, then two identical runs in two processes started together, alternating, and the
ratio of their times. A ratio r above 1 caps what two workers can give at 2/r before any
fixed cost. Each round also runs :func:`core_speeds`: the same engine on each core at once,
each process pinned to its core, in milliseconds per block. The two cores of this virtual
machine are not always equally fast (one was seen at 11 ms a block beside the other's 8, its
CPU time equal to its wall time: the host's doing); two workers can then give at most
``(1/a + 1/b) / (1/min(a, b))`` of the faster core alone.

    .venv/bin/python scripts/contention.py [--samples 8e6] [--pairs 5]

Prints one JSON object: each round's times [s], the median ratio (concurrent mean / alone)
and each round's per-core speeds [ms/block].
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
from pathlib import Path

from mcal.engine.simulate import BLOCK

ROOT = Path(__file__).resolve().parents[1]

CHILD = """
import os, sys, time, yaml
if len(sys.argv) > 3:  # pinned to one core
    os.sched_setaffinity(0, {int(sys.argv[3])})
from mcal.config import load_config
from mcal.config.resolve import engine_model
from mcal.engine.kernel import resolve
from mcal.engine.simulate import simulate
cfg = yaml.safe_load(open(sys.argv[1]))
cfg["noise"] = {"white": 0.01}
model = engine_model(load_config(cfg))
n = int(float(sys.argv[2]))
kernel = resolve("auto", 10**6)
simulate(model, 2 * 16384, 0, kernel=kernel)  # warm up: the kernel loaded, pages touched
t0 = time.perf_counter()
simulate(model, n, 0, kernel=kernel)  # its blocks on one BLAS thread (mcal.engine.simulate)
print(time.perf_counter() - t0)
"""


def _run(n: float, copies: int, pinned: bool = False) -> list[float]:
    """``copies`` child processes started together (``pinned``: child k on core k); each
    one's engine time [s].
    """
    cmd = [sys.executable, "-c", CHILD, str(ROOT / "configs/demo.yaml"), str(n)]
    procs = [
        subprocess.Popen(
            cmd + ([str(k)] if pinned else []), stdout=subprocess.PIPE, text=True, cwd=ROOT
        )
        for k in range(copies)
    ]
    return [float(p.communicate()[0].strip()) for p in procs]


def core_speeds(samples: float = 2**20) -> list[float]:
    """Each core's speed with both busy: the engine run of ``samples`` in two processes at
    once, one pinned to each core; milliseconds per block, core 0 first (Linux).
    """
    return [round(t / (samples / BLOCK) * 1e3, 2) for t in _run(samples, 2, pinned=True)]


def main() -> None:
    """Run the rounds and print the figures."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=float, default=8e6)
    ap.add_argument("--pairs", type=int, default=5)
    args = ap.parse_args()
    alone, together, ratios, speeds = [], [], [], []
    for _ in range(args.pairs):
        a = _run(args.samples, 1)[0]
        b = _run(args.samples, 2)
        alone.append(round(a, 3))
        together.append([round(x, 3) for x in b])
        ratios.append(statistics.mean(b) / a)
        speeds.append(core_speeds())
    print(
        json.dumps(
            {
                "samples": int(args.samples),
                "alone_s": alone,
                "concurrent_s": together,
                "ratios": [round(r, 3) for r in ratios],
                "median_ratio": round(statistics.median(ratios), 3),
                "core_ms_per_block": speeds,
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
