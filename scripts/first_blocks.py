"""A fresh pool worker's first engine blocks (docs/performance.md, "A forked worker's first
blocks"): the demo config's fast path (as ``scripts/cores.py``), its first chunk run here as
``simulate`` runs it, then a new two-worker pool runs the next blocks one task a block, each
timed in its worker, with the threads the worker has after it.

    .venv/bin/python scripts/first_blocks.py [--blocks 6] [--rounds 3] [--set-blas]

``--set-blas`` has every task set BLAS to one thread with threadpoolctl's
``threadpool_limits(limits=1)``, as every engine task and every worker's start did before
stop 41 (2026-12-24): after a fork that restarts OpenBLAS's threads.

Prints one JSON object: each round's block times per worker [ms] and thread counts, and the
medians over the rounds of each worker's first block and of its later blocks [ms].
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import statistics
import time

from cores import fast_path_config
from threadpoolctl import threadpool_limits

from mcal.config import load_config, resolve
from mcal.engine import simulate
from mcal.engine.stats import StreamingStats
from mcal.parallel import WorkerPool
from mcal.runtime import owning
from mcal.workflow.pilot import acceptance

N = 4_000_000


def _timed(item) -> tuple[int, float, int]:
    """One engine task in a worker: (pid, time [ms], the worker's threads after it)."""
    task, set_blas = item
    limit = threadpool_limits(limits=1) if set_blas else contextlib.nullcontext()
    t0 = time.perf_counter()
    with limit:
        simulate._worker_task(task)
    ms = (time.perf_counter() - t0) * 1e3
    return os.getpid(), round(ms, 1), len(os.listdir("/proc/self/task"))


def main() -> None:
    """Run the rounds and print the figures."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--blocks", type=int, default=6, help="blocks a worker")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--set-blas", action="store_true")
    args = ap.parse_args()
    campaign = load_config(fast_path_config(N))
    seed = campaign.spec.seed
    rounds = []
    with owning():  # the allocator tuned, as in the mcal command line
        model = resolve.engine_model(campaign, None, acceptance(campaign))
        noise = model.estimate_noise()
        for _ in range(args.rounds):
            stats, counts = StreamingStats(12), simulate._ConformityCounter()
            # the first chunk, here: it sets the histogram's bins (as simulate does)
            simulate._run_chunks(model, N, seed, 0, noise, [(0, 1)], False, stats, counts,
                                 None, True)  # fmt: skip
            tasks = [
                (model, N, seed, 0, [(b, b + 1)], False, stats.empty_like(), "numpy")
                for b in range(1, 2 * args.blocks + 1)
            ]
            items = [(task, args.set_blas) for task in tasks]
            pool = WorkerPool(2)
            try:
                seen = list(pool.imap(_timed, items))
            finally:
                pool.close()
            workers: dict[int, dict] = {}
            for pid, ms, threads in seen:
                w = workers.setdefault(pid, {"ms": []})
                w["ms"].append(ms)
                w["threads"] = threads  # after the worker's last block
            rounds.append(list(workers.values()))
    first = [w["ms"][0] for r in rounds for w in r]
    later = [ms for r in rounds for w in r for ms in w["ms"][2:]]
    print(
        json.dumps(
            {
                "set_blas": args.set_blas,
                "rounds": rounds,
                "first_block_ms": round(statistics.median(first), 1),
                "later_blocks_ms": round(statistics.median(later), 1),
            },
            indent=None,
        )
    )


if __name__ == "__main__":
    main()
