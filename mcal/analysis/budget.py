"""The uncertainty budget of a campaign and its GUM validation (JCGM 100 §5, JCGM 101 §8).

Budget (per coefficient, per source):

- ``u_mc`` — the standard deviation of the estimation error in a Monte Carlo run with only
  that source acting, ``mean_mc`` its mean (a systematic effect); every source draws from its
  own random stream, so the one-source runs and the all-sources run share their random
  numbers (common random numbers) and the sum check compares like with like;
- ``sensitivity`` and ``u_first`` — the first-order GUM term: the exact derivative of the
  noise-free estimator (the physics of :mod:`mcal.engine.simulate`, by central differences of
  step u/10 — exact for the quadratic part) at the inputs' expectations, times the inputs'
  standard uncertainties; for a source with several inputs (per-position errors) the
  sensitivity is the root sum of squares of its derivatives. The output noise terms are linear
  and exact: σ²(AᵀA)⁻¹, (q/√12)²(AᵀA)⁻¹, σ_d²(HD)(HD)ᵀ through the form's Jacobian;
- ``u_second`` — the second-order term (GUM §5.1.2 note, for normal inputs):
  ``½ Σ_kl (∂²y/∂x_k∂x_l)² u_k² u_l²`` over the source's inputs; it carries the body
  convention's scale-factor error −k1(β² + γ²)/2, whose first order vanishes;
- ``u_combined`` — the all-sources Monte Carlo u, the root sum of squares of the one-source
  u's, their relative difference (the sources' interaction: quantisation is deterministic
  alone and random with noise, for one), and the GUM first- and second-order u's.

GUM validation (JCGM 101 §8): the GUM uncertainty framework's estimate (the model at the input
estimates: the noise-free error at the expectations) and first-order u, the 95 % interval
y ± 1.96 u beside the Monte Carlo one; d_low = |y − U − y_low|, d_high = |y + U − y_high|
against δ = ½·10^l, where the Monte Carlo u rounded to ``n_dig`` significant digits is
c·10^l; validated when both are ≤ δ and the Monte Carlo endpoints are good to δ/5 (or the run
is adaptive). The higher-order u (GUM 5.1.2, for normal inputs) is a second, labelled result
with its own check.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ..engine.simulate import (
    BLOCK,
    Noise,
    SimulationModel,
    TableErrors,
    Tilt,
    _chunk,
    _Draws,
    simulate,
)
from ..model import sources as model_sources
from ..physics.coefficients import COEFFICIENTS, convert
from .calibration import blocks_to_cov, output_to_form_jacobian
from .campaign_results import BudgetTerm, CombinedU, GumValidation, HigherOrderGum

#: Engine streams of the budget's runs (+ sweep index).
BUDGET_STREAM = 3 << 24


def moments(d) -> tuple[float, float]:
    """Expectation and standard deviation of an engine distribution.

    Parameters
    ----------
    d : Distribution or None
        An engine distribution (:mod:`mcal.engine.distributions`); None: the input is absent.

    Returns
    -------
    mean, sd : float
        In the distribution's own unit (0, 0 for None).
    """
    return (0.0, 0.0) if d is None else d.moments()


def present_sources(model: SimulationModel) -> list[str]:
    """The budget sources a model holds, in the registry's order
    (:mod:`mcal.model.sources`).

    Parameters
    ----------
    model : SimulationModel
        The engine model of a run.

    Returns
    -------
    list of str
        The names of the configured sources (those whose distributions are not all zero).
    """
    return [s.name for s in model_sources.present(model)]


# --- the noise-free estimator as a function of the inputs ------------------------------------


class Inputs:
    """The scalar inputs of the noise-free estimator, grouped by source, with their
    expectations and standard uncertainties: the GUM's input quantities of the budget.

    Parameters
    ----------
    model : SimulationModel
        The engine model of a run; the tilt angles (or the one angle of an equal tilt), the
        lot's spread and each configured table source's inputs (:mod:`mcal.model.sources`)
        become inputs.

    Attributes
    ----------
    groups : dict of str to slice
        Each source's inputs in ``mean`` and ``sd``.
    mean, sd : ndarray[n_inputs]
        Expectation and standard uncertainty of each input, in its unit (tilt angles in the
        tilt section's unit).
    """

    def __init__(self, model: SimulationModel):
        self.model = model
        P = model.scheme.n_positions
        t, tb = model.tilt, model.table
        self.groups: dict[str, slice] = {}
        mean: list[float] = []
        sd: list[float] = []

        def add(source, pairs):
            k = len(mean)
            for m, s in pairs:
                mean.append(m)
                sd.append(s)
            self.groups[source] = slice(k, len(mean))

        if t.equal:
            add("alpha", [moments(t.alpha)])
        else:
            for name, d in (("alpha", t.alpha), ("beta", t.beta), ("gamma", t.gamma)):
                add(name, [moments(d)])
        add("spread", [moments(s) for s in model.spread])
        for s in model_sources.SOURCES.values():
            if s.kind == "table":
                assert s.gum_inputs is not None  # a force source declares them
                add(s.name, s.gum_inputs(tb, P))
        self.mean = np.array(mean)
        self.sd = np.array(sd)

    def error(self, X: np.ndarray) -> np.ndarray:
        """Noise-free estimation error [12, n] (model form) at input columns X[n_inputs, n]."""
        m = self.model
        P = m.scheme.n_positions
        n = X.shape[1]
        g = self.groups
        if m.tilt.equal:
            a = X[g["alpha"]][0]
            angles = [a, a, a]
        else:
            angles = [X[g[k]][0] for k in ("alpha", "beta", "gamma")]
        d = _Draws(angles=angles, spread=list(X[g["spread"]]))
        for s in model_sources.SOURCES.values():
            if s.kind == "table":
                assert s.gum_draws is not None
                d.table[s.name] = s.gum_draws(X[g[s.name]], P, n)
        var: Any = _Var()
        free = Tilt(m.tilt.convention, var, var, var, equal=False)
        spread = tuple(_Var() for _ in range(12))
        model = replace(
            m,
            tilt=free,
            spread=spread,
            noise=Noise(),
            path="fast",
            table=TableErrors(),
            crn=None,
        )
        _, true, est = _chunk(model, d, n, None)
        return est - true


class _Var:
    """A placeholder distribution: the value comes from the draws (never fixed)."""

    is_fixed = False


def derivatives(inp: Inputs, source: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The error's value, gradient and Hessian in one source's inputs, by
    central differences of step u/10 (zero where u = 0), at the expectations.

    Parameters
    ----------
    inp : Inputs
        The estimator's inputs.
    source : str
        A key of ``inp.groups``.

    Returns
    -------
    y0 : ndarray[12]
        The noise-free estimation error at the expectations, in the engine model's form.
    gradient : ndarray[12, k]
        The sensitivity coefficients c_i of the source's k inputs.
    hessian : ndarray[12, k, k]
        The second derivatives, for the higher-order terms (GUM 5.1.2).

    References
    ----------
    JCGM 100:2008 (GUM) 5.1.3, 5.1.2 note.
    """
    sl = inp.groups[source]
    idx = np.arange(inp.mean.size)[sl]
    k = len(idx)
    h = inp.sd[idx] / 10.0
    live = h > 0
    x0 = inp.mean
    cols = [x0]
    for a in range(k):
        for sgn in (1, -1):
            x = x0.copy()
            x[idx[a]] += sgn * h[a]
            cols.append(x)
    pairs = [(a, b) for a in range(k) for b in range(a + 1, k) if live[a] and live[b]]
    for a, b in pairs:
        for sa, sb in ((1, 1), (1, -1), (-1, 1), (-1, -1)):
            x = x0.copy()
            x[idx[a]] += sa * h[a]
            x[idx[b]] += sb * h[b]
            cols.append(x)
    E = inp.error(np.stack(cols, axis=1))  # [12, 1 + 2k + 4 pairs]
    y0 = E[:, 0]
    grad = np.zeros((12, k))
    hess = np.zeros((12, k, k))
    for a in range(k):
        if not live[a]:
            continue
        ep, em = E[:, 1 + 2 * a], E[:, 2 + 2 * a]
        grad[:, a] = (ep - em) / (2 * h[a])
        hess[:, a, a] = (ep - 2 * y0 + em) / h[a] ** 2
    base = 1 + 2 * k
    for j, (a, b) in enumerate(pairs):
        pp, pm, mp, mm = (E[:, base + 4 * j + r] for r in range(4))
        hess[:, a, b] = hess[:, b, a] = (pp - pm - mp + mm) / (4 * h[a] * h[b])
    return y0, grad, hess


def _noise_cov(model: SimulationModel, source: str) -> np.ndarray:
    """The output-form estimate covariance [12, 12] of a (linear) noise source."""
    n = model.noise
    if source == "white":
        V = model.scheme.estimate_covariance(n.white)
    elif source == "quantization":
        V = model.scheme.estimate_covariance(n.quantization / math.sqrt(12.0))
    else:
        V = model.scheme.estimate_covariance(0.0, n.bias_drift)
    return blocks_to_cov(np.broadcast_to(V, (1, 3, 4, 4)))[0]


@dataclass(frozen=True)
class GumInputs:
    """The GUM framework's result of one run, per coefficient [12] (what
    :func:`gum_validation` checks against the Monte Carlo).

    Attributes
    ----------
    estimate : ndarray
        The model at the input estimates (the noise-free error at the expectations).
    mean_shift : ndarray
        ½ Σ ∂²y/∂x² u²: the second-order mean shift (the Monte Carlo's to show).
    u_first : ndarray
        First-order law of propagation.
    u_second : ndarray
        With the second-order terms (GUM 5.1.2).
    """

    #: The model at the input estimates (the noise-free error at the expectations).
    estimate: np.ndarray = field(repr=False)
    #: ½ Σ ∂²y/∂x² u²: the second-order mean shift (the Monte Carlo's to show).
    mean_shift: np.ndarray = field(repr=False)
    u_first: np.ndarray = field(repr=False)  # first-order law of propagation
    u_second: np.ndarray = field(repr=False)  # with the second-order terms (GUM 5.1.2)


@dataclass(frozen=True)
class CoefficientBudget:
    """One coefficient's budget: each source's term and the combined u's.

    Attributes
    ----------
    budget : dict[str, BudgetTerm]
        Per source, its term.
    u_combined : CombinedU
        The combined u's and their checks.
    """

    budget: dict[str, BudgetTerm]
    u_combined: CombinedU


@dataclass(frozen=True)
class RunBudget:
    """The budget of one run (:func:`budget`): the sources, each coefficient's terms, the
    samples of each one-source run, and the GUM framework's result for the validation.

    Attributes
    ----------
    samples : int
        Calibrations of each one-source run.
    sources : list[dict[str, str]]
        {"name", "label"} in the registry's order.
    coefficients : dict[str, CoefficientBudget]
        Per coefficient.
    gum : GumInputs
        The GUM framework's result.
    """

    samples: int
    sources: list[dict[str, str]]  # {"name", "label"} in the registry's order
    coefficients: dict[str, CoefficientBudget]
    gum: GumInputs


def _gum_terms(model: SimulationModel, sources: list[str]) -> tuple:
    """The GUM framework's terms of each source (law of propagation): per source the
    first- and second-order u and the sensitivity [12] each, their sums of squares, the
    second-order mean shift and the model at the input estimates (y0).
    """
    inp = Inputs(model)
    nominal_out = convert(model.nominal, model.form, "output")
    J = output_to_form_jacobian(nominal_out[None], model.form)[0]
    y0 = None
    first2 = np.zeros(12)
    second2 = np.zeros(12)
    shift = np.zeros(12)
    per: dict[str, dict] = {}
    for s in sources:
        if s in ("white", "quantization", "bias_drift"):
            cov = J @ _noise_cov(model, s) @ J.T
            u1 = np.sqrt(np.diag(cov))
            scale = {
                "white": model.noise.white,
                "quantization": model.noise.quantization / math.sqrt(12.0),
                "bias_drift": model.noise.bias_drift,
            }[s]
            sens = u1 / scale
            u2 = np.zeros(12)
        elif model_sources.SOURCES[s].kind == "term":
            # an IEEE 1293 term is a fixed property of the unit, not an uncertain input: it
            # has no GUM u; what it costs is the bias of leaving it out (its run's mean_mc,
            # in every error the GUM model gives as well)
            u1 = u2 = sens = np.zeros(12)
        else:
            y, g, H = derivatives(inp, s)
            y0 = y if y0 is None else y0
            u = inp.sd[inp.groups[s]]
            u1 = np.sqrt(np.sum((g * u) ** 2, axis=1))
            sens = g[:, 0] if g.shape[1] == 1 else np.sqrt(np.sum(g**2, axis=1))
            w = u[:, None] * u[None, :]
            # ½ Σ_k H_kk² u_k⁴ + Σ_{k<l} H_kl² u_k² u_l² = ½ Σ_kl H_kl² u_k² u_l²
            u2 = np.sqrt(0.5 * np.sum((H * w) ** 2, axis=(1, 2)))
            shift += 0.5 * np.einsum("ckk,k->c", H, u**2)
        first2 += u1**2
        second2 += u2**2
        per[s] = {"u_first": u1, "u_second": u2, "sensitivity": sens}
    if y0 is None:
        y0 = inp.error(inp.mean[:, None])[:, 0]
    return per, first2, second2, shift, y0


def budget(
    model: SimulationModel,
    n: int,
    seed: int,
    index: int = 0,
    workers: int = 1,
    executor=None,
    kernel: str | None = None,
    chunk: int = BLOCK,
) -> RunBudget:
    """The budget of one run (see the module docstring).

    Parameters
    ----------
    model : SimulationModel
    n : int
        Calibrations of each one-source run.
    seed : int
    index : int
        The run's index (its sweep value): the budget's streams are BUDGET_STREAM + index.
    workers, executor, kernel
        As :func:`~mcal.engine.simulate.simulate`; the numbers do not depend on them.
    chunk : int
        Samples per chunk (``monte_carlo.chunk``); the numbers do not depend on it.

    Returns
    -------
    RunBudget
        The sources, each coefficient's :class:`BudgetTerm` per source and
        :class:`CombinedU`, and the GUM framework's result (:class:`GumInputs`).
    """
    sources = present_sources(model)
    stream = BUDGET_STREAM + index
    runs = {}

    def run(m):
        res = simulate(m, n, seed, stream, chunk, workers=workers, executor=executor, kernel=kernel)
        return res.errors

    for s in sources:
        one = replace(model, crn=frozenset({s}))
        runs[s] = run(one)
    every = replace(model, crn=frozenset(sources))
    allrun = run(every)
    per, first2, second2, shift, y0 = _gum_terms(model, sources)
    coefficients = {}
    for i, name in enumerate(COEFFICIENTS):
        b = {
            s: BudgetTerm(
                u_mc=float(runs[s].std[i]),
                mean_mc=float(runs[s].mean[i]),
                sensitivity=float(per[s]["sensitivity"][i]),
                u_first=float(per[s]["u_first"][i]),
                u_second=float(per[s]["u_second"][i]),
            )
            for s in sources
        }
        rss = math.sqrt(sum(runs[s].std[i] ** 2 for s in sources))
        u_all = float(allrun.std[i])
        coefficients[name] = CoefficientBudget(
            budget=b,
            u_combined=CombinedU(
                mc=u_all,
                one_at_a_time_rss=rss,
                interaction=(u_all**2 - rss**2) / u_all**2 if u_all > 0 else 0.0,
                gum_first=math.sqrt(first2[i]),
                gum_second=math.sqrt(first2[i] + second2[i]),
            ),
        )
    return RunBudget(
        samples=int(n),
        sources=[{"name": s, "label": model_sources.SOURCES[s].label} for s in sources],
        coefficients=coefficients,
        # the GUM framework's estimate: the model at the input estimates (the mean shift
        # ½ Σ ∂²y/∂x² u² is the Monte Carlo's to show, not the estimate's)
        gum=GumInputs(
            estimate=y0,
            mean_shift=shift,
            u_first=np.sqrt(first2),
            u_second=np.sqrt(first2 + second2),
        ),
    )


def numerical_tolerance(u: float, n_dig: int) -> float:
    """The numerical tolerance δ of a standard uncertainty at n_dig
    significant digits.

    δ = ½·10^l with u = c·10^l and c an integer of n_dig digits, l taken from u *rounded* to
    n_dig significant digits (9.96e-6 at two digits is 1.0e-5 = 10·10⁻⁶, so δ = 5e-7, not the
    5e-8 of u's own exponent).

    Parameters
    ----------
    u : float
        The standard uncertainty, in its unit.
    n_dig : int
        Significant digits (1 or 2 usually).

    Returns
    -------
    float
        δ, in u's unit; 0 for u ≤ 0.

    References
    ----------
    JCGM 101:2008 §7.9.2.
    """
    if not u > 0:
        return 0.0
    ell = math.floor(math.log10(abs(u))) - (n_dig - 1)
    c = round(abs(u) / 10.0**ell)  # the n_dig-digit integer; n_dig + 1 digits when it rounds up
    if c >= 10**n_dig:
        ell += 1
    return 0.5 * 10.0**ell


def _interval_check(y, U, y_low, y_high, delta) -> tuple[float, float, bool]:
    d_low, d_high = abs(y - U - y_low), abs(y + U - y_high)
    return d_low, d_high, bool(d_low <= delta and d_high <= delta)


def _shortfall(y, u1, u_mc, mean, y_low, y_high, delta, kp) -> str:
    """Why the GUM framework's interval misses the Monte Carlo one, with the numbers."""
    parts = []
    if u1 == 0 < u_mc:
        parts.append("non-linearity: the first-order u vanishes")
    elif abs(u1 - u_mc) > delta:
        short = (u_mc - u1) / u_mc
        parts.append(
            f"first-order u {abs(short):.0%} {'below' if short > 0 else 'above'} Monte Carlo "
            f"({u1:.3g} against {u_mc:.3g})"
        )
    if abs(mean - y) > delta:
        parts.append(f"Monte Carlo's mean shifted by {mean - y:+.3g} from the estimate")
    asym = (y_high - mean) - (mean - y_low)
    if abs(asym) > delta:
        parts.append(
            f"asymmetry: the Monte Carlo interval reaches {y_high - mean:.3g} above and "
            f"{mean - y_low:.3g} below its mean"
        )
    if not parts:
        parts.append(
            f"the distribution is not normal: y ± {kp:.2f}u misses the Monte Carlo quantiles"
        )
    return "; ".join(parts)


def gum_validation(
    gum: GumInputs, errors, n_dig: int, n: int, p: float = 0.95, adaptive: bool = False
) -> dict[str, GumValidation]:
    """JCGM 101 §8 per coefficient: the GUM
    uncertainty framework's interval against the Monte Carlo one of the run's n errors.

    The GUM framework's result is the model at the input estimates (``gum.estimate``: the
    noise-free error at the inputs' expectations, no mean shift) with the first-order u of the
    law of propagation; that interval y ± k_p·u is the one validated (d_low, d_high against δ
    from the Monte Carlo u rounded to ``n_dig`` digits). The higher-order u (GUM 5.1.2) is a
    second, labelled result (``higher_order``) validated the same way.

    The Monte Carlo endpoints have a standard error ≈ √(p'(1 − p')/n)/pdf(endpoint), p' =
    (1 − p)/2 (the normal pdf at the Monte Carlo u); unless the run is adaptive (JCGM 101 §7.9,
    ``samples: auto``) the comparison is decided only when that is at most δ/5, and is "not
    decided" otherwise (more samples would decide it).

    Parameters
    ----------
    gum : GumInputs
        The GUM framework's estimate and u per coefficient (:func:`budget`).
    errors : ColumnStats
        The run's error statistics (mean, std, quantiles at (1 ± p)/2).
    n_dig : int
        Significant digits of u.
    n : int
        The run's samples.
    p : float
        The coverage probability.
    adaptive : bool
        The run was adaptive (JCGM 101 §7.9).

    Returns
    -------
    dict of str to GumValidation
        Per coefficient.

    References
    ----------
    JCGM 101:2008 §8, §7.9; JCGM 100:2008 (GUM) 5.1.2.
    """
    from scipy.special import ndtri

    kp = float(ndtri(0.5 * (1 + p)))
    lo_q, hi_q = round(0.5 * (1 - p), 6), round(0.5 * (1 + p), 6)
    out = {}
    for i, name in enumerate(COEFFICIENTS):
        y = float(gum.estimate[i])
        u1, u2 = float(gum.u_first[i]), float(gum.u_second[i])
        y_low, y_high = float(errors.quantiles[lo_q][i]), float(errors.quantiles[hi_q][i])
        u_mc = float(errors.std[i])
        mean = float(errors.mean[i])
        delta = numerical_tolerance(u_mc, n_dig)
        d_low, d_high, ok = _interval_check(y, kp * u1, y_low, y_high, delta)
        h_low, h_high, ok2 = _interval_check(y, kp * u2, y_low, y_high, delta)
        pdf = math.exp(-0.5 * kp * kp) / math.sqrt(2 * math.pi) / u_mc if u_mc > 0 else np.inf
        se_end = math.sqrt(lo_q * (1 - lo_q) / n) / pdf if u_mc > 0 else 0.0
        # A pass needs endpoints good to δ/5 (or an adaptive run); a failure is decided when
        # d exceeds δ by more than twice the endpoints' own standard error.
        precise = adaptive or se_end <= delta / 5
        decided = precise if ok else max(d_low, d_high) > delta + 2 * se_end
        h_decided = precise if ok2 else max(h_low, h_high) > delta + 2 * se_end
        if not decided and ok:
            reason = (
                f"not decided: the Monte Carlo endpoints' standard error {se_end:.2g} "
                f"({n} samples) exceeds δ/5 = {delta / 5:.2g}; more samples (samples: auto) "
                "would decide it"
            )
        elif not decided:
            reason = (
                f"not decided: d = {max(d_low, d_high):.2g} exceeds δ = {delta:.2g} by less "
                f"than twice the Monte Carlo endpoints' standard error {se_end:.2g} ({n} "
                "samples); more samples (samples: auto) would decide it"
            )
        elif ok:
            reason = ""
        else:
            reason = _shortfall(y, u1, u_mc, mean, y_low, y_high, delta, kp)
        out[name] = GumValidation(
            estimate=y,
            u_first=u1,
            u_second=u2,
            interval=[y - kp * u1, y + kp * u1],
            mc_interval=[y_low, y_high],
            mc_mean=mean,
            d_low=d_low,
            d_high=d_high,
            delta=delta,
            mc_endpoint_se=se_end,
            decided=bool(decided),
            validated=bool(ok and decided),
            reason=reason,
            higher_order=HigherOrderGum(
                u=u2,
                mean=y + float(gum.mean_shift[i]),
                interval=[y - kp * u2, y + kp * u2],
                d_low=h_low,
                d_high=h_high,
                decided=bool(h_decided),
                validated=bool(ok2 and precise),
            ),
        )
    return out


__all__ = [
    "BUDGET_STREAM",
    "CoefficientBudget",
    "GumInputs",
    "Inputs",
    "RunBudget",
    "budget",
    "derivatives",
    "gum_validation",
    "moments",
    "numerical_tolerance",
    "present_sources",
]
