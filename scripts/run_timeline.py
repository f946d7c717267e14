"""The timeline of one ``mcal run`` on the fast path (docs/performance.md): when the compiled
kernel's load starts and ends in the parent, how many tasks the first worker claimed meanwhile
(``mcal.parallel.HeadStart``), each worker task's span and size, and the gap between the
pool workers' last tasks' ends (the tail: one worker idle while the other finishes), each pool
worker's milliseconds per block, and the share of the cores kept busy (the kernel's load
and every task's span over ``workers`` × the engine call's span: what the fixed costs and the
tail leave idle, whatever each core's speed).

    .venv/bin/python scripts/run_timeline.py [--samples 1.6e7] [--workers 2] [--runs 3]
        [--root OTHER_CHECKOUT]

``--workers 1,2`` alternates the two worker counts run by run and ends with the pairs' median
ratio of ``elapsed_s`` (one worker / two) and that ratio at equal core speed: each pair's
ratio times the two-worker run's mean milliseconds per block over the one-worker run's
(this machine's cores swing between about 8 and 11.5 ms a block within seconds, one core
often slower than the other: ``scripts/contention.py``'s ``core_speeds``). That comparison
holds where both worker counts run the same kernel (at 1.6·10⁷ samples, not at 4·10⁶:
``auto`` gives two workers numpy there).

Each run is ``mcal run`` in a fresh interpreter (this script, with ``--child``), its functions
wrapped to record times [s] from the interpreter's start; prints one JSON object a run.
``--root`` runs another checkout's package (a git worktree of an older revision; the figures
that revision does not have are null).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

T0 = time.perf_counter()
ROOT = Path(__file__).resolve().parents[1]


_LOG = ""
_PARENT = 0  # the command's process (_child)
_ORIGINAL: dict = {}


def _note(**entry) -> None:
    with open(_LOG, "a") as f:
        f.write(json.dumps(entry) + "\n")


def _timed_load():
    t = time.perf_counter()
    post = _ORIGINAL["load"]()
    if time.perf_counter() - t > 0.01:  # the first, real load
        _note(what="load", start=t - T0, end=time.perf_counter() - T0)
    return post


def _timed_task(item):
    # module level: the pool's workers receive it pickled by name
    t = time.perf_counter()
    result = _ORIGINAL["task"](item)
    blocks = sum(b - a for a, b in item[4])
    _note(what="task", pid=os.getpid(), kernel=item[-1], blocks=blocks, start=t - T0,
          end=time.perf_counter() - T0)  # fmt: skip
    return result


def _timed_chunks(*args, **kwargs):
    # the engine's blocks in the command's own process (the serial path's); a pool worker's
    # are timed as its tasks, and its chunks pass untimed
    if os.getpid() != _PARENT:
        return _ORIGINAL["chunks"](*args, **kwargs)
    t = time.perf_counter()
    result = _ORIGINAL["chunks"](*args, **kwargs)
    blocks = sum(b - a for a, b in args[5])
    first = len(args) > 10 and args[10]  # the first chunk: the pilot's bins, in numpy
    _note(what="chunk", pid=os.getpid(), blocks=blocks, first=bool(first), start=t - T0,
          end=time.perf_counter() - T0)  # fmt: skip
    return result


def _timed_simulate(*args, **kwargs):
    t = time.perf_counter()
    result = _ORIGINAL["simulate"](*args, **kwargs)
    _note(what="simulate", pid=os.getpid(), start=t - T0, end=time.perf_counter() - T0)
    return result


def _timed_stop(self):
    claimed = _ORIGINAL["stop"](self)
    _note(what="stop", at=time.perf_counter() - T0, claimed=claimed)
    return claimed


def _child(config: str, out: str, log: str) -> None:
    """``mcal run`` here, with the kernel's load, the head start's stop and the worker tasks
    timed into ``log`` (one JSON line each; the workers append theirs).
    """
    global _LOG, _PARENT
    from mcal import parallel
    from mcal.cli import main
    from mcal.engine import kernel
    from mcal.engine import simulate as sim
    from mcal.workflow import campaign

    _LOG, _PARENT = log, os.getpid()
    _ORIGINAL.update(load=kernel.load, task=sim._worker_task, simulate=campaign.simulate)
    _ORIGINAL["chunks"] = sim._run_chunks
    kernel.load, sim._worker_task = _timed_load, _timed_task
    campaign.simulate, sim._run_chunks = _timed_simulate, _timed_chunks
    if hasattr(parallel, "HeadStart"):  # not in revisions before it
        _ORIGINAL["stop"] = parallel.HeadStart.stop
        parallel.HeadStart.stop = _timed_stop
    sys.argv = ["mcal", "--quiet", "run", config, "--no-report", "-o", out]
    try:
        main()
    except SystemExit as e:
        if e.code:
            raise


def _summary(entries: list[dict], out: Path, workers: int) -> dict:
    tasks = [e for e in entries if e["what"] == "task"]
    stop = next((e for e in entries if e["what"] == "stop"), None)
    # the first worker's tasks start before the stop; the pool is forked after it
    head_pid = {t["pid"] for t in tasks if stop and t["start"] < stop["at"]}
    ends: dict[int, float] = {}  # each pool worker's last task's end
    for t in tasks:
        if t["pid"] not in head_pid:
            ends[t["pid"]] = max(ends.get(t["pid"], 0.0), t["end"])
    load = next((e for e in entries if e["what"] == "load"), None)
    head = [t for t in tasks if t["pid"] in head_pid]
    pool = [t for t in tasks if t["pid"] not in head_pid]
    summary = json.loads((out / "summary.json").read_text())
    run = next(e for e in entries if e["what"] == "simulate")
    busy = sum(t["end"] - t["start"] for t in tasks) + (
        0.0 if load is None else load["end"] - load["start"]
    )
    speeds: dict[int, list[float]] = {}  # each pool worker's (busy s, blocks)
    for t in pool:
        s = speeds.setdefault(t["pid"], [0.0, 0.0])
        s[0] += t["end"] - t["start"]
        s[1] += t["blocks"]
    # this process's own chunks after the first: a one-worker run's blocks
    # the command's own chunks after the first, in the run: a one-worker run's blocks
    own = [
        c for c in entries if c["what"] == "chunk" and not c["first"] and c["start"] >= run["start"]
    ]
    if own:
        own_s = sum(c["end"] - c["start"] for c in own)
        busy += own_s
        speeds[run["pid"]] = [own_s, sum(c["blocks"] for c in own)]
    return {
        "workers": workers,
        "elapsed_s": summary["run_info"]["elapsed_s"],
        "load_s": None if load is None else round(load["end"] - load["start"], 3),
        "head_claimed_tasks": None if stop is None else stop["claimed"],
        "head_blocks": sum(t["blocks"] for t in head),
        "head_busy_s": round(sum(t["end"] - t["start"] for t in head), 3),
        "pool_tasks": len(pool),
        "pool_task_blocks": [t["blocks"] for t in sorted(pool, key=lambda t: t["start"])],
        "first_pool_task_after_load_s": (
            None
            if load is None or not pool
            else round(min(t["start"] for t in pool) - load["end"], 3)
        ),
        "tail_s": round(max(ends.values()) - min(ends.values()), 3) if len(ends) > 1 else 0.0,
        "ms_per_block": sorted(round(b / n * 1e3, 2) for b, n in speeds.values()),
        "busy_share": round(busy / (workers * (run["end"] - run["start"])), 3),
    }


def main() -> None:
    """Run the timelines and print them."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=float, default=1.6e7)
    ap.add_argument("--workers", default="2", help="a count, or 1,2 to alternate them")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--root", type=Path, default=ROOT, help="the checkout whose mcal runs")
    ap.add_argument("--child", nargs=3, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        sys.path.insert(0, str(args.root))
        _child(*args.child)
        return
    sys.path.insert(0, str(ROOT / "scripts"))
    from cores import fast_path_config

    counts = [int(w) for w in args.workers.split(",")]
    runs: dict[int, list[dict]] = {w: [] for w in counts}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.runs):
            for w in counts:
                out = Path(tmp) / f"run{r}-{w}"
                cfg = fast_path_config(args.samples, w, "auto", out)
                config = Path(tmp) / "config.yaml"
                config.write_text(yaml.safe_dump(cfg))
                log = Path(tmp) / f"log{r}-{w}.jsonl"
                cmd = [sys.executable, __file__, "--root", str(args.root), "--child"]
                cmd += [str(config), str(out), str(log)]
                subprocess.run(cmd, check=True, cwd=ROOT, stdout=subprocess.DEVNULL)
                entries = [json.loads(line) for line in log.read_text().splitlines()]
                runs[w].append(_summary(entries, out, w))
                print(json.dumps(runs[w][-1]), flush=True)
    if counts == [1, 2]:
        pairs = list(zip(runs[1], runs[2], strict=True))
        ratios = [a["elapsed_s"] / b["elapsed_s"] for a, b in pairs]
        # as if the two-worker run's cores had been as fast as the one-worker run's core
        equal = [
            r * statistics.mean(b["ms_per_block"]) / a["ms_per_block"][0]
            for r, (a, b) in zip(ratios, pairs, strict=True)
        ]
        print(json.dumps({
            "median_ratio": round(statistics.median(ratios), 3),
            "median_ratio_at_equal_speed": round(statistics.median(equal), 3),
            "ratios": [round(x, 3) for x in ratios],
            "ratios_at_equal_speed": [round(x, 3) for x in equal],
        }))  # fmt: skip


if __name__ == "__main__":
    main()
