"""What a user sees of the cores (docs/performance.md): ``mcal run`` of the demo config on the
fast path (white noise only, no budget, no per-sample table) on one worker and on two,
alternating, and the ratio of their ``run_info.elapsed_s``.

    .venv/bin/python scripts/cores.py [--samples 4e6] [--pairs 5] [--kernel auto]

Prints one JSON object: each worker count's ``elapsed_s`` and wall-clock times of the whole
command [s], the median of the pairs' ratios (one worker / two workers), and the time of the
pilot that gives the decision rule's u (``mcal.workflow.pilot.acceptance``, in this
process).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

from mcal.config import load_config
from mcal.workflow.pilot import acceptance

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    """Run the pairs and print the figures."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=float, default=4e6)
    ap.add_argument("--pairs", type=int, default=5)
    ap.add_argument("--kernel", default="auto", choices=("auto", "numpy", "numba"))
    args = ap.parse_args()
    base = yaml.safe_load((ROOT / "configs/demo.yaml").read_text())
    base["noise"] = {"white": 0.01}  # the fast path: no quantisation
    elapsed: dict[int, list[float]] = {1: [], 2: []}
    wall: dict[int, list[float]] = {1: [], 2: []}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.pairs):
            for w in (1, 2):
                out = Path(tmp) / f"w{w}-{r}"
                cfg = dict(
                    base,
                    monte_carlo={"samples": int(args.samples), "budget": False},
                    compute={"workers": w, "kernel": args.kernel},
                    output={"dir": str(out), "samples": False},
                )
                path = Path(tmp) / "config.yaml"
                path.write_text(yaml.safe_dump(cfg))
                cmd = [sys.executable, "-m", "mcal", "run", str(path), "--no-report"]
                cmd += ["-o", str(out)]
                t0 = time.perf_counter()
                subprocess.run(cmd, check=True, capture_output=True, cwd=ROOT)
                wall[w].append(round(time.perf_counter() - t0, 2))
                summary = json.loads((out / "summary.json").read_text())
                elapsed[w].append(summary["run_info"]["elapsed_s"])
        campaign = load_config(cfg)
        t0 = time.perf_counter()
        acceptance(campaign)
        pilot_s = time.perf_counter() - t0
    ratios = [a / b for a, b in zip(elapsed[1], elapsed[2], strict=True)]
    print(
        json.dumps(
            {
                "samples": int(args.samples),
                "kernel": args.kernel,
                "elapsed_s": {str(k): v for k, v in elapsed.items()},
                "wall_s": {str(k): v for k, v in wall.items()},
                "pilot_s": round(pilot_s, 3),
                "median_ratio": round(statistics.median(ratios), 3),
                "ratios": [round(x, 3) for x in ratios],
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
