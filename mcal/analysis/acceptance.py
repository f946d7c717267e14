"""Tolerances and the acceptance limits they set on each estimated coefficient.

Rules (per coefficient, in the unit's form):

- ``abs`` on k0 or k1: pass if ``|est − nominal| <= abs``;
- ``abs`` on E: pass if ``|est| <= abs`` (a misalignment should be zero, whatever its nominal);
- ``rel``: pass if ``|est − nominal| <= rel · |nominal|`` (needs a nonzero nominal), for E
  too: a relative tolerance on a misalignment bounds its change from the nominal, centred
  on the nominal (the reports say so).

A coefficient without a tolerance always passes and is reported as unchecked.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..errors import ConfigError
from ..physics.coefficients import COEFFICIENTS, GROUPS, group_of

if TYPE_CHECKING:
    from ..conformity import DecisionRule


@dataclass(frozen=True)
class Tolerance:
    """One coefficient's tolerance: ``kind`` is 'abs' or 'rel'.

    Attributes
    ----------
    kind : {'abs', 'rel'}
        Absolute (in the coefficient's unit) or relative (times |nominal|).
    value : float
        The tolerance half-width.
    """

    kind: str
    value: float

    def describe(self, unit: str, group: str | None = None) -> str:
        """The tolerance in words, saying what it is centred on: an absolute tolerance on a
        misalignment bounds |E| (centred on 0), any other on the nominal.
        """
        if self.kind == "abs":
            if group == "E":
                return f"|E| ≤ {self.value:g} {unit}"
            return f"nominal ± {self.value:g} {unit}"
        return f"nominal ± {self.value:g}·|nominal|"


def expand(per_name: dict[str, Tolerance]) -> dict[str, Tolerance]:
    """The tolerances per coefficient: group entries (k0, k1, E) applied to their
    coefficients, coefficient entries winning over their group's.

    Parameters
    ----------
    per_name : dict of str to Tolerance
        The ``tolerances`` section: keys are groups or coefficient names.

    Returns
    -------
    dict of str to Tolerance
        One entry per checked coefficient name; coefficients with no entry are unchecked.
    """
    out: dict[str, Tolerance] = {}
    for group, names in GROUPS.items():
        if group in per_name:
            out.update({n: per_name[group] for n in names})
    out.update({n: t for n, t in per_name.items() if n in COEFFICIENTS})
    return out


def limits(nominal: np.ndarray, tolerances: dict[str, Tolerance], where: str = "tolerances"):
    """The tolerance limits of each coefficient.

    An absolute tolerance on a misalignment bounds |E| (centred on 0); any other absolute
    tolerance is nominal ± value, a relative one nominal ± value·|nominal|.

    Parameters
    ----------
    nominal : ndarray[12]
        Nominal coefficients, in the config's form.
    tolerances : dict of str to Tolerance
        Per coefficient (:func:`expand`).
    where : str
        The prefix of an error's message (the config key).

    Returns
    -------
    lower, upper : ndarray[12]
        The tolerance limits T_L, T_U in each coefficient's unit, ±inf where unchecked.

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


# --- the decision rule applied to a campaign's coefficients -----------------------------------


@dataclass(frozen=True)
class Acceptance:
    """A decision rule applied to the 12 coefficients of one run (frozen).

    ``u`` is the measurement uncertainty of each coefficient: the standard deviation of its
    estimation error in the campaign's own simulation (noise model, tilt, scheme), from
    ``n_u`` pilot calibrations, with the Monte Carlo standard error ``u_se`` = u/√(2(n − 1)).
    ``U = k·u``; ``w`` the guard band; the acceptance limits are T ∓ w and the outer limits
    of the non-binary statements T ± w (all [12], ±inf where unchecked).

    Attributes
    ----------
    rule : DecisionRule
        The decision rule (:class:`mcal.conformity.DecisionRule`).
    u : ndarray[12]
        The measurement uncertainty: the estimation error's standard deviation in the
        campaign's pilot simulation, in each coefficient's unit (the config's form).
    u_se : ndarray[12]
        Its Monte Carlo standard error u/√(2(n − 1)).
    n_u : int
        The pilot's calibrations.
    U : ndarray[12]
        The expanded uncertainty k·u.
    w : ndarray[12]
        The guard bands.
    lower : ndarray[12]
        The tolerance limits T_L (−inf where unchecked).
    upper : ndarray[12]
        T_U (+inf where unchecked).
    accept_lower : ndarray[12]
        The acceptance limits T_L + w.
    accept_upper : ndarray[12]
        T_U − w.
    outer_lower : ndarray[12]
        T_L − w, for the non-binary statements.
    outer_upper : ndarray[12]
        T_U + w.
    """

    rule: DecisionRule
    u: np.ndarray
    u_se: np.ndarray
    n_u: int
    U: np.ndarray
    w: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    accept_lower: np.ndarray
    accept_upper: np.ndarray
    outer_lower: np.ndarray
    outer_upper: np.ndarray

    def record(self) -> dict:
        """JSON-ready per coefficient (the limits None where unchecked)."""

        def num(x):
            return float(x) if np.isfinite(x) else None

        return {
            name: {
                "u": float(self.u[i]),
                "u_se": float(self.u_se[i]),
                "U": float(self.U[i]),
                "k": float(self.rule.k),
                "w": float(self.w[i]),
                "accept_lower": num(self.accept_lower[i]),
                "accept_upper": num(self.accept_upper[i]),
            }
            for i, name in enumerate(COEFFICIENTS)
        }


def apply_rule(rule, u, u_se, n_u, lower, upper, priors, where: str = "decision") -> Acceptance:
    """The guard bands and acceptance limits of a decision rule, for the
    measurement uncertainty of each coefficient.

    Parameters
    ----------
    rule : DecisionRule
        The config's rule (simple, guarded, relaxed; :class:`mcal.conformity.DecisionRule`).
    u : ndarray[12]
        Measurement uncertainty of each coefficient, in its unit (the pilot's error spread,
        :func:`mcal.workflow.pilot.measurement_uncertainty`).
    u_se : ndarray[12]
        Its Monte Carlo standard error.
    n_u : int
        The pilot's sample count.
    lower, upper : ndarray[12]
        Tolerance limits (:func:`limits`), ±inf where unchecked.
    priors : list of (frozen scipy.stats distribution, float or None)
        The true-value distribution of each coefficient (:func:`mcal.conformity.prior_of`),
        for a risk-based guard band; None each otherwise.
    where : str
        The prefix of an error's message.

    Returns
    -------
    Acceptance
        U = k·u, w, the acceptance limits T ∓ w and the outer limits T ± w, per coefficient.

    Raises
    ------
    ConfigError
        A guard band that leaves no acceptance interval (w ≥ half the tolerance), or a risk
        target out of reach.

    References
    ----------
    ILAC-G8:09/2019 §4.2; JCGM 106:2012 §8.
    """
    w = np.zeros(12)
    for i, name in enumerate(COEFFICIENTS):
        if not (np.isfinite(lower[i]) or np.isfinite(upper[i])):
            continue
        try:
            w[i] = rule.guard_band(i, float(u[i]), float(lower[i]), float(upper[i]), priors[i])
        except ValueError as e:
            raise ConfigError(f"{where}: {name}: {e}") from None
        half = 0.5 * (upper[i] - lower[i])
        if np.isfinite(half) and w[i] >= half:
            raise ConfigError(
                f"{where}.guard: {name}: the guard band w = {w[i]:g} leaves no acceptance "
                f"interval (tolerance half-width {half:g}, u = {u[i]:g}); use a smaller guard "
                "band or a looser tolerance"
            )
    al = np.where(np.isfinite(lower), lower + w, lower)
    au = np.where(np.isfinite(upper), upper - w, upper)
    ol = np.where(np.isfinite(lower), lower - w, lower)
    ou = np.where(np.isfinite(upper), upper + w, upper)
    return Acceptance(
        rule=rule,
        u=np.asarray(u, dtype=float),
        u_se=np.asarray(u_se, dtype=float),
        n_u=int(n_u),
        U=rule.k * np.asarray(u, dtype=float),
        w=w,
        lower=np.asarray(lower, dtype=float),
        upper=np.asarray(upper, dtype=float),
        accept_lower=al,
        accept_upper=au,
        outer_lower=ol,
        outer_upper=ou,
    )
