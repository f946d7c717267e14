"""The timeline of one ``mcal run`` on the fast path (docs/performance.md): when the compiled
kernel's load starts and ends in the parent, how many tasks the first worker claimed meanwhile
(``mcal.parallel.HeadStart``), each worker task's span and size, and the gap between the
pool workers' last tasks' ends (the tail: one worker idle while the other finishes).

    .venv/bin/python scripts/run_timeline.py [--samples 1.6e7] [--workers 2] [--runs 3]
        [--root OTHER_CHECKOUT]

Each run is ``mcal run`` in a fresh interpreter (this script, with ``--child``), its functions
wrapped to record times [s] from the interpreter's start; prints one JSON object a run.
``--root`` runs another checkout's package (a git worktree of an older revision; the figures
that revision does not have are null).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

T0 = time.perf_counter()
ROOT = Path(__file__).resolve().parents[1]


_LOG = ""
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


def _timed_stop(self):
    claimed = _ORIGINAL["stop"](self)
    _note(what="stop", at=time.perf_counter() - T0, claimed=claimed)
    return claimed


def _child(config: str, out: str, log: str) -> None:
    """``mcal run`` here, with the kernel's load, the head start's stop and the worker tasks
    timed into ``log`` (one JSON line each; the workers append theirs).
    """
    global _LOG
    from mcal import parallel
    from mcal.cli import main
    from mcal.engine import kernel
    from mcal.engine import simulate as sim

    _LOG = log
    _ORIGINAL.update(load=kernel.load, task=sim._worker_task)
    kernel.load, sim._worker_task = _timed_load, _timed_task
    if hasattr(parallel, "HeadStart"):  # not in revisions before it
        _ORIGINAL["stop"] = parallel.HeadStart.stop
        parallel.HeadStart.stop = _timed_stop
    sys.argv = ["mcal", "--quiet", "run", config, "--no-report", "-o", out]
    try:
        main()
    except SystemExit as e:
        if e.code:
            raise


def _summary(entries: list[dict], out: Path) -> dict:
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
    return {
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
    }


def main() -> None:
    """Run the timelines and print them."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=float, default=1.6e7)
    ap.add_argument("--workers", type=int, default=2)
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

    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.runs):
            out = Path(tmp) / f"run{r}"
            cfg = fast_path_config(args.samples, args.workers, "auto", out)
            config = Path(tmp) / "config.yaml"
            config.write_text(yaml.safe_dump(cfg))
            log = Path(tmp) / f"log{r}.jsonl"
            cmd = [sys.executable, __file__, "--root", str(args.root), "--child"]
            cmd += [str(config), str(out), str(log)]
            subprocess.run(cmd, check=True, cwd=ROOT, stdout=subprocess.DEVNULL)
            entries = [json.loads(line) for line in log.read_text().splitlines()]
            print(json.dumps(_summary(entries, out)), flush=True)


if __name__ == "__main__":
    main()
