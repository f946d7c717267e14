"""Number formatting for reports: as many digits as the Monte Carlo error supports.

JCGM 101:2008 §7.9 gives a result's numerical tolerance from its standard error; here a value
with standard error u is shown to the decimal of u's second significant digit (so its last
digit is uncertain by at most a few units). Values without a standard error (exact or
deterministic) are shown with six significant digits.
"""

from __future__ import annotations

import math
from decimal import ROUND_CEILING, ROUND_HALF_UP, Decimal

import numpy as np

from ..analysis.attribution.wording import pct, stated


def _sig(x: float, digits: int) -> str:
    if x == 0:
        return "0"
    e = math.floor(math.log10(abs(x)))
    if -3 <= e < 5:
        decimals = max(0, digits - 1 - e)
        return f"{x:.{decimals}f}"
    return f"{x:.{digits - 1}e}"


def mc(value: float | None, se: float | None) -> str:
    """A Monte Carlo estimate rounded to the digits its standard error supports: to the
    decimal of the standard error's second significant digit.

    Parameters
    ----------
    value : float or None
        The estimate.
    se : float or None
        Its Monte Carlo standard error (None or 0: six significant digits).

    Returns
    -------
    str
        The rounded value; ``'0 (±se)'`` where it rounds to zero; '—' for None or a
        non-finite value.
    """
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "—"
    if not se or not math.isfinite(se) or se <= 0:
        return _sig(value, 6)
    step_exp = math.floor(math.log10(se)) - 1  # the decimal of se's second digit
    q = 10.0**step_exp
    v = round(value / q) * q
    if v == 0:
        return f"0 (±{se:.1e})"
    if 1e-3 <= abs(v) < 1e6:
        return f"{v:.{max(0, -step_exp)}f}"
    e = math.floor(math.log10(abs(v)))
    return f"{v:.{max(0, e - step_exp)}e}"


def _at(x: Decimal, exponent: int, plain: bool) -> str:
    """A decimal quantised to 10^exponent: plain, or scientific with every digit down to
    10^exponent.
    """
    if plain:
        return f"{x:.{max(0, -exponent)}f}"
    lead = exponent if x == 0 else x.adjusted()
    return f"{x:.{max(0, lead - exponent)}e}"


def result(value: float, U: float, digits: int = 2) -> tuple[str, str]:
    """A measured value and its expanded uncertainty as printed on a certificate
    (GUM 7.2.6, ILAC-P14:09/2020 §5.4): U to ``digits`` significant digits, rounded *up*, and the
    value to the same decimal place (half away from zero). Both plain where that place is 10⁻⁷
    or above and the magnitude below 10⁷, else both scientific.

    Parameters
    ----------
    value : float
        The measured value.
    U : float
        Its expanded uncertainty, in the value's unit.
    digits : int
        Significant digits of U.

    Returns
    -------
    value, U : str
        The two as text; where U is not a positive finite number, the value to 8 significant
        digits and U to 3.

    References
    ----------
    JCGM 100:2008 (GUM) 7.2.6; ILAC-P14:09/2020 §5.4.
    """
    if not (math.isfinite(U) and U > 0 and math.isfinite(value)):
        return sig(value, 8), sig(U, 3)
    u = Decimal(repr(float(U)))
    exponent = u.adjusted() - (digits - 1)
    up = (u.scaleb(-exponent)).to_integral_value(ROUND_CEILING)
    if up >= 10**digits:  # 9.96 at two digits rounds up to 10: one decimal place less
        exponent += 1
        up = (u.scaleb(-exponent)).to_integral_value(ROUND_CEILING)
    U_r = up.scaleb(exponent)
    v_r = Decimal(repr(float(value))).quantize(Decimal(1).scaleb(exponent), ROUND_HALF_UP)
    # plain down to a last digit of 10⁻⁷ (one style for every value of a given U: a column
    # of misalignments reads alike), scientific beyond it or above 10⁶
    lead = max(U_r.adjusted(), v_r.adjusted() if v_r != 0 else U_r.adjusted())
    plain = exponent >= -7 and lead <= 6
    return _at(v_r, exponent, plain), _at(U_r, exponent, plain)


def interval(centre: float, lo: float, hi: float, digits: int = 2) -> str:
    """A value with its interval, "c [lo, hi]", every number to the decimal place
    of the interval's half-width at ``digits`` significant digits (as :func:`result`).

    Parameters
    ----------
    centre, lo, hi : float
        The value and the interval's ends, in one unit.
    digits : int
        Significant digits of the half-width.

    Returns
    -------
    str
    """
    half = 0.5 * (hi - lo)
    c, _ = result(centre, half, digits)
    a, _ = result(lo, half, digits)
    b, _ = result(hi, half, digits)
    return f"{c} [{a}, {b}]"


