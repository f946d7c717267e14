"""Conformity assessment with measurement uncertainty (JCGM 106:2012, ILAC-G8:09/2019).

Generic and usable on any prior and measurement model; the campaign and the acceptance
reports use it with the measurement uncertainty mcal computes for each coefficient.

Notation (JCGM 106 §3, §7, §9): the measurand Y has a tolerance interval [T_L, T_U]; a
measurement gives y with standard uncertainty u; the acceptance interval is [A_L, A_U], with
the guard band w = T_U − A_U = A_L − T_L (a guarded rule: w = r·U, U = k·u, ILAC-G8 §4.2).

- Specific conformance probability (JCGM 106 §7.2, eq. 14, Gaussian PDF of Y given y):
  ``p_c = Φ((T_U − y)/u) − Φ((T_L − y)/u)``; the specific consumer's risk is ``1 − p_c``
  (§9.3.2) when the item is accepted.
- Global risks (§9.5, eqs. 19-20) for true values distributed as the prior g₀ and a Gaussian
  measurement N(η, u²) — joint probabilities:
  ``R_C = P(non-conforming and accepted) = ∫_{η∉T} g₀(η) [Φ((A_U−η)/u) − Φ((A_L−η)/u)] dη``,
  ``R_P = P(conforming and rejected) = ∫_{η∈T} g₀(η) [1 − Φ((A_U−η)/u) + Φ((A_L−η)/u)] dη``.
  The conditional rates P(non-conforming | accepted) = R_C / P(accepted) and
  P(rejected | conforming) = R_P / P(conforming) are different numbers with their own names.
- ILAC-G8 §4.2 decision rules: *simple* (w = 0, §4.2.1), *guarded* binary (§4.2.2, A = T ∓ w),
  *non-binary* (§4.2.3): pass (y within A), conditional pass (within T, in the guard band),
  conditional fail (outside T by at most w), fail (outside T by more than w).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.special import ndtr

RULES = ("simple", "guarded", "non-binary")
STATEMENTS = ("pass", "conditional pass", "conditional fail", "fail")


# --- specific (one measured value) ------------------------------------------------------------


@dataclass(frozen=True)
class ConformanceProbability:
    """p_c = P(T_L ≤ Y ≤ T_U | y) and the specific consumer's risk 1 − p_c (JCGM 106 §7, §9.3).

    Attributes
    ----------
    p_c : ndarray or float
        P(T_L ≤ Y ≤ T_U | y): conditional on the measured value.
    consumer_risk : ndarray or float
        The specific consumer's risk 1 − p_c of accepting this item.
    """

    p_c: np.ndarray | float
    consumer_risk: np.ndarray | float


def conformance_probability(y, u, lower, upper) -> ConformanceProbability:
    """Specific conformance probability for a Gaussian measurement (JCGM 106 §7.2, eq. 14).

    Parameters
    ----------
    y : array_like
        Measured values.
    u : array_like
        Their standard uncertainties (> 0; 0 gives 1 or 0 by whether y is within the limits).
    lower, upper : array_like
        Tolerance limits T_L, T_U (±inf for a one-sided tolerance).
    """
    y, u = np.asarray(y, dtype=float), np.asarray(u, dtype=float)
    lower, upper = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        pc = ndtr((upper - y) / u) - ndtr((lower - y) / u)
    exact = ((y >= lower) & (y <= upper)).astype(float)
    pc = np.where(u > 0, pc, exact)
    pc = np.clip(pc, 0.0, 1.0)
    if pc.ndim == 0:
        pc = float(pc)
    return ConformanceProbability(p_c=pc, consumer_risk=1.0 - pc)


# --- global (a population) ---------------------------------------------------------------------


@dataclass(frozen=True)
class GlobalRisks:
    """Global risks of a decision rule (JCGM 106 §9.5), all probabilities over the population.

    Attributes
    ----------
    consumer : float
        R_C = P(non-conforming and accepted) (joint).
    producer : float
        R_P = P(conforming and rejected) (joint).
    consumer_conditional : float or None
        P(non-conforming | accepted) = R_C / p_accept.
    producer_conditional : float or None
        P(rejected | conforming) = R_P / p_conforming.
    p_conforming, p_accept : float
    """

    consumer: float
    producer: float
    consumer_conditional: float | None
    producer_conditional: float | None
    p_conforming: float
    p_accept: float


def _accept_prob(eta, u, al, au):
    if u == 0:
        return ((eta >= al) & (eta <= au)).astype(float)
    return ndtr((au - eta) / u) - ndtr((al - eta) / u)


def _support(prior) -> tuple[float, float]:
    lo, hi = prior.support()
    return float(lo), float(hi)


def _integrate(f, a, b, points) -> float:
    """∫_a^b f over (possibly infinite) limits, split at the given points inside (a, b)."""
    if not a < b:
        return 0.0
    cuts = sorted(p for p in points if a < p < b and np.isfinite(p))
    edges = [a, *cuts, b]
    total = 0.0
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        from scipy import integrate  # lazy: only risk computations need it (start-up)

        total += integrate.quad(f, lo, hi, limit=200, epsabs=1e-13, epsrel=1e-10)[0]
    return total


def global_risks(prior, u: float, lower: float, upper: float, accept_lower=None, accept_upper=None):
    """Global consumer's and producer's risks (JCGM 106 §9.5.2, eqs. 19-20).

    Parameters
    ----------
    prior : frozen scipy.stats distribution or float
        The distribution g₀ of the true values (a float: every item has that value).
    u : float
        Standard uncertainty of the (Gaussian, unbiased) measurement.
    lower, upper : float
        Tolerance limits T_L, T_U (±inf for one-sided).
    accept_lower, accept_upper : float, optional
        Acceptance limits A_L, A_U; default the tolerance limits (simple acceptance).

    Returns
    -------
    GlobalRisks
    """
    al = lower if accept_lower is None else accept_lower
    au = upper if accept_upper is None else accept_upper
    if isinstance(prior, int | float):
        eta = float(prior)
        good = lower <= eta <= upper
        pa = float(_accept_prob(np.array(eta), u, al, au))
        rc, rp = (0.0, 1.0 - pa) if good else (pa, 0.0)
        pg = 1.0 if good else 0.0
    else:
        lo, hi = _support(prior)
        pts = [lower, upper, al, au, float(prior.mean())]
        sd = float(prior.std())
        pts += [float(prior.mean()) + k * sd for k in (-8, -4, 4, 8)] if sd > 0 else []

        def accepted(x):
            return prior.pdf(x) * _accept_prob(x, u, al, au)

        def rejected(x):
            return prior.pdf(x) * (1.0 - _accept_prob(x, u, al, au))

        rc = _integrate(accepted, lo, min(lower, hi), pts) + _integrate(
            accepted, max(upper, lo), hi, pts
        )
        rp = _integrate(rejected, max(lower, lo), min(upper, hi), pts)
        pg = float(prior.cdf(upper) - prior.cdf(lower))
        pa = _integrate(accepted, lo, hi, pts)
    rc, rp = max(rc, 0.0), max(rp, 0.0)
    return GlobalRisks(
        consumer=rc,
        producer=rp,
        consumer_conditional=rc / pa if pa > 0 else None,
        producer_conditional=rp / pg if pg > 0 else None,
        p_conforming=pg,
        p_accept=pa,
    )


# --- acceptance limits ---------------------------------------------------------------------


@dataclass(frozen=True)
class AcceptanceLimits:
    """Acceptance limits [12] inside (guarded) or outside (relaxed) the tolerance limits.

    Attributes
    ----------
    lower : float
        The lower acceptance limit A_L (−inf for none).
    upper : float
        The upper acceptance limit A_U (+inf for none).
    w : float
        The guard band (negative: acceptance beyond the tolerance).
    """

    lower: float
    upper: float
    w: float  # guard band (negative: acceptance beyond the tolerance)


def acceptance_limits(
    lower: float,
    upper: float,
    *,
    w: float | None = None,
    r: float | None = None,
    U: float | None = None,
    prior=None,
    u: float | None = None,
    consumer_risk: float | None = None,
    producer_risk: float | None = None,
) -> AcceptanceLimits:
    """Acceptance limits A = T ∓ w (ILAC-G8 §4.2.2), the guard band given one way.

    - ``w`` directly;
    - ``r`` and ``U``: w = r·U (U = k·u, the expanded uncertainty);
    - ``consumer_risk`` (or ``producer_risk``) with ``prior`` and ``u``: the w for which the
      global risk of :func:`global_risks` equals the target (JCGM 106 §9.5.3); w = 0 when
      simple acceptance already meets a consumer's-risk target. A producer's-risk target may
      need a negative w (acceptance beyond the tolerance).

    None of them gives simple acceptance (w = 0).

    Parameters
    ----------
    lower, upper : float
        Tolerance limits T_L, T_U in the coefficient's unit (±inf for one-sided).
    w : float, optional
        The guard band, in the coefficient's unit.
    r : float, optional
        The guard band as a multiple of U (with ``U``).
    U : float, optional
        The expanded uncertainty, in the coefficient's unit.
    prior : frozen scipy.stats distribution or float, optional
        The true values' distribution (:func:`prior_of`), for a risk target.
    u : float, optional
        The standard uncertainty, for a risk target.
    consumer_risk, producer_risk : float, optional
        The global risk target, a probability in (0, 1); one of the two.

    Returns
    -------
    AcceptanceLimits
        The acceptance limits and w (an infinite tolerance limit stays infinite).

    Raises
    ------
    ValueError
        If no acceptance interval is left (w ≥ half the tolerance), ``r`` comes without
        ``U``, a risk target without ``prior`` and ``u``, or the target is out of reach.

    References
    ----------
    ILAC-G8:09/2019 §4.2.2; JCGM 106:2012 §8, §9.5.3.
    """
    if w is None and r is not None:
        if U is None:
            raise ValueError("a guard band r·U needs the expanded uncertainty U")
        w = r * U
    if w is None and (consumer_risk is not None or producer_risk is not None):
        w = _solve_guard(prior, u, lower, upper, consumer_risk, producer_risk)
    w = 0.0 if w is None else float(w)
    if np.isfinite(upper - lower) and w >= 0.5 * (upper - lower):
        raise ValueError(
            f"a guard band of {w:g} leaves no acceptance interval in a tolerance of width "
            f"{upper - lower:g}"
        )
    return AcceptanceLimits(
        lower + w if np.isfinite(lower) else lower, upper - w if np.isfinite(upper) else upper, w
    )


def _solve_guard(prior, u, lower, upper, consumer_risk, producer_risk) -> float:
    if prior is None or u is None:
        raise ValueError("a risk-based guard band needs the prior and u")
    half = 0.5 * (upper - lower) if np.isfinite(upper - lower) else 50.0 * u

    def risk(w):
        a = acceptance_limits(lower, upper, w=w) if w < half else None
        if a is None:
            return 0.0 if consumer_risk is not None else 1.0
        g = global_risks(prior, u, lower, upper, a.lower, a.upper)
        return g.consumer if consumer_risk is not None else g.producer

    hi = half * (1 - 1e-9)
    if consumer_risk is not None:
        target = consumer_risk
        if risk(0.0) <= target:
            return 0.0
        from scipy import optimize

        return float(optimize.brentq(lambda w: risk(w) - target, 0.0, hi, xtol=1e-12 * half))
    target = producer_risk
    lo = -10.0 * u if u > 0 else -half
    if risk(lo) > target:
        raise ValueError(
            f"no guard band reaches a producer's risk of {target:g}: even acceptance limits "
            f"{-lo:g} beyond the tolerance reject more"
        )
    if risk(hi) <= target:
        return hi
    from scipy import optimize

    return float(optimize.brentq(lambda w: risk(w) - target, lo, hi, xtol=1e-12 * half))


# --- the decision rule -----------------------------------------------------------------------


@dataclass(frozen=True)
class DecisionRule:
    """An ILAC-G8 decision rule for each coefficient.

    Attributes
    ----------
    rule : {'simple', 'guarded', 'non-binary'}
    k : float
        Coverage factor, U = k·u.
    r : float or None
        Guard band as a multiple of U (w = r·U).
    w : tuple of 12 (float or None) or None
        Guard bands given directly (per coefficient).
    consumer_risk : float or None
        Guard bands solved per coefficient for this global consumer's risk.
    """

    rule: str = "simple"
    k: float = 2.0
    r: float | None = None
    w: tuple | None = None
    consumer_risk: float | None = None
    names: tuple = field(default=(), repr=False)

    @property
    def guarded(self) -> bool:
        """Whether the rule uses a guard band."""
        return self.rule != "simple"

    def guard_band(self, i: int, u: float, lower: float, upper: float, prior=None) -> float:
        """W of coefficient i (0 for the simple rule)."""
        if not self.guarded or not (np.isfinite(lower) or np.isfinite(upper)):
            return 0.0
        if self.w is not None and self.w[i] is not None:
            return float(self.w[i])
        if self.consumer_risk is not None:
            return acceptance_limits(
                lower, upper, prior=prior, u=u, consumer_risk=self.consumer_risk
            ).w
        return float((self.r if self.r is not None else 1.0) * self.k * u)

    def statement(self, y, lower, upper, w):
        """The decision on measured values: 'accept'/'reject' (simple, guarded) or one of
        :data:`STATEMENTS` (non-binary). Arrays broadcast.
        """
        y = np.asarray(y, dtype=float)
        inside_a = (y >= lower + w) & (y <= upper - w)
        if self.rule != "non-binary":
            return np.where(inside_a, "accept", "reject")
        inside_t = (y >= lower) & (y <= upper)
        inside_outer = (y >= lower - w) & (y <= upper + w)
        return np.where(
            inside_a,
            "pass",
            np.where(
                inside_t, "conditional pass", np.where(inside_outer, "conditional fail", "fail")
            ),
        )

    def accepted(self, statement) -> np.ndarray:
        """True where the statement is an unconditional acceptance ('accept' or 'pass')."""
        s = np.asarray(statement)
        return (s == "accept") | (s == "pass")

    def describe(self, coverage: str | None = None) -> str:
        """The rule in words a reviewer can sign. ``coverage``: how U is formed where it is
        not the configured k·u — ``mcal calibrate``'s "k·u, k = t_ν(p) = 2.12 …"
        (:func:`t_coverage_words`); default "k·u" with the configured k.
        """
        U = f"{self.k:g}·u" if coverage is None else coverage
        if self.rule == "simple":
            return (
                "Simple acceptance (ILAC-G8:09/2019 §4.2.1): a coefficient is accepted when its "
                "measured value lies within its tolerance (guard band w = 0); the expanded "
                f"uncertainty U = {U} is stated but not used in the decision."
            )
        if self.consumer_risk is not None:
            how = (
                f"the guard band w of each coefficient is the one that keeps the global "
                f"consumer's risk (JCGM 106 §9.5, joint) at {self.consumer_risk:g}"
            )
        elif self.w is not None:
            how = "the guard band w of each coefficient is given in the configuration"
        else:
            how = f"w = {self.r if self.r is not None else 1.0:g}·U with U = {U}"
        if self.rule == "guarded":
            return (
                "Guarded acceptance, binary (ILAC-G8:09/2019 §4.2.2): a coefficient is accepted "
                "when its measured value lies within the acceptance limits A = T ∓ w, rejected "
                f"otherwise; {how}."
            )
        return (
            "Non-binary statements (ILAC-G8:09/2019 §4.2.3) with guard band w: pass (within "
            "the acceptance limits T ∓ w), conditional pass (within the tolerance, in the guard "
            "band), conditional fail (outside the tolerance by at most w), fail (outside by more "
            f"than w); {how}. Only a pass is an unconditional acceptance."
        )


def t_coverage_words(k, nu, p: float) -> str:
    """How U = k·u is formed with a t coverage factor per coefficient,
    in words for the reports.

    Parameters
    ----------
    k : array_like
        The coverage factors in use (non-finite: no coefficient).
    nu : array_like
        Their effective degrees of freedom (Welch-Satterthwaite; inf for a normal).
    p : float
        The coverage probability, in (0, 1).

    Returns
    -------
    str
        "k·u, k = t_ν(95.45 %) = 2.12 (ν_eff = 22)" when the factors agree to two decimals,
        else the range of k.

    References
    ----------
    JCGM 100:2008 (GUM) G.3-G.4.
    """
    k = np.asarray(k, dtype=float)
    nu = np.asarray(nu, dtype=float)
    live = np.isfinite(k)
    pct = f"{100 * p:.2f} %"
    if not live.any():
        return f"k·u, k = t_ν({pct})"
    lo, hi = float(k[live].min()), float(k[live].max())
    if round(lo, 2) == round(hi, 2):
        at = nu[live][np.argmin(k[live])]
        dof = "∞" if not np.isfinite(at) else f"{at:.0f}"
        return f"k·u, k = t_ν({pct}) = {lo:.2f} (ν_eff = {dof})"
    return f"k·u, k = t_ν({pct}) from each coefficient's ν_eff, {lo:.2f} to {hi:.2f}"


def prior_of(nominal: float, spread) -> object:
    """The true-value distribution of a coefficient, for the global risks.

    Parameters
    ----------
    nominal : float
        The coefficient's nominal value, in its unit.
    spread : Distribution or None
        The engine's spread distribution of the lot about the nominal (``unit.spread``); None:
        no spread.

    Returns
    -------
    frozen scipy.stats distribution or float
        The distribution's own ``true_value(nominal)``, or the nominal as a float (every item
        has that value) without a spread.
    """
    return float(nominal) if spread is None else spread.true_value(nominal)


def mc_rate(k: int, n: int) -> dict:
    """A Monte Carlo rate with its binomial standard error.

    Parameters
    ----------
    k : int
        The count of events (failures, say).
    n : int
        The number of trials.

    Returns
    -------
    dict
        ``rate`` k/n (NaN for n = 0), ``se`` sqrt(p(1 − p)/n), ``count``, ``n``, and at k = 0
        or k = n ``rule_of_three_95`` = 3/n, the 95 % bound the zero standard error does not
        give.
    """
    p = k / n if n else float("nan")
    out = {"rate": p, "se": math.sqrt(p * (1 - p) / n) if n else None, "count": int(k), "n": int(n)}
    if n and k in (0, n):
        out["rule_of_three_95"] = 3.0 / n
    return out


__all__ = [
    "RULES",
    "STATEMENTS",
    "AcceptanceLimits",
    "ConformanceProbability",
    "DecisionRule",
    "GlobalRisks",
    "acceptance_limits",
    "conformance_probability",
    "global_risks",
    "mc_rate",
    "prior_of",
    "t_coverage_words",
]
