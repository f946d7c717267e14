"""The model checks of attribution: the posterior predictive fit check of the measured data
under the fitted explanation (:func:`fit_check`), and the data-alone comparison of the best
tilt-only and the best change-only explanations by likelihood alone (:func:`data_alone`),
which says whether the priors or the data decide the cause.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats

from ...physics.coefficients import COEFFICIENTS
from . import sampling
from .modes import _global_patterns
from .priors import PATTERNS, X_INDEX
from .problem import InferenceProblem
from .results import (
    DataAloneCheck,
    FitCheck,
)

#: The prior variants of the sensitivity check: (label, factor on the odds of p_change,
#: factor on the odds of prior_beyond_spec). Odds, so that a probability of 0.5 can double.

#: A fit check p-value below this: the data fit no explanation.
MISFIT_P = 1e-3


def _residual_names(problem: InferenceProblem, kind: str) -> list[list[str]]:
    """Names of the fit check's residuals, [3][m]."""
    if kind == "coefficients":
        return [[COEFFICIENTS[j] for j in X_INDEX[i]] for i in range(3)]
    axes = ("x", "y", "z")
    return [
        [f"position {p + 1} ({code}) out_{axes[i]}" for p, code in enumerate(problem.scheme.codes)]
        for i in range(3)
    ]


def fit_check(problem, lik, theta_map, patterns, n_identified: int) -> tuple[FitCheck, dict]:
    """A posterior predictive check of the measurement under the fitted
    explanation: the tilt at the posterior mode and each accelerometer's most probable change
    pattern, with the changed coefficients at their fitted values (a change of any size is part
    of the explanation, never a misfit) and the unchanged ones at their reference. χ² is the
    whitened residual with the changed coefficients fitted (Woodbury: χ² with m − (number
    changed) degrees of freedom per accelerometer under the model), less the angles the data
    identify. The standardised residuals name the observations at fault.

    Parameters
    ----------
    problem : InferenceProblem
        The problem.
    lik : SpikeSlabLikelihood
        The unit's likelihood.
    theta_map : ndarray[3]
        The posterior mode [arcsec].
    patterns : ndarray[3]
        Each accelerometer's most probable change pattern (index of 16).
    n_identified : int
        The angles the data identify.

    Returns
    -------
    check : FitCheck
        χ², its degrees of freedom, p-value and whether it is a misfit.
    residuals : dict
        The standardised residuals per observation.
    """
    chi2_i = lik.changed_residual(theta_map, patterns)  # [3]
    chi2 = float(chi2_i.sum())
    n_changed = int(PATTERNS[patterns].sum())
    dof = max(1, 3 * lik.obs.m - n_changed - n_identified)
    p = float(stats.chi2.sf(chi2, dof))
    r = lik.fitted_residuals(theta_map, patterns)  # [3, m], y − the fitted prediction
    z = r / np.sqrt(np.diagonal(lik.obs.S, axis1=-2, axis2=-1))  # S [m, m] or [3, m, m]
    names = _residual_names(problem, lik.obs.kind)
    residuals = {names[i][j]: float(z[i, j]) for i in range(3) for j in range(lik.obs.m)}
    worst = sorted(
        (n for n, v in residuals.items() if abs(v) > 4), key=lambda n: -abs(residuals[n])
    )
    check = FitCheck(
        chi2=chi2,
        dof=dof,
        p_value=p,
        misfit=bool(p < MISFIT_P),
        threshold=MISFIT_P,
        worst=worst,
        implausible=[n for n in worst if abs(residuals[n]) > 20],
        largest={n: residuals[n] for n in sorted(residuals, key=lambda n: -abs(residuals[n]))[:8]},
    )
    return check, residuals


