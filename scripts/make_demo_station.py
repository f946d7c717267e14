"""Make configs/demo-station.csv: the test station's per-position outputs of five units of the
demo lot (configs/demo.yaml: twelve-180, level convention, pulse outputs), for
``mcal calibrate`` in ``make demo``.

Each position is the mean of n = 100 samples with white noise of std 0.1 pulse per sample
(so 0.01 per position mean, the demo's noise model), on a base tilted by a few arcseconds:

    ST-01  nominal unit, tilt α = 3″, β = −2″                         -> meets the specification
    ST-02  nominal unit, tilt α = −6″, β = 4″                         -> meets the specification
    ST-03  E_xy = 6e-5 rad (tolerance |E| ≤ 4e-5), tilt α = 2″, β = 1″  -> fails; attributed
    ST-04  nominal unit, positions 3 and 5 exchanged in the file       -> the check names them
    ST-05  nominal unit, tilt α = 12″, β = −9″ (beyond a 10″ levelling spec)

Run from the repository root: python scripts/make_demo_station.py
"""

from __future__ import annotations

import csv
import datetime as dt
from pathlib import Path

import numpy as np

from mcal.config import load_config, resolve
from mcal.physics.coefficients import COEFFICIENTS, convert
from mcal.physics.model import outputs, specific_forces
from mcal.physics.rotations import rotation_soa

ROOT = Path(__file__).resolve().parents[1]
ARCSEC = np.pi / 648000.0
N, STD = 100, 0.1
UNITS = [
    ("ST-01", (3.0, -2.0), {}, None),
    ("ST-02", (-6.0, 4.0), {}, None),
    ("ST-03", (2.0, 1.0), {"E_xy": 6.0e-5}, None),
    ("ST-04", (1.0, 1.0), {}, (2, 4)),
    ("ST-05", (12.0, -9.0), {}, None),
]


def main() -> None:
    """Write configs/demo-station.csv."""
    c = load_config(ROOT / "configs" / "demo.yaml")
    rng = np.random.default_rng(2026)
    start = dt.datetime(2026, 12, 10, 8, 0, tzinfo=dt.UTC)
    rows = []
    for k, (serial, (a, b), changed, swap) in enumerate(UNITS):
        truth = resolve.nominal(c).copy()
        for name, value in changed.items():
            truth[COEFFICIENTS.index(name)] = value
        R = rotation_soa(a * ARCSEC, b * ARCSEC, 0.0)
        y = outputs(
            convert(truth, c.spec.unit.form, "output"),
            specific_forces(resolve.scheme(c), R, "level"),
        )
        samples = y[:, None, :] + rng.normal(0.0, STD, (len(y), N, 3))
        mean, std = samples.mean(axis=1), samples.std(axis=1, ddof=1)
        if swap is not None:
            i, j = swap
            mean[[i, j]], std[[i, j]] = mean[[j, i]], std[[j, i]]
        for p in range(resolve.scheme(c).n_positions):
            t = start + dt.timedelta(hours=k, minutes=4 * p)
            rows.append(
                [
                    serial,
                    p + 1,
                    *(f"{v:.6f}" for v in mean[p]),
                    N,
                    *(f"{v:.4f}" for v in std[p]),
                    t.isoformat(timespec="seconds"),
                ]
            )
    path = ROOT / "configs" / "demo-station.csv"
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(
            ["unit", "position", "out_x", "out_y", "out_z", "n", "std_x", "std_y", "std_z", "time"]
        )
        w.writerows(rows)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
