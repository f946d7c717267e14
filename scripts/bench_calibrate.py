"""Speed of ``mcal calibrate`` (docs/performance.md): 1000 simulated units calibrated from a
raw file without attribution and certificates, and the certificates' time per unit.

    .venv/bin/python scripts/bench_calibrate.py [--units 1000] [--certificates 10] [--fleet 10000]
        [--terms 1000]

Prints one JSON object. The units are simulated from the demo config (twelve-90,
twelve-180 and twentyfour, level convention, tilt N(0, 5″), the tilt fitted jointly where the
scheme identifies it: all three) with white noise; times are wall clock of the
command line (reading, fitting, checks, writing), best of the repeats. ``--fleet N`` adds one
run of N twentyfour units (joint tilt) with its wall time and the command's peak resident
memory (the largest child's ru_maxrss). ``--terms N`` adds N tumble-12 units (36 positions)
with IEEE 1293 K2 and K3 simulated and fitted (``model.terms: [K2, K3]``, the tilt budgeted),
best of the repeats.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd
import yaml

from mcal.config import load_config, resolve
from mcal.physics.coefficients import convert
from mcal.physics.ieee1293 import term_outputs
from mcal.physics.model import outputs, specific_forces
from mcal.physics.rotations import rotation_soa

ROOT = Path(__file__).resolve().parents[1]


def station_file(cfg: dict, n: int, path: Path, seed: int = 0, values=None) -> None:
    """Write n simulated units' per-position outputs of config ``cfg`` to ``path`` (with the
    IEEE 1293 terms ``values`` where given).
    """
    c = load_config(cfg)
    nom = convert(resolve.nominal(c), c.spec.unit.form, "output")
    rng = np.random.default_rng(seed)
    rows = []
    for u in range(n):
        a, b = rng.normal(0, 5, 2) * np.pi / 648000
        f = specific_forces(resolve.scheme(c), rotation_soa(a, b, 0.0), "level")
        y = outputs(nom, f)
        if values:
            y = y + term_outputs(nom[3:6], f[:, :, None], values)[:, :, 0]
        y = y + rng.normal(0, 0.01, y.shape)
        for p in range(resolve.scheme(c).n_positions):
            rows.append((f"SN-{u:05d}", p + 1, *y[p]))
    pd.DataFrame(rows, columns=["unit", "position", "out_x", "out_y", "out_z"]).to_csv(
        path, index=False, float_format="%.12g"
    )


def timed(cmd: list[str], repeats: int) -> float:
    """Best wall-clock time of ``cmd`` over ``repeats`` runs [s]."""
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True)
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    """Run the measurements and print them as JSON."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--units", type=int, default=1000)
    ap.add_argument("--certificates", type=int, default=10)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--fleet", type=int, default=0, help="units of the large run (0: none)")
    ap.add_argument("--terms", type=int, default=0, help="units of the K2, K3 run (0: none)")
    ap.add_argument(
        "--schemes", default="twelve-90,twelve-180,twentyfour", help="comma-separated schemes"
    )
    args = ap.parse_args()
    mcal = [sys.executable, "-m", "mcal"]
    out: dict = {"units": args.units}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        base = yaml.safe_load((ROOT / "configs/demo.yaml").read_text())
        for scheme in args.schemes.split(","):
            cfg = dict(base, scheme=scheme, output={"dir": str(tmp / scheme)})
            (tmp / f"{scheme}.yaml").write_text(yaml.safe_dump(cfg))
            station_file(cfg, args.units, tmp / f"{scheme}.csv")
            cmd = [
                *mcal,
                "calibrate",
                str(tmp / f"{scheme}.yaml"),
                "--raw",
                str(tmp / f"{scheme}.csv"),
                "--no-report",
                "--no-attribution",
                "-o",
                str(tmp / f"{scheme}-out"),
            ]
            out[f"{scheme}_s"] = round(timed(cmd, args.repeats), 3)
        if args.fleet:
            cfg = dict(base, scheme="twentyfour", output={"dir": str(tmp / "fleet")})
            (tmp / "fleet.yaml").write_text(yaml.safe_dump(cfg))
            station_file(cfg, args.fleet, tmp / "fleet.csv")
            cmd = [*mcal, "calibrate", str(tmp / "fleet.yaml"), "--raw", str(tmp / "fleet.csv")]
            cmd += ["-o", str(tmp / "fleet")]
            t0 = time.perf_counter()
            subprocess.run(
                [*cmd, "--no-report", "--no-attribution"], check=True, capture_output=True
            )
            out["fleet"] = {
                "units": args.fleet,
                "scheme": "twentyfour",
                "wall_s": round(time.perf_counter() - t0, 2),
                "max_rss_mb": round(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024),
                "calibration_json_mb": round(
                    (tmp / "fleet" / "calibration.json").stat().st_size / 1e6, 1
                ),
                "calibration_parquet_mb": round(
                    (tmp / "fleet" / "calibration.parquet").stat().st_size / 1e6, 1
                ),
            }
        if args.terms:
            values = {"K2_x": 1e-4, "K2_y": -5e-5, "K3_z": 2e-4}
            model = {"terms": ["K2", "K3"], "values": values}
            cal = dict(base.get("calibration") or {}, tilt="budget")
            cfg = dict(base, scheme="tumble-12", model=model, calibration=cal)
            (tmp / "terms.yaml").write_text(yaml.safe_dump(cfg))
            station_file(cfg, args.terms, tmp / "terms.csv", values=values)
            cmd = [*mcal, "calibrate", str(tmp / "terms.yaml"), "--raw", str(tmp / "terms.csv")]
            cmd += ["--no-report", "--no-attribution", "-o", str(tmp / "terms-out")]
            out["terms"] = {
                "units": args.terms,
                "scheme": "tumble-12",
                "terms": ["K2", "K3"],
                "wall_s": round(timed(cmd, args.repeats), 3),
            }
        if args.certificates:  # 0: no certificate timing
            station_file(dict(base, scheme="twelve-180"), args.certificates, tmp / "few.csv")
            cfg = dict(base, output={"dir": str(tmp / "few")})
            (tmp / "few.yaml").write_text(yaml.safe_dump(cfg))
            base_cmd = [
                *mcal,
                "calibrate",
                str(tmp / "few.yaml"),
                "--raw",
                str(tmp / "few.csv"),
                "--no-attribution",
                "-o",
                str(tmp / "few-out"),
            ]
            with_pdf = timed(base_cmd, args.repeats)
            without = timed([*base_cmd, "--no-report"], args.repeats)
            out["certificates"] = args.certificates
            out["report_s"] = round(with_pdf - without, 3)
            out["certificate_s_per_unit"] = round((with_pdf - without) / args.certificates, 3)
            from mcal.report.certificate import certificate_pdf_task
            from mcal.workflow import calibrate

            r = calibrate(cfg, tmp / "few.csv", attribution=False)
            config_yaml = r.campaign.resolved_yaml()
            times = []
            for u in r.units:
                t0 = time.perf_counter()
                certificate_pdf_task((u, r.file, config_yaml, r.stations[u.serial].lines))
                times.append(time.perf_counter() - t0)
            out["certificate_serial_s"] = {
                "mean": round(float(np.mean(times[1:])), 3),
                "max": round(float(np.max(times[1:])), 3),
                "first": round(times[0], 3),
            }
            out["note"] = (
                "report_s: certificates (on all cores) and summary.pdf, as the difference "
                "of the same command with and without --no-report; certificate_serial_s: "
                "one certificate rendered in-process on one core (first: with the fonts "
                "and templates loaded; mean/max over the others)"
            )
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