@dataclass(frozen=True)
class DataAlone:
    """The two pure explanations of a unit compared by their fit alone — no p_change, no
    tilt prior, no slab: χ² of the best *tilt only* (every coefficient at its reference
    spike, the tilt free within the prior's bounds) and of the best *change only* (a level
    table, up to :data:`MAX_CHANGES` coefficients free), and whether both fit.

    Attributes
    ----------
    chi2_tilt : float
        χ² of the best tilt-only explanation.
    chi2_change : float
        χ² of the best change-only explanation.
    dof_tilt : int
        Its degrees of freedom.
    dof_change : int
        Its degrees of freedom.
    change_pattern : tuple[str, ...]
        The coefficients the best change-only explanation frees.
    tilt_arcsec : tuple[float, float, float]
        The best tilt-only explanation.
    tilt_beyond : bool
        ... puts the table beyond its levelling spec.
    """

    chi2_tilt: float
    chi2_change: float
    dof_tilt: int
    dof_change: int
    change_pattern: tuple[str, ...]  # the coefficients the best change-only explanation frees
    tilt_arcsec: tuple[float, float, float]  # the best tilt-only explanation
    tilt_beyond: bool  # ... puts the table beyond its levelling spec

    def record(self, undecided: bool) -> DataAloneCheck:
        """verdict.json's record of the comparison (``undecided``: :meth:`undecided`)."""
        return DataAloneCheck(
            chi2_tilt_only=self.chi2_tilt,
            dof_tilt_only=self.dof_tilt,
            tilt_only_arcsec=list(self.tilt_arcsec),
            chi2_change_only=self.chi2_change,
            dof_change_only=self.dof_change,
            change_only=list(self.change_pattern),
            log_likelihood_ratio=self.log_lr,
            undecided=undecided,
        )

    @property
    def log_lr(self) -> float:
        """Log of the likelihood ratio, tilt only against change only."""
        return 0.5 * (self.chi2_change - self.chi2_tilt)

    def fits(self, chi2: float, dof: int) -> bool:
        """Whether an explanation with this χ² on ``dof`` degrees of freedom fits the data
        (p ≥ :data:`MISFIT_P`).
        """
        return bool(stats.chi2.sf(chi2, max(dof, 1)) >= MISFIT_P)

    def undecided(self, threshold: float) -> bool:
        """Both pure explanations fit, neither by the threshold's odds better than the other,
        and the tilt-only one is a table beyond its spec: the data alone cannot tell a tilted
        table from a changed unit. A best tilt-only explanation within the spec is no
        turntable explanation (the unit unchanged on a table in spec).
        """
        both = self.fits(self.chi2_tilt, self.dof_tilt) and self.fits(
            self.chi2_change, self.dof_change
        )
        tie = abs(self.log_lr) < np.log(threshold / (1.0 - threshold))
        return bool(both and tie and self.tilt_beyond)


#: The change-only explanation frees at most this many coefficients (a rotation of the unit
#: about one axis is two).
MAX_CHANGES = 2


def data_alone(problem: InferenceProblem, lik, starts: np.ndarray) -> DataAlone:
    """The data-alone comparison of one unit: the best tilt-only explanation
    against the best change-only one (up to two changed coefficients), by likelihood alone (no
    change prior, no tilt prior). The second change may be fitting noise, which only makes a
    tie, an inconclusive verdict, more likely.

    Parameters
    ----------
    problem : InferenceProblem
        The problem.
    lik : SpikeSlabLikelihood
        The unit's likelihood.
    starts : ndarray[k, 3]
        Tilts to start the tilt-only search from (the posterior's modes) [arcsec].

    Returns
    -------
    DataAlone
        Both explanations' χ² and degrees of freedom, the coefficients the change-only one
        frees, and the tilt-only one's tilt [arcsec] and whether it is beyond the spec.
    """
    from scipy.optimize import minimize

    free = problem.tilt.free
    bounds = []
    for j in free:
        a = problem.tilt.angles[j]
        bounds.append((a.low, a.high))

    def half_minus_chi2(x):  # −χ²/2 at tilts x [n, d], a log-likelihood for Newton's method
        th = np.zeros((len(x), 3))
        th[:, free] = x
        return -0.5 * lik.tilt_only_residual(th)

    def chi2_tilt(x):  # the same χ² at one tilt, for L-BFGS
        return -2.0 * float(half_minus_chi2(np.atleast_2d(x))[0])

    lo, hi = np.array(bounds).T
    cap = np.asarray(problem.tilt.std)[free]
    best_x, best = None, np.inf
    for start in np.vstack([np.zeros(3), starts]):
        x0 = start[free]
        x, ok = sampling.newton_max(
            half_minus_chi2, x0, sampling.local_scale(half_minus_chi2, x0, cap)
        )
        if ok and np.all((x >= lo) & (x <= hi)):
            fun = -2.0 * float(half_minus_chi2(x[None])[0])
        else:  # no interior maximum found: the bounded quasi-Newton search
            r = minimize(chi2_tilt, x0, method="L-BFGS-B", bounds=bounds)
            x, fun = r.x, float(r.fun)
        if fun < best:
            best_x, best = x, fun
    patterns = np.array(_global_patterns(MAX_CHANGES))  # [P, 3]
    per_acc = lik.free_residuals(np.zeros(3))  # [3, 16] on a level table
    chi2s = per_acc[np.arange(3), patterns].sum(axis=1)  # [P]
    i = int(np.argmin(chi2s))
    freed = PATTERNS[patterns[i]]  # [3, 4]
    names = tuple(COEFFICIENTS[X_INDEX[a][b]] for a, b in zip(*np.nonzero(freed), strict=True))
    th = np.zeros(3)
    th[free] = best_x
    n = 3 * lik.obs.m
    return DataAlone(
        chi2_tilt=best,
        chi2_change=float(chi2s[i]),
        dof_tilt=n - len(free),
        dof_change=n - len(names),
        change_pattern=names,
        tilt_arcsec=(float(th[0]), float(th[1]), float(th[2])),
        tilt_beyond=bool(np.any(np.abs(th[free]) > problem.spec_arcsec)),
    )


__all__ = ["MAX_CHANGES", "MISFIT_P", "DataAlone", "data_alone", "fit_check"]
