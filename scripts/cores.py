"""What a user sees of the cores (docs/performance.md): ``mcal run`` of the demo config on the
fast path (white noise only, no budget, no per-sample table) on one worker and on two,
alternating, and the ratio of their ``run_info.elapsed_s``.

    .venv/bin/python scripts/cores.py [--samples 4e6] [--pairs 5] [--kernel auto] [--probe]

Prints one JSON object: each worker count's ``elapsed_s`` and wall-clock times of the whole
command [s], the CPU time of the command and its workers (user + system [s]: one worker's run
uses one core), the median of the pairs' ratios (one worker / two workers), and the time of
the pilot that gives the decision rule's u (``mcal.workflow.pilot.acceptance``, in this
process). With ``--probe``, each core's speed is probed before each pair and after the last
(``scripts/contention.py``'s ``core_speeds``, ms per block); a pair is *even* when its two
probes' four speeds are within :data:`EVEN` of each other (both cores as fast, before and
after: the pair ran where two cores can give their 2×), and the even pairs' median ratio is
given apart.
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml
from contention import core_speeds

from mcal.config import load_config
from mcal.workflow.pilot import acceptance

ROOT = Path(__file__).resolve().parents[1]

#: A pair is even when the probes' slowest speed is within this factor of their fastest.
EVEN = 1.05


def fast_path_config(samples: float, workers: int = 1, kernel: str = "auto", out=None) -> dict:
    """The demo config on the fast path: white noise only (no quantisation), no budget, no
    per-sample table; ``out`` its output folder (also used by scripts/cores_ab.py and
    scripts/first_blocks.py).
    """
    cfg = yaml.safe_load((ROOT / "configs/demo.yaml").read_text())
    cfg["noise"] = {"white": 0.01}
    cfg["monte_carlo"] = {"samples": int(samples), "budget": False}
    cfg["compute"] = {"workers": workers, "kernel": kernel}
    if out is not None:
        cfg["output"] = {"dir": str(out), "samples": False}
    return cfg


def run_once(cfg: dict, tmp: Path, root: Path = ROOT) -> tuple[float, float, float]:
    """``mcal run CONFIG --no-report`` of ``cfg`` (its ``output.dir`` set) from the checkout
    ``root``, whose package ``python -m mcal`` imports: (``run_info.elapsed_s``, the whole
    command's wall clock, its CPU time with its workers') [s].
    """
    out = cfg["output"]["dir"]
    path = tmp / "config.yaml"
    path.write_text(yaml.safe_dump(cfg))
    cmd = [sys.executable, "-m", "mcal", "run", str(path), "--no-report", "-o", out]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True, cwd=root)
    wall = time.perf_counter() - t0
    # the command's workers are its children, waited for: counted in its own usage
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime
    summary = json.loads((Path(out) / "summary.json").read_text())
    return summary["run_info"]["elapsed_s"], wall, cpu


def main() -> None:
    """Run the pairs and print the figures."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=float, default=4e6)
    ap.add_argument("--pairs", type=int, default=5)
    ap.add_argument("--kernel", default="auto", choices=("auto", "numpy", "numba"))
    ap.add_argument("--probe", action="store_true", help="each core's speed around each pair")
    args = ap.parse_args()
    probes: list[list[float]] = []
    elapsed: dict[int, list[float]] = {1: [], 2: []}
    wall: dict[int, list[float]] = {1: [], 2: []}
    cpu: dict[int, list[float]] = {1: [], 2: []}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.pairs):
            if args.probe:
                probes.append(core_speeds())
            for w in (1, 2):
                out = Path(tmp) / f"w{w}-{r}"
                cfg = fast_path_config(args.samples, w, args.kernel, out)
                e, t, c = run_once(cfg, Path(tmp))
                elapsed[w].append(e)
                wall[w].append(round(t, 2))
                cpu[w].append(round(c, 2))
        if args.probe:
            probes.append(core_speeds())
        campaign = load_config(cfg)
        t0 = time.perf_counter()
        acceptance(campaign)
        pilot_s = time.perf_counter() - t0
    ratios = [a / b for a, b in zip(elapsed[1], elapsed[2], strict=True)]
    probed = {}
    if args.probe:
        around = [probes[r] + probes[r + 1] for r in range(args.pairs)]
        even = [r for r, v in enumerate(around) if max(v) <= EVEN * min(v)]
        probed = {
            "core_ms_per_block": probes,
            "even_pairs": even,
            "median_ratio_even": (
                round(statistics.median(ratios[r] for r in even), 3) if even else None
            ),
        }
    print(
        json.dumps(
            {
                "samples": int(args.samples),
                "kernel": args.kernel,
                "elapsed_s": {str(k): v for k, v in elapsed.items()},
                "wall_s": {str(k): v for k, v in wall.items()},
                "cpu_s": {str(k): v for k, v in cpu.items()},
                "pilot_s": round(pilot_s, 3),
                "median_ratio": round(statistics.median(ratios), 3),
                "ratios": [round(x, 3) for x in ratios],
                **probed,
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
