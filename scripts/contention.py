"""How much two busy cores slow each other on this machine (docs/performance.md, "What a
user sees of the cores"): the demo config's fast-path engine run (``simulate`` in one
process, one worker, the numba kernel where installed, one BLAS thread as mcal's workers
have) alone, then two identical runs in two processes started together, alternating, and the
ratio of their times. A ratio r above 1 caps what two workers can give at 2/r before any
fixed cost. Each round also times the run alone with OpenBLAS's default threads (what a
one-worker ``mcal run`` has: the serial path does not limit them).

    .venv/bin/python scripts/contention.py [--samples 8e6] [--pairs 5]

Prints one JSON object: each round's times [s], the median ratio (concurrent mean / alone)
and the median of alone with one BLAS thread over alone with the default.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CHILD = """
import sys, time, yaml
from threadpoolctl import threadpool_limits
from mcal.config import load_config
from mcal.config.resolve import engine_model
from mcal.engine.kernel import resolve
from mcal.engine.simulate import simulate
cfg = yaml.safe_load(open(sys.argv[1]))
cfg["noise"] = {"white": 0.01}
model = engine_model(load_config(cfg))
n = int(float(sys.argv[2]))
kernel = resolve("auto", 10**6)
with threadpool_limits(limits=int(sys.argv[3]) or None):
    simulate(model, 2 * 16384, 0, kernel=kernel)  # warm up: the kernel loaded, pages touched
    t0 = time.perf_counter()
    simulate(model, n, 0, kernel=kernel)
    print(time.perf_counter() - t0)
"""


def _run(n: float, copies: int, threads: int = 1) -> list[float]:
    """``copies`` child processes started together, each with ``threads`` BLAS threads (0:
    OpenBLAS's own default); each one's engine time [s].
    """
    cmd = [sys.executable, "-c", CHILD, str(ROOT / "configs/demo.yaml"), str(n), str(threads)]
    procs = [
        subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True, cwd=ROOT) for _ in range(copies)
    ]
    return [float(p.communicate()[0].strip()) for p in procs]


def main() -> None:
    """Run the rounds and print the figures."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=float, default=8e6)
    ap.add_argument("--pairs", type=int, default=5)
    args = ap.parse_args()
    alone, alone_blas, together, ratios, blas = [], [], [], [], []
    for _ in range(args.pairs):
        a = _run(args.samples, 1)[0]
        a0 = _run(args.samples, 1, threads=0)[0]
        b = _run(args.samples, 2)
        alone.append(round(a, 3))
        alone_blas.append(round(a0, 3))
        together.append([round(x, 3) for x in b])
        ratios.append(statistics.mean(b) / a)
        blas.append(a / a0)
    print(
        json.dumps(
            {
                "samples": int(args.samples),
                "alone_s": alone,
                "alone_default_blas_threads_s": alone_blas,
                "concurrent_s": together,
                "ratios": [round(r, 3) for r in ratios],
                "median_ratio": round(statistics.median(ratios), 3),
                "median_one_thread_over_default": round(statistics.median(blas), 3),
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
