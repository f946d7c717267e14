"""Calibration intervals and the drift between calibrations (issue 26 item 4), from a unit
family's recalibration record in the history.

**Interval** (NCSLI RP-1, method S2 with its exponential reliability model). Each recalibration
of a unit gives an interval t_i (days since its previous calibration) and whether the unit was
within tolerance when received (y_i, the conformity of the later calibration). With the
reliability R(t) = exp(−λt) the log-likelihood is

    ℓ(λ) = Σ_{y=1} (−λ t_i) + Σ_{y=0} ln(1 − e^{−λ t_i}),

maximised over λ (λ̂ = 0 when no unit was ever found out of tolerance); the recommended interval
for a reliability target R* is T* = −ln R* / λ̂, with the 95 % likelihood-ratio bounds of λ
(ℓ(λ̂) − ℓ(λ) = χ²₁(0.95)/2 = 1.92) carried to T*. With every interval equal, λ̂ = −ln(p̂)/t
(p̂ the in-tolerance fraction): the closed form the tests check. The model is a choice (RP-1
lists others, e.g. Weibull for wear-out) and says so in the output.

**Drift** between consecutive calibrations of a unit, per coefficient: Δ = c₂ − c₁ with
u(Δ) = √(u₁² + u₂²) (the two calibrations independent), its z and two-sided normal p-value
(the u's degrees of freedom are not stored: large-ν approximation), and Δ per day.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: ℓ(λ̂) − ℓ(λ) at the 95 % likelihood-ratio bound, χ²₁(0.95)/2.
LR_95 = 1.920729410347062


@dataclass(frozen=True)
class IntervalResult:
    """The exponential reliability model of a family's recalibrations.

    Attributes
    ----------
    intervals : int
        The recalibration intervals.
    in_tolerance : int
        Of which in tolerance when received.
    mean_days : float
        Their mean [days].
    rate : float
        Λ̂ [1/day].
    rate_bounds : tuple[float, float]
        95 % likelihood-ratio bounds.
    target : float
        The reliability target R*.
    recommended_days : float
        T* (inf when no unit was out of tolerance).
    recommended_bounds : tuple[float, float]
        T* at the rate's bounds (upper, lower).
    """

    intervals: int
    in_tolerance: int
    mean_days: float
    rate: float  # λ̂ [1/day]
    rate_bounds: tuple[float, float]  # 95 % likelihood-ratio bounds
    target: float
    recommended_days: float  # T* (inf when no unit was out of tolerance)
    recommended_bounds: tuple[float, float]  # T* at the rate's bounds (upper, lower)


def _loglik(lam: float, t: np.ndarray, y: np.ndarray) -> float:
    out = -lam * np.sum(t[y])
    if np.any(~y):
        with np.errstate(divide="ignore"):
            out += float(np.sum(np.log(-np.expm1(-lam * t[~y]))))
    return float(out)


def exponential_interval(t_days, in_tolerance, target: float = 0.9) -> IntervalResult:
    """The method-S2 calibration interval of a recalibration record
    (module docstring): the exponential reliability model R(t) = exp(−λt) fitted by maximum
    likelihood.

    Parameters
    ----------
    t_days : array_like
        The intervals between consecutive calibrations of the units [days], > 0.
    in_tolerance : array_like of bool
        Whether each unit was within tolerance when received (the later calibration
        conformed).
    target : float
        The reliability target R* in (0, 1): the fraction of units to be in tolerance at
        recalibration.

    Returns
    -------
    IntervalResult
        λ̂ [1/day] with its 95 % likelihood-ratio bounds, and the recommended interval
        T* = −ln R* / λ̂ [days] with its bounds (inf when no unit was out of tolerance).

    References
    ----------
    NCSLI RP-1, method S2.
    """
    from scipy import optimize

    t = np.asarray(t_days, dtype=float)
    y = np.asarray(in_tolerance, dtype=bool)
    if len(t) == 0 or np.any(t <= 0):
        raise ValueError("intervals must be positive and at least one")
    if not 0 < target < 1:
        raise ValueError("the reliability target must lie strictly between 0 and 1")
    scale = 1.0 / float(np.mean(t))
    if y.all():
        lam = 0.0
    elif not y.any():
        lam = math.inf
    else:
        res = optimize.minimize_scalar(
            lambda x: -_loglik(math.exp(x) * scale, t, y), bounds=(-30, 10), method="bounded",
            options={"xatol": 1e-10},
        )  # fmt: skip
        lam = math.exp(res.x) * scale
    peak = _loglik(lam, t, y) if math.isfinite(lam) else 0.0

    def bound(side: int) -> float:
        if side < 0 and lam == 0.0:
            return 0.0
        if side > 0 and not math.isfinite(lam):
            return math.inf

        def drop(x: float) -> float:  # noqa: E306
            return peak - _loglik(math.exp(x) * scale, t, y) - LR_95

        start = math.log(lam / scale) if 0 < lam < math.inf else (-30.0 if lam == 0 else 10.0)
        far = start + 40.0 * side
        return math.exp(optimize.brentq(drop, *sorted((start, far)))) * scale

    lo, hi = bound(-1), bound(+1)

    def T(rate: float) -> float:
        return (
            math.inf
            if rate == 0
            else (0.0 if not math.isfinite(rate) else -math.log(target) / rate)
        )

    return IntervalResult(
        len(t), int(y.sum()), float(np.mean(t)), lam, (lo, hi), target, T(lam), (T(hi), T(lo))
    )


@dataclass(frozen=True)
class Drift:
    """One coefficient's change between two consecutive calibrations of a unit.

    Attributes
    ----------
    unit : str
        The unit.
    coefficient : str
        The coefficient.
    first : str
        Time of the earlier calibration.
    second : str
        The later calibration's time.
    days : float
        Between them [days].
    delta : float
        c₂ − c₁, in the coefficient's unit.
    u : float
        u(Δ) = √(u₁² + u₂²).
    z : float
        Δ / u(Δ).
    p : float
        The two-sided normal p-value.
    """

    unit: str
    coefficient: str
    first: str  # time of the earlier calibration
    second: str
    days: float
    delta: float
    u: float
    z: float
    p: float


def drifts(frame) -> list[Drift]:
    """Every consecutive pair of a unit's valid calibrations, per coefficient:
    Δ = c₂ − c₁ with u(Δ) = √(u₁² + u₂²), its z and two-sided normal p-value (large-ν
    approximation), in time order.

    Parameters
    ----------
    frame : pandas.DataFrame
        Rows of :meth:`mcal.io.history.History.frame`; only ``calibrate`` runs with status
        ``valid`` and a value, u_c and time are used.

    Returns
    -------
    list of Drift
        One per unit, coefficient and consecutive pair; ``days`` between them, ``delta`` and
        ``u`` in the coefficient's unit.
    """
    import pandas as pd
    from scipy import stats

    f = frame[(frame.command == "calibrate") & (frame.status == "valid")]
    f = f.dropna(subset=["u_c", "value", "time_utc"])
    out = []
    for (unit, name), g in f.groupby(["unit", "coefficient"]):
        g = g.sort_values("time_utc")
        times = pd.to_datetime(g.time_utc, utc=True)
        v, u = g.value.to_numpy(), g.u_c.to_numpy()
        for k in range(1, len(g)):
            du = math.hypot(u[k - 1], u[k])
            z = (v[k] - v[k - 1]) / du if du > 0 else math.inf
            out.append(Drift(
                str(unit), str(name), str(g.time_utc.iloc[k - 1]), str(g.time_utc.iloc[k]),
                (times.iloc[k] - times.iloc[k - 1]).total_seconds() / 86400.0,
                float(v[k] - v[k - 1]), du, float(z), float(2 * stats.norm.sf(abs(z))),
            ))  # fmt: skip
    return out


def recalibrations(frame) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The recalibration record of each family (the campaign's name) for
    :func:`exponential_interval`.

    Parameters
    ----------
    frame : pandas.DataFrame
        Rows of :meth:`mcal.io.history.History.frame`; only valid ``calibrate`` runs with a
        conformity and a time are used, one row per run and unit.

    Returns
    -------
    dict of str to (ndarray, ndarray)
        Per family: every unit's intervals between consecutive valid calibrations [days] and
        whether the later one conformed (the unit as received), bool.
    """
    import pandas as pd

    f = frame[(frame.command == "calibrate") & (frame.status == "valid")]
    f = f.dropna(subset=["conforms", "time_utc"]).drop_duplicates(["manifest_sha256", "unit"])
    out = {}
    for family, g in f.groupby("name"):
        t, y = [], []
        for _, h in g.groupby("unit"):
            h = h.sort_values("time_utc")
            times = pd.to_datetime(h.time_utc, utc=True)
            for k in range(1, len(h)):
                t.append((times.iloc[k] - times.iloc[k - 1]).total_seconds() / 86400.0)
                y.append(bool(h.conforms.iloc[k]))
        if t:
            out[str(family)] = (np.array(t), np.array(y))
    return out


__all__ = ["Drift", "IntervalResult", "LR_95", "drifts", "exponential_interval", "recalibrations"]
