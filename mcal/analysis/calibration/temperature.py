"""Temperature coefficients from a calibration at several temperatures (issue 25 item 5).

A unit calibrated with the same scheme at temperatures T_1 … T_n (runs ``<serial>@<T>C`` of
one raw file, :mod:`mcal.io.station`) has each bias and scale factor c_r with its standard
uncertainty u_r per run. Each is fitted by weighted least squares (weights 1/u_r²) as

    c(T) = c_ref + a (T − T_ref)                    (linear), or
    c(T) = c_ref + a (T − T_ref) + b (T − T_ref)²   (quadratic),

T_ref the reference temperature (``calibration.reference_temperature``, default the mean of
the runs'). The quadratic is chosen by the data: with n ≥ 4 runs, where the F-test of the extra
term, F = (χ²_lin − χ²_quad) / (χ²_quad / (n − 3)), has a p-value below
:data:`QUADRATIC_P` on (1, n − 3) degrees of freedom; three runs fit a quadratic exactly and
leave nothing to test it with, so the model is linear and says so. The parameters'
covariance is the weighted fit's (the runs' u as known, ν = ∞), scaled by χ²/ν where the runs
scatter more than their u (ν = n − order − 1 > 0 and χ²/ν > 1, then with ν degrees of
freedom): a model is never more confident than its runs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .results import TemperatureCoefficient, TemperatureModel
from .terms import coverage_factor

#: The F-test's level for the quadratic term.
QUADRATIC_P = 0.05
#: The coefficients with a temperature model: bias and scale factor (the misalignments are
#: mechanical; their runs are reported, not modelled).
MODELLED = ("k0_x", "k0_y", "k0_z", "k1_x", "k1_y", "k1_z")


@dataclass(frozen=True)
class TemperatureFit:
    """One coefficient's temperature model (:func:`fit_temperature`).

    Attributes
    ----------
    order : int
        1 linear, 2 quadratic.
    params : ndarray
        [c_ref, a(, b)].
    cov : ndarray
        Their covariance.
    chi2 : float
        χ² of the weighted fit.
    dof : int
        N − order − 1.
    p_quadratic : float | None
        The F-test's p-value (None with fewer than 4 runs).
    scaled : bool
        The covariance was scaled by χ²/ν.
    reason : str
        Why this order, in words.
    """

    order: int  # 1 linear, 2 quadratic
    params: np.ndarray  # [c_ref, a(, b)]
    cov: np.ndarray  # their covariance
    chi2: float
    dof: int  # n − order − 1
    p_quadratic: float | None  # the F-test's p-value (None with fewer than 4 runs)
    scaled: bool  # the covariance was scaled by χ²/ν
    reason: str


def _wls(x: np.ndarray, y: np.ndarray, u: np.ndarray, order: int):
    X = np.vander(x, order + 1, increasing=True)
    W = 1.0 / np.square(u)
    cov = np.linalg.inv(X.T @ (W[:, None] * X))
    beta = cov @ X.T @ (W * y)
    chi2 = float(np.sum(W * np.square(y - X @ beta)))
    return beta, cov, chi2


def fit_temperature(
    T: np.ndarray, y: np.ndarray, u: np.ndarray, reference: float
) -> TemperatureFit:
    """The temperature model of one coefficient from its runs (module
    docstring): weighted least squares, linear or quadratic as the F-test decides.

    Parameters
    ----------
    T : ndarray
        The runs' mean temperatures [°C]; at least two distinct.
    y : ndarray
        The coefficient's value in each run, in its unit.
    u : ndarray
        Their standard uncertainties (the weights are 1/u²).
    reference : float
        The reference temperature [°C] the model is centred on.

    Returns
    -------
    TemperatureFit
        The order, the parameters (value at the reference, per °C, per °C²) with their
        covariance (scaled by χ²/ν where the scatter exceeds the u's), χ², ν and the F-test's
        p-value.
    """
    from scipy import stats

    x = np.asarray(T, float) - reference
    y, u = np.asarray(y, float), np.asarray(u, float)
    n = len(x)
    lin = _wls(x, y, u, 1)
    order, (beta, cov, chi2), p_quad = 1, lin, None
    if n >= 4:
        quad = _wls(x, y, u, 2)
        chi2_q = quad[2]
        F = (lin[2] - chi2_q) / (chi2_q / (n - 3)) if chi2_q > 0 else np.inf
        p_quad = float(stats.f.sf(F, 1, n - 3))
        if p_quad < QUADRATIC_P:
            order, (beta, cov, chi2) = 2, quad
        reason = (
            f"quadratic: the F-test of the quadratic term gives p = {p_quad:.3g} < {QUADRATIC_P}"
            if order == 2
            else f"linear: the F-test of a quadratic term gives p = {p_quad:.3g} ≥ {QUADRATIC_P}"
        )
    else:
        reason = (
            f"linear: {n} temperatures leave no degree of freedom to test a quadratic term "
            "(4 or more do)"
        )
    dof = n - order - 1
    scaled = dof > 0 and chi2 / dof > 1.0
    if scaled:
        cov = cov * (chi2 / dof)
    return TemperatureFit(order, beta, cov, chi2, dof, p_quad, scaled, reason)


def temperature_models(records, coverage: float, reference: float | None) -> dict:
    """The temperature models of every unit calibrated at several
    temperatures (records with an ``item``), from its valid runs; a unit with fewer than two
    valid runs has none.

    Parameters
    ----------
    records : list of UnitCalibration
        The runs' records.
    coverage : float
        The coverage probability of U.
    reference : float or None
        The reference temperature [°C] (``calibration.reference_temperature``); None: each
        unit's mean temperature.

    Returns
    -------
    dict of str to TemperatureModel
        Per item, bias and scale factor against temperature with U.
    """
    items: dict[str, list] = {}
    for r in records:
        if r.item is not None:
            items.setdefault(r.item, []).append(r)
    out = {}
    for item, runs in items.items():
        valid = [r for r in runs if r.valid]
        if len({round(r.temperature_c, 1) for r in valid}) < 2:
            continue
        T = np.array([r.temperature_c for r in valid])
        ref = float(np.mean(T)) if reference is None else float(reference)
        coefficients = {}
        for name in MODELLED:
            c = [r.coefficients[name] for r in valid]
            fit = fit_temperature(
                T, np.array([x.value for x in c]), np.array([x.u for x in c]), ref
            )
            nu = float(fit.dof) if fit.scaled else np.inf
            k = float(coverage_factor(np.array([nu]), coverage)[0])
            sd = np.sqrt(np.diag(fit.cov))
            coefficients[name] = TemperatureCoefficient(
                unit=c[0].unit,
                order=fit.order,
                model=fit.reason,
                at_reference=float(fit.params[0]),
                u_at_reference=float(sd[0]),
                U_at_reference=float(k * sd[0]),
                slope=float(fit.params[1]),
                u_slope=float(sd[1]),
                U_slope=float(k * sd[1]),
                quadratic=float(fit.params[2]) if fit.order == 2 else None,
                u_quadratic=float(sd[2]) if fit.order == 2 else None,
                p_quadratic=fit.p_quadratic,
                chi2=fit.chi2,
                dof=fit.dof,
                k=k,
                dof_u=nu if np.isfinite(nu) else None,
            )
        out[item] = TemperatureModel(
            runs={r.serial: float(r.temperature_c) for r in runs},
            reference_c=ref,
            coefficients=coefficients,
            excluded=[r.serial for r in runs if not r.valid],
        )
    return out


__all__ = ["MODELLED", "QUADRATIC_P", "TemperatureFit", "fit_temperature", "temperature_models"]
