"""Reading a station file whose rows name their position by code (docs/performance.md).

    .venv/bin/python scripts/station_codes.py [--units 1000]

The demo station's unit ST-01 (configs/demo-station.csv) copied under ``--units`` serials,
once with the positions by number and once by code (``UNW``), each read by
:func:`mcal.io.station.read_station`. Prints one JSON object: the rows and both read times
[s], best of three.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import pandas as pd

from mcal.config import load_config, resolve
from mcal.io.station import read_station

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    """Write both files, read each three times, print the figures."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--units", type=int, default=1000)
    args = ap.parse_args()
    codes = resolve.scheme(load_config(ROOT / "configs" / "demo.yaml")).codes
    demo = pd.read_csv(ROOT / "configs" / "demo-station.csv")
    one = demo[demo["unit"] == "ST-01"]
    numbered = pd.concat([one.assign(unit=f"U{k:05d}") for k in range(args.units)])
    coded = numbered.assign(position=[codes[p - 1] for p in numbered["position"]])
    out = {"rows": len(numbered)}
    with tempfile.TemporaryDirectory() as tmp:
        for name, frame in (("numbers", numbered), ("codes", coded)):
            path = Path(tmp) / f"{name}.csv"
            frame.to_csv(path, index=False)
            times = []
            for _ in range(3):
                t0 = time.perf_counter()
                read_station(path, codes)
                times.append(time.perf_counter() - t0)
            out[f"{name}_s"] = round(min(times), 3)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
