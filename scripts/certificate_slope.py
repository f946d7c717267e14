"""The certificates' cost per unit in ``mcal calibrate`` (docs/calibration.md, Speed): the same
command with and without ``--no-report`` at each fleet size, on all cores, and the cost per
unit of the reports; between two sizes the slope is the marginal cost of one certificate
(the fixed costs, the pool's start and the summary's figures, cancel).

    .venv/bin/python scripts/certificate_slope.py 20 80 [--scheme twelve-180]

Prints one line per size: wall time with and without the reports [s] and the reports' time
per unit [s]; then the slope between the first and the last size.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_calibrate import ROOT, station_file, timed

base = yaml.safe_load((ROOT / "configs/demo.yaml").read_text())
base.pop("output", None)
mcal = [str(ROOT / ".venv/bin/mcal")]
tmp = Path(tempfile.mkdtemp())
res = {}
args = sys.argv[1:]
scheme = args.pop(args.index("--scheme") + 1) if "--scheme" in args else "twelve-180"
sizes = [int(a) for a in args if a != "--scheme"]
for n in sizes:
    station_file(dict(base, scheme=scheme), n, tmp / f"{n}.csv")
    (tmp / f"{n}.yaml").write_text(yaml.safe_dump(dict(base, scheme=scheme)))
    cmd = [
        *mcal,
        "calibrate",
        str(tmp / f"{n}.yaml"),
        "--raw",
        str(tmp / f"{n}.csv"),
        "--no-attribution",
        "-o",
        str(tmp / f"o{n}"),
    ]
    w = timed(cmd, 1)
    wo = timed([*cmd, "--no-report"], 1)
    res[n] = (round(w, 2), round(wo, 2), round((w - wo) / n, 3))
    print(n, res[n], flush=True)
if len(sizes) > 1:
    a, b = sizes[0], sizes[-1]
    print("marginal s per certificate", round((res[b][0] - res[a][0]) / (b - a), 3))
