"""Tolerances and the acceptance limits they set on each estimated coefficient.

Rules (per coefficient, in the unit's form):

- ``abs`` on k0 or k1: pass if ``|est − nominal| <= abs``;
- ``abs`` on E: pass if ``|est| <= abs`` (a misalignment should be zero, whatever its nominal);
- ``rel``: pass if ``|est − nominal| <= rel · |nominal|`` (needs a nonzero nominal).

A coefficient without a tolerance always passes and is reported as unchecked.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from ..physics.coefficients import COEFFICIENTS, GROUPS, group_of


@dataclass(frozen=True)
class Tolerance:
    """One coefficient's tolerance: ``kind`` is 'abs' or 'rel'."""

    kind: str
    value: float

    def describe(self, unit: str) -> str:
        return f"±{self.value:g} {unit}" if self.kind == "abs" else f"±{self.value:g}·|nominal|"


def expand(per_name: dict[str, Tolerance]) -> dict[str, Tolerance]:
    """Group entries (k0, k1, E) applied to their coefficients; coefficient entries win."""
    out: dict[str, Tolerance] = {}
    for group, names in GROUPS.items():
        if group in per_name:
            out.update({n: per_name[group] for n in names})
    out.update({n: t for n, t in per_name.items() if n in COEFFICIENTS})
    return out


def limits(nominal: np.ndarray, tolerances: dict[str, Tolerance], where: str = "tolerances"):
    """Lower and upper acceptance limits, ndarray[12] each (±inf where unchecked).

    Raises
    ------
    ConfigError
        A relative tolerance on a coefficient whose nominal is 0.
    """
    lower = np.full(12, -np.inf)
    upper = np.full(12, np.inf)
    for i, name in enumerate(COEFFICIENTS):
        tol = tolerances.get(name)
        if tol is None:
            continue
        centre = 0.0 if (group_of(name) == "E" and tol.kind == "abs") else nominal[i]
        if tol.kind == "abs":
            half = tol.value
        else:
            if nominal[i] == 0:
                raise ConfigError(
                    f"{where}: {name} has a relative tolerance (rel = {tol.value:g}) but its "
                    "nominal is 0; give an absolute tolerance (abs) for it"
                )
            half = tol.value * abs(nominal[i])
        lower[i], upper[i] = centre - half, centre + half
    return lower, upper
