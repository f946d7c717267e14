"""Control charts of a turntable's tilt across sessions (issue 26 item 3): the individuals
(Shewhart) chart of ISO 7870-2 and the EWMA chart of ISO 7870-6, on one value per session.

- **Individuals chart.** Centre line CL and σ from the first ``baseline`` sessions (phase I):
  CL their mean, σ = MR̄ / d₂ with MR̄ their mean moving range and d₂ = 1.128 (the expected
  range of two normal values in σ); limits CL ± 3σ. A session beyond them is an alarm.
- **EWMA chart.** z_t = λ x_t + (1 − λ) z_{t−1}, z_0 = CL, with the exact limits
  CL ± L σ √(λ/(2 − λ) · (1 − (1 − λ)^{2t})) (λ = 0.2, L = 3 by default, within ISO 7870-6's
  usual range): it sees a slow drift sessions before the individuals chart does.
- **Approaching the spec.** Before units fail, the table's tilt walks toward its levelling
  spec: an alarm when the EWMA's value is beyond ``warn_fraction`` (default ½) of the spec.

The values are each session's tilt estimate (the inverse-variance mean of the session's
units, :meth:`mcal.io.history.History.session_tilts`); σ from the moving range holds the
session-to-session scatter, not only the units' u.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: d₂ for ranges of two: E[|X₁ − X₂|] / σ of normal values (ISO 7870-2, Table 2).
D2 = 1.128
#: The EWMA's weight and limit width.
LAMBDA, L_EWMA = 0.2, 3.0


@dataclass(frozen=True)
class Chart:
    """One angle's charts over a table's sessions.

    Attributes
    ----------
    values : ndarray
        The sessions' values.
    centre : float
        CL.
    sigma : float
        σ = MR̄/d₂ of the baseline.
    ucl : float
        CL + 3σ.
    lcl : float
        CL − 3σ.
    ewma : ndarray
        The EWMA z_t.
    ewma_ucl : ndarray
        Its upper limits.
    ewma_lcl : ndarray
        Its lower limits.
    shewhart_alarm : ndarray
        Bool per session.
    ewma_alarm : ndarray
        Bool per session: the EWMA beyond its limits.
    spec_alarm : ndarray
        The EWMA beyond warn_fraction × spec.
    """

    values: np.ndarray
    centre: float
    sigma: float
    ucl: float
    lcl: float
    ewma: np.ndarray
    ewma_ucl: np.ndarray
    ewma_lcl: np.ndarray
    shewhart_alarm: np.ndarray  # bool per session
    ewma_alarm: np.ndarray
    spec_alarm: np.ndarray  # the EWMA beyond warn_fraction × spec


def moving_range_sigma(x: np.ndarray) -> float:
    """The individuals chart's σ from the mean moving range.

    Parameters
    ----------
    x : ndarray
        The series (at least two values), in its unit.

    Returns
    -------
    float
        σ = MR̄ / d₂, d₂ = 1.128, in x's unit.

    References
    ----------
    ISO 7870-2, Table 2.
    """
    return float(np.mean(np.abs(np.diff(x))) / D2)


def chart(
    x,
    baseline: int | None = None,
    spec: float | None = None,
    warn_fraction: float = 0.5,
    lam: float = LAMBDA,
    L: float = L_EWMA,
) -> Chart:
    """The individuals and EWMA charts of one value per session (module
    docstring).

    Parameters
    ----------
    x : array_like
        The sessions' values in time order (a tilt angle [arcsec], say).
    baseline : int, optional
        The first sessions that set CL and σ (phase I); default all, at least two.
    spec : float, optional
        The levelling spec, in x's unit: the EWMA beyond ``warn_fraction``·spec is an alarm.
    warn_fraction : float
        The fraction of the spec that raises the approaching-the-spec alarm.
    lam : float
        The EWMA's weight λ, in (0, 1].
    L : float
        The EWMA's limit width in σ.

    Returns
    -------
    Chart
        CL, σ, the individuals limits CL ± 3σ, the EWMA and its exact limits, and the alarms
        per session.

    Raises
    ------
    ValueError
        Fewer than two sessions.

    References
    ----------
    ISO 7870-2 (Shewhart charts); ISO 7870-6 (EWMA charts).
    """
    x = np.asarray(x, dtype=float)
    if len(x) < 2:
        raise ValueError("a control chart needs at least two sessions")
    b = x[: max(2, baseline or len(x))]
    centre, sigma = float(np.mean(b)), moving_range_sigma(b)
    ucl, lcl = centre + 3 * sigma, centre - 3 * sigma
    z = np.empty_like(x)
    prev = centre
    for k, v in enumerate(x):
        prev = lam * v + (1 - lam) * prev
        z[k] = prev
    steps = np.arange(1, len(x) + 1)
    half = L * sigma * np.sqrt(lam / (2 - lam) * (1 - (1 - lam) ** (2 * steps)))
    spec_alarm = (
        np.abs(z) > warn_fraction * spec if spec is not None else np.zeros(len(x), dtype=bool)
    )
    return Chart(
        x, centre, sigma, ucl, lcl, z, centre + half, centre - half,
        (x > ucl) | (x < lcl), (z > centre + half) | (z < centre - half), spec_alarm,
    )  # fmt: skip


__all__ = ["Chart", "D2", "LAMBDA", "L_EWMA", "chart", "moving_range_sigma"]
