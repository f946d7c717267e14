"""The certificates' cost inside the workers of ``mcal calibrate`` (docs/calibration.md,
Speed): n simulated units of a scheme calibrated in-process, their certificate tasks (PDF/A-3b
with the DCC and attachments, as the command makes them) run on 1 and on 2 worker processes,
each task timed inside its worker; and the fleet summary's rendering at that size.

    cd scripts; ../.venv/bin/python certificate_workers.py [--units 40] [--scheme twentyfour]
        [--certificates N]

Prints one JSON object: per worker count the wall time per certificate [s] and the tasks'
median CPU and wall time [s] (the first task of each worker, which loads the fonts, is left
out); the summary's time [s].
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

import yaml
from bench_calibrate import ROOT, station_file

import mcal
from mcal.parallel import pmap
from mcal.report.certificate import render_certificate, report_task, report_tasks, unit_file
from mcal.report.dcc import dcc_xml


def timed_task(job) -> tuple[float, float]:
    """One report task's CPU and wall time in its worker [s]."""
    c0, w0 = time.process_time(), time.perf_counter()
    report_task(job)
    return time.process_time() - c0, time.perf_counter() - w0


def main() -> None:
    """Run the measurements and print them as JSON."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--units", type=int, default=40)
    ap.add_argument("--scheme", default="twentyfour")
    ap.add_argument("--certificates", type=int, default=None, help="certificates timed")
    args = ap.parse_args()
    base = yaml.safe_load((ROOT / "configs/demo.yaml").read_text())
    base.pop("output", None)
    cfg = dict(base, scheme=args.scheme)
    raw = Path(tempfile.mkdtemp()) / "raw.csv"
    station_file(cfg, args.units, raw)
    r = mcal.calibrate(cfg, raw, attribution=False)
    dccs = {u.serial: dcc_xml(u, r.file) for u in r.units if u.valid}
    jobs = report_tasks(r, r.campaign.resolved_yaml(), 1e-6, dccs)
    certificates = [j for j in jobs if j[0] == "certificate"][: args.certificates]
    out: dict = {"scheme": args.scheme, "units": args.units, "certificates": len(certificates)}
    first = next(u for u in r.units if u.valid)
    html = render_certificate(first, unit_file(first, r.file))
    out["table_cells"] = html.count("<td") + html.count("<th")  # a certificate's
    for workers in (1, 2) if certificates else ():
        t0 = time.perf_counter()
        times = pmap(timed_task, certificates, workers)
        wall = time.perf_counter() - t0
        steady = times[2 * workers :]  # past each worker's first task
        out[f"workers_{workers}"] = {
            "wall_s_per_certificate": round(wall / len(certificates), 3),
            "task_cpu_s_median": round(statistics.median(c for c, _ in steady), 3),
            "task_wall_s_median": round(statistics.median(w for _, w in steady), 3),
        }
    report_task(jobs[0])  # the fonts and templates loaded
    t0 = time.perf_counter()
    report_task(jobs[0])
    out["summary_s"] = round(time.perf_counter() - t0, 2)
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
