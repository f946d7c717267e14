"""Two revisions' ``mcal run`` alternated (docs/performance.md): the demo config's fast path
(``scripts/cores.py``'s config and run), each worker count run at this checkout and at
another one (a git worktree of the older revision), one after the other, ``reps`` times; the
``run_info.elapsed_s`` of each and, per worker count, the median of the differences
(other − this) over the alternations. A change that only one worker count should see is
checked on the other.

    git worktree add /tmp/wt_old REV
    .venv/bin/python scripts/cores_ab.py /tmp/wt_old [--samples 4e6] [--reps 10] [--workers 2,1]

Each command runs from its own checkout's folder (``python -m mcal`` imports the package of
the folder it runs in), with this environment's Python.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
from pathlib import Path

from cores import ROOT, fast_path_config, run_once


def main() -> None:
    """Run the alternations and print the figures."""
    ap = argparse.ArgumentParser()
    ap.add_argument("other", type=Path, help="the other revision's checkout")
    ap.add_argument("--samples", type=float, default=4e6)
    ap.add_argument("--reps", type=int, default=10)
    ap.add_argument("--workers", default="2,1", help="worker counts, comma-separated")
    args = ap.parse_args()
    workers = [int(w) for w in args.workers.split(",")]
    trees = {"other": args.other.resolve(), "this": ROOT}
    elapsed: dict[str, dict[int, list[float]]] = {t: {w: [] for w in workers} for t in trees}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.reps):
            for w in workers:
                for tree, root in trees.items():
                    cfg = fast_path_config(args.samples, w, out=Path(tmp) / f"{tree}-{w}-{r}")
                    elapsed[tree][w].append(run_once(cfg, Path(tmp), root)[0])
    result: dict = {"samples": int(args.samples), "other": str(args.other), "workers": {}}
    for w in workers:
        diff = [a - b for a, b in zip(elapsed["other"][w], elapsed["this"][w], strict=True)]
        result["workers"][str(w)] = {
            "other_s": elapsed["other"][w],
            "this_s": elapsed["this"][w],
            "median_other_s": statistics.median(elapsed["other"][w]),
            "median_this_s": statistics.median(elapsed["this"][w]),
            "median_other_minus_this_s": round(statistics.median(diff), 3),
            "this_faster": sum(d > 0 for d in diff),
        }
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
