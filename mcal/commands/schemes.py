"""``mcal schemes``: every named position scheme with its positions."""

from __future__ import annotations

import numpy as np

from ..physics.schemes import SCHEMES, build_scheme


def main(args) -> int:
    """``mcal schemes`` with the parsed arguments ``args``; the exit status."""
    for name, info in SCHEMES.items():
        s = build_scheme(name)
        print(f"{name}: {s.n_positions} positions — {info.description}")
        for k, (code, u) in enumerate(zip(s.codes, s.U, strict=True), 1):
            f = " ".join(f"{int(v):+d}" if v else " 0" for v in np.round(u))
            print(f"  {k:2d}  {code}  u = [{f}] g")
    return 0
