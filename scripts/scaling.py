"""The scaling table of docs/performance.md: wall time and peak memory of mcal runs of growing
size, each a fresh process measured by GNU time (peak RSS of the largest process).

    .venv/bin/python scripts/scaling.py [--fleet]     # prints a markdown table

Runs (the paper's scheme, body convention, white noise, tilt normal 5″ per angle, budget off):
1e5, 1e6 and 1e7 samples with and without the per-sample table, a 25-value tilt sweep at 1e6
samples each (summary only), and with ``--fleet`` a 100-unit fleet of the worked example
(``mcal.bench.worked_example_fleet``) attributed with and without the acceptance PDFs.
"""

from __future__ import annotations

import argparse
import os
import platform
import re
import subprocess
import sys
import tempfile
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]


def timed(cmd: list[str]) -> tuple[float, float]:
    """(wall seconds, peak RSS MB) of a command, by GNU time."""
    r = subprocess.run(
        ["/usr/bin/time", "-f", "TIME %e %M", *cmd], capture_output=True, text=True, check=True
    )
    m = re.search(r"TIME ([0-9.]+) ([0-9]+)", r.stderr)
    assert m, r.stderr
    return float(m.group(1)), int(m.group(2)) / 1024.0


def main() -> None:
    """Run the table's commands and print it."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--fleet", action="store_true")
    args = ap.parse_args()
    mcal = [sys.executable, "-m", "mcal"]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)

        def config(name, **over):
            cfg = {
                "name": name,
                "noise": {"white": 1e-5},
                "tilt": {
                    "convention": "body",
                    "alpha": {"dist": "normal", "sigma": 5},
                    "beta": {"dist": "normal", "sigma": 5},
                    "gamma": 0,
                },
                "monte_carlo": {"samples": 100000, "budget": False},
                "output": {"dir": str(tmp / name), "samples": False},
            }
            cfg.update(over)
            p = tmp / f"{name}.yaml"
            p.write_text(yaml.safe_dump(cfg))
            return str(p)

        for n in (10**5, 10**6, 10**7):
            for keep in (False, True):
                c = config(
                    f"n{n}{keep}",
                    monte_carlo={"samples": n, "budget": False},
                    output={"dir": str(tmp / f"o{n}{keep}"), "samples": keep},
                )
                t, mem = timed([*mcal, "run", c, "--no-report"])
                label = f"`mcal run` {n:.0e} samples" + (", samples kept" if keep else "")
                rows.append((label, t, mem))
        c = config(
            "sweep",
            sweep={"tilt": {"angle": "alpha", "values": list(range(0, 250, 10))}},
            monte_carlo={"samples": 10**6, "budget": False},
        )
        t, mem = timed([*mcal, "run", c, "--no-report"])
        rows.append(("`mcal run` 25-value sweep × 1e6 samples", t, mem))
        if args.fleet:
            from mcal.bench import worked_example_fleet
            from mcal.physics.coefficients import COEFFICIENTS

            _, units = worked_example_fleet(100, 3)  # alternately level and at 4500″
            lines = ["unit," + ",".join(COEFFICIENTS)]
            lines += [u.serial + "," + ",".join(f"{v:.17g}" for v in u.measured) for u in units]
            (tmp / "fleet.csv").write_text("\n".join(lines) + "\n")
            cfgp = ROOT / "configs" / "xu2019-attribution.yaml"
            for extra, label in (([], ", with PDFs"), (["--no-report"], ", no reports")):
                cmd = [*mcal, "infer", str(cfgp), "--measured", str(tmp / "fleet.csv")]
                t, mem = timed([*cmd, "-o", str(tmp / f"fleet{len(extra)}"), *extra])
                rows.append((f"`mcal infer` 100-unit fleet{label}", t, mem))
    print(
        f"machine: {platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}"
    )
    print("| run | wall time [s] | peak RSS [MB] |")
    print("| --- | --- | --- |")
    for label, t, mem in rows:
        print(f"| {label} | {t:.1f} | {mem:.0f} |")


if __name__ == "__main__":
    main()
