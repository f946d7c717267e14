"""The compiled kernel's break-even (docs/performance.md, "The kernel's break-even"):
``mcal run`` of the demo config on the fast path (white noise only, no budget, no per-sample
table) with ``compute.kernel`` pinned to numpy and to numba in turn, alternating, at each
sample count, and the median ``run_info.elapsed_s`` of each.

    W=2 .venv/bin/python scripts/kernel_breakeven.py 5 1e7 1.3e7 1.6e7   # two workers
    W=1 .venv/bin/python scripts/kernel_breakeven.py 4 7.5e6             # one worker

Arguments: the pairs, then the sample counts. Prints one line per count: the blocks of
16 384 samples a worker, each kernel's median elapsed_s [s] and their ratio numba / numpy.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    """Run the pairs and print the figures."""
    workers = int(os.environ.get("W", "2"))
    pairs = int(sys.argv[1])
    base = yaml.safe_load((ROOT / "configs/demo.yaml").read_text())
    base["noise"] = {"white": 0.01}  # the fast path
    with tempfile.TemporaryDirectory() as tmp:
        for n in (float(a) for a in sys.argv[2:]):
            elapsed: dict[str, list[float]] = {"numpy": [], "numba": []}
            for r in range(pairs):
                for k in elapsed:
                    out = Path(tmp) / f"{k}{r}"
                    cfg = dict(
                        base,
                        monte_carlo={"samples": int(n), "budget": False},
                        compute={"workers": workers, "kernel": k},
                        output={"dir": str(out), "samples": False},
                    )
                    path = Path(tmp) / "config.yaml"
                    path.write_text(yaml.safe_dump(cfg))
                    cmd = [sys.executable, "-m", "mcal", "run", str(path), "--no-report"]
                    subprocess.run(
                        [*cmd, "-o", str(out)], check=True, capture_output=True, cwd=ROOT
                    )
                    summary = json.loads((out / "summary.json").read_text())
                    elapsed[k].append(summary["run_info"]["elapsed_s"])
            med = {k: round(statistics.median(v), 3) for k, v in elapsed.items()}
            blocks = int(n / 16384 / workers)
            ratio = round(med["numba"] / med["numpy"], 3)
            print(f"{n:g} samples, {workers} worker(s), {blocks} blocks a worker: {med}, "
                  f"numba/numpy {ratio}", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