def sig(value: float | None, digits: int = 4) -> str:
    """A number to a few significant digits, trailing zeros dropped (for inputs and
    exact values).

    Parameters
    ----------
    value : float or None
        The number.
    digits : int
        Significant digits.

    Returns
    -------
    str
        ``'%.{digits}g'``; '—' for None, '∞' or '−∞' for infinities.
    """
    if value is None:
        return "—"
    value = float(value)
    if not math.isfinite(value):
        return "∞" if value > 0 else "−∞"
    return f"{value:.{digits}g}"


def percent(p: float | None, se: float | None = None) -> str:
    """A probability as a percentage.

    Parameters
    ----------
    p : float or None
        The probability.
    se : float, optional
        Its standard error: the digits it supports (:func:`mc`); without it, two decimals.

    Returns
    -------
    str
        '12.3 %'; '—' for None.
    """
    if p is None:
        return "—"
    if se:
        return mc(100 * p, 100 * se) + " %"
    return f"{100 * p:.2f} %"


def limits(lower: float | None, upper: float | None, U: float) -> str:
    """A tolerance's limits to the decimal place of U (:func:`result`).

    Parameters
    ----------
    lower, upper : float or None
        The limits, in the coefficient's unit (None: none on that side).
    U : float
        The expanded uncertainty that sets the decimal place.

    Returns
    -------
    str
        "a to b", "≤ b", "≥ a", or "—" where there are none.
    """
    lo = None if lower is None else result(lower, U)[0]
    hi = None if upper is None else result(upper, U)[0]
    if lo is not None and hi is not None:
        return f"{lo} to {hi}"
    return f"≤ {hi}" if hi is not None else f"≥ {lo}" if lo is not None else "—"


def bounded_percent(p: float | None) -> str:
    """A computed (not sampled) probability as a percentage to 0.01 %
    (:func:`mcal.analysis.attribution.wording.pct` at two decimals),
    never printed as a certainty it is not: above 99.99 % it reads "> 99.99 %", below 0.01 %
    "< 0.01 %", an exact 0 or 1 included, as a model's tail beyond a few hundred u underflows to
    0 in floating point without being impossible (and "> 99.99 %" is true of a certainty too).

    Parameters
    ----------
    p : float or None
        The probability.

    Returns
    -------
    str
        '12.34 %', '> 99.99 %', '< 0.01 %', or '—' for None.
    """
    return pct(p, 2)


def bounded_relation(p: float | None) -> str:
    """:func:`bounded_percent` with its relation, for a sentence.

    Parameters
    ----------
    p : float or None
        The probability.

    Returns
    -------
    str
        "= 12.34 %", "> 99.99 %", "< 0.01 %".
    """
    return stated(p, 2)


def quantile_se(std: float, n: int, p: float = 0.025) -> float:
    """Approximate standard error of a p-quantile of a normal error.

    Parameters
    ----------
    std : float
        The error's standard deviation.
    n : int
        The samples.
    p : float
        The quantile's probability.

    Returns
    -------
    float
        √(p(1−p)/n) / φ(z_p) · std, in std's unit (0 for n ≤ 0 or std ≤ 0).

    References
    ----------
    JCGM 101:2008 §7.9 (the endpoints' standard errors).
    """
    from scipy.stats import norm

    if n <= 0 or std <= 0:
        return 0.0
    return float(np.sqrt(p * (1 - p) / n) / norm.pdf(norm.ppf(p)) * std)


def rate(r) -> str:
    """A Monte Carlo rate as a percentage with its supported digits; a count of 0 or
    n as the rule-of-three 95 % bound, never as a certainty.

    Parameters
    ----------
    r : Rate or None
        :class:`~mcal.analysis.campaign_results.Rate` (rate, se, count, n).

    Returns
    -------
    str
        '1.23 %', '0 (< 0.03 %)', '100 % (> 99.97 %)', or 'n/a'.
    """
    if r is None:
        return "n/a"
    n, k = r.n, r.count
    if n == 0:
        return "n/a"
    if k == 0:
        return f"0 (< {_sig(300.0 / n, 2)} %)"
    if k == n:
        return f"100 % (> {_sig(100.0 - 300.0 / n, 6)} %)"
    return percent(r.rate, r.se)


def noise_floor(value: float | None, se: float | None) -> str:
    """A Monte Carlo estimate with its supported digits, or a bound where it
    is within two standard errors of zero (noise, not a result).

    Parameters
    ----------
    value : float or None
        The estimate.
    se : float or None
        Its Monte Carlo standard error.

    Returns
    -------
    str
        :func:`mc`'s text, '|·| < 2se', or '—' for None.
    """
    if value is None:
        return "—"
    if se and se > 0 and abs(value) < 2 * se:
        return f"|·| < {_sig(2 * se, 2)}"
    return mc(value, se)
